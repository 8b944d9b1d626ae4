"""Status levels shared by the nodes' health rules (the values of ``diagnostic_msgs``'s
``DiagnosticStatus.OK``, ``WARN`` and ``ERROR``), so the rules need no ROS message."""

from __future__ import annotations

__all__ = ["OK", "WARN", "ERROR"]

OK, WARN, ERROR = 0, 1, 2
