"""emp_core: pure-math core of the Elastic Motion Policy (no ROS, no simulator).

Notation
--------
x       end-effector position [m] in the robot base frame, (3,) or batches (N, 3)
q       end-effector orientation, unit quaternion (x, y, z, w), (4,) or (N, 4)
pose    (7,) = (x, y, z, qx, qy, qz, qw)
x*, q*  attractor (target) position / orientation
K       number of Gaussians of a mixture; priors (K,), means (K, d), covariances (K, d, d)
A_k     (d, d) system matrices of an LPV-DS, one per Gaussian
P       (d, d) symmetric positive definite matrix of the Lyapunov function V = e^T P e
"""

from emp_core.data.demonstration import Demonstration

from .exceptions import (
    AdaptationError,
    CertificateError,
    DemonstrationError,
    EmpError,
    InvalidInputError,
    OptimizationError,
    PolicyFileError,
)

__all__ = [
    "Demonstration",
    "EmpError",
    "InvalidInputError",
    "DemonstrationError",
    "OptimizationError",
    "CertificateError",
    "AdaptationError",
    "PolicyFileError",
]
