from tabular_sb3.dyna_q.dyna_q import DynaModel, DynaQ, DynaQLearning

__all__ = ["DynaModel", "DynaQ", "DynaQLearning"]
