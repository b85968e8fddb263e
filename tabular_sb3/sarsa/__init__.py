from tabular_sb3.sarsa.sarsa import TabularSARSA

__all__ = ["TabularSARSA"]
