"""The tabular base: the class every algorithm subclasses, its learn loops, table writes and model file."""
