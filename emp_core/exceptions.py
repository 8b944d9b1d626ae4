"""Exception hierarchy of the EMP core.

Every error the core raises on purpose derives from :class:`EmpError`. Input-check
errors also derive from :class:`ValueError`, so ``except ValueError`` keeps working for
callers that do not know this hierarchy.
"""

from __future__ import annotations

__all__ = [
    "EmpError",
    "InvalidInputError",
    "DemonstrationError",
    "OptimizationError",
    "CertificateError",
    "AdaptationError",
    "PolicyFileError",
]


class EmpError(Exception):
    """Base class of every error raised on purpose by ``emp_core``."""


class InvalidInputError(EmpError, ValueError):
    """An argument has the wrong shape, is not finite, or is otherwise unusable."""


class DemonstrationError(InvalidInputError):
    """A demonstration cannot be learned from (too short, no motion, bad time stamps...)."""


class OptimizationError(EmpError):
    """A solver failed, or returned a point that does not satisfy its constraints."""


class CertificateError(EmpError):
    """A learned policy failed its own stability certificate."""


class AdaptationError(EmpError):
    """Morphing a policy to new object poses failed; the last valid policy stays in use."""


class PolicyFileError(EmpError, ValueError):
    """A policy or task file is malformed, truncated, or of an unsupported version."""
