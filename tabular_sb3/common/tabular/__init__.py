"""The tabular base: the class every algorithm of the family subclasses, its learn loops, table writes and model file."""
