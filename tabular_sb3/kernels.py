"""The kernels' old import path: :mod:`tabular_sb3.common.kernels` under another name.

The module object itself is aliased (not its names copied), so that ``kernels.AVAILABLE`` set
through either name is seen by every caller.
"""

import sys
from typing import TYPE_CHECKING

from tabular_sb3.common import kernels as _kernels

if TYPE_CHECKING:
    from tabular_sb3.common.kernels import *  # noqa: F403

sys.modules[__name__] = _kernels
