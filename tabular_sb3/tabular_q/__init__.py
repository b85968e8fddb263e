from tabular_sb3.tabular_q.tabular_q import QLearning, TabularQ, WatkinsQLambda

__all__ = ["QLearning", "TabularQ", "WatkinsQLambda"]
