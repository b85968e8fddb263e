from tabular_sb3.double_q.double_q import DoubleQ

__all__ = ["DoubleQ"]
