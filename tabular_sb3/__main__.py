"""``python -m tabular_sb3``: the ``tabular-sb3`` command."""

from tabular_sb3.cli import main

if __name__ == "__main__":  # the docs' doctest walk imports every module: do not run there
    raise SystemExit(main())
