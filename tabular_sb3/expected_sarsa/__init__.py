from tabular_sb3.expected_sarsa.expected_sarsa import ExpectedSARSA

__all__ = ["ExpectedSARSA"]
