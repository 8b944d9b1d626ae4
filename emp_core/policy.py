"""Compatibility re-export of :mod:`emp_core.ds.policy` (this module's home before the layout of
subpackages); new code imports from there."""

from emp_core.ds.policy import *  # noqa: F403
from emp_core.ds.policy import __all__  # noqa: F401
