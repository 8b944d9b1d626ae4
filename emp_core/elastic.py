"""Compatibility re-export of :mod:`emp_core.adapt.elastic` (this module's home before the layout of
subpackages); new code imports from there."""

from emp_core.adapt.elastic import *  # noqa: F403
from emp_core.adapt.elastic import __all__  # noqa: F401
