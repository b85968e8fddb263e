from tabular_sb3.n_step_sarsa.n_step_sarsa import NStepSARSA

__all__ = ["NStepSARSA"]
