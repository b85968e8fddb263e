"""The vector adapter's old import path: it lives in :mod:`tabular_sb3.tabular_q.vector_adapter`."""

from tabular_sb3.tabular_q.vector_adapter import VectorEnvAdapter, VectorStep

__all__ = ["VectorEnvAdapter", "VectorStep"]
