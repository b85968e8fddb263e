from tabular_sb3.tabular_q.policies import TabularPolicy
from tabular_sb3.tabular_q.tabular_q import TabularQ

__all__ = ["TabularPolicy", "TabularQ"]
