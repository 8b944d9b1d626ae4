"""Compatibility re-export of :mod:`emp_core.data.datasets` (this module's home before the layout of
subpackages); new code imports from there."""

from emp_core.data.datasets import *  # noqa: F403
from emp_core.data.datasets import __all__  # noqa: F401
