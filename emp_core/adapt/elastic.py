"""Elastic Motion Policy: morph a certified SE(3) LPV-DS to new object poses in real time.

Given a nominal :class:`~emp_core.ds.policy.Se3Policy` learned from one demonstration, the
demonstration itself, and a :class:`~emp_core.tasks.task.Task` (which object frames hold the
start and the end of the motion), :meth:`ElasticMotionPolicy.adapt` returns a new,
certified policy for new object poses. Stages (each timed in the report):

1. **validate** the object poses (and the robot pose for a robot start): present,
   finite, quaternion norm within ``quaternion_tol`` of 1 (then normalised), positions and
   the derived start/target inside the workspace box. New start pose ``T_s'`` and target
   ``T_t' = object2base' * keypose`` (exactly the task keypose: the new attractor is the
   target, not one step short of it).
2. **position editing** (:mod:`emp_core.adapt.laplacian`): the chain start -> joints ->
   attractor is edited with a start block rigid in the start frame
   (``R_s = R(q_s') R(q_s)^T``, world frame; by default the first segment) and an end block
   rigid in the end frame (``R_e = R(q*') R(q*)^T``; the segments covering the last
   ``approach_length`` of the chain, default 5 cm -- see below); differential coordinates
   are rotated by the geodesic interpolation between ``R_s`` and ``R_e`` along the arc
   length. (This is the same problem as "place the chain rigidly with the end change, then
   Laplacian-edit": the Laplacian is translation invariant and the interpolation is
   equivariant, so both give the same solution; the rigid placement alone is
   :mod:`emp_core.adapt.baseline`.) Each Gaussian moves with its segment similarity ``S_k``;
   the demonstration samples move with the maps blended by the nominal posterior weights
   (``sample_maps="blend"``; ``"label"``: each with its own Gaussian's map), their
   velocities are the time derivative of the moved trajectory.
3. **orientation editing**, in ONE chart. The chart coordinates ``z`` of
   :mod:`emp_core.geometry.riemannian` are half the world-frame rotation vector of ``q q*^-1``.
   Left-multiplying every orientation by ``dq_e = q*' q*^-1`` (an isometry of S^3) maps
   them to ``R(dq_e) z`` in the canonical chart at ``q*'``: the basis change
   ``C = B(q*')^T L(dq_e) B(q*)`` is exactly ``R(dq_e) = R_e`` (tested). So the
   orientation chain (demo start orientation -> joints of the chart Gaussians -> ``0``)
   is edited in R^3 like the positions, with the same blocks: end-block nodes
   ``z'_i = R_e z_i`` (``z'_K = 0``), start-block nodes ``z'_i`` = chart of ``dq_s q_i``
   (``q_i`` the node's orientation; node 0 = exactly the new start orientation), per-node
   rotations interpolated between ``R_s`` and ``R_e``. Chart Gaussians and chart samples
   move with the chart segment maps; the result is directly in the canonical chart of the
   new attractor, whose orientation is exactly the task target.
4. **re-learning**: position ``P`` by the GMM-informed convex P-QLF
   (:func:`emp_core.ds.lyapunov.fit_p_gmm` on the edited means and the mean velocity of each
   Gaussian's edited samples), the position ``A_k`` by
   :func:`emp_core.ds.lmi.fit_lpv_matrices` on the edited samples (with ``P``), the
   orientation ``P`` the nominal's carried with the chart (``R_e P R_e^T``; ``I`` when the
   nominal uses the paper's fixed ``V = z^T z``) and the orientation ``A_k`` by the same
   solver; same margins, bounds, certified rates and rate priors
   (:func:`emp_core.ds.lmi.rate_prior_samples`) as the nominal fits, so identity poses
   reproduce the nominal policy (to solver tolerance).
5. **certify** (:func:`emp_core.ds.certificate.certify`). A policy that fails is never
   returned: :attr:`ElasticMotionPolicy.current_policy` keeps the last valid one.

Why a 5 cm approach block: on the se3_demos the clustering's last Gaussian covers only the
final slow-down (0.4-2 cm of path), so with one rigid segment the Laplacian edit bent the
approach itself and the re-learned DS approached 30-120 deg off the demonstrated
direction; with the final 5 cm rigid the approach in the end-object frame is kept (see
``tests/test_elastic.py`` for the measured angles).

Failures (bad poses, solver errors, certificate failures) never raise from
:meth:`~ElasticMotionPolicy.adapt` (unless ``raise_on_failure=True``): the result carries
the last valid policy and a report with ``ok=False`` and the reason.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.data.demonstration import Demonstration
from emp_core.ds import lmi as _lmi_module
from emp_core.ds import lyapunov as _lyapunov_module
from emp_core.ds.certificate import CertificateReport, certify
from emp_core.ds.lmi import DEFAULT_EPS as LMI_DEFAULT_EPS
from emp_core.ds.lmi import DEFAULT_MAX_NORM as LMI_DEFAULT_MAX_NORM
from emp_core.ds.lmi import fit_lpv_matrices as _FIT_LPV_MATRICES
from emp_core.ds.lmi import rate_prior_samples, rate_prior_samples_impl
from emp_core.ds.lpvds import DEFAULT_PRIOR_RATE as POS_PRIOR_RATE
from emp_core.ds.lpvds import DEFAULT_PRIOR_SCALE as POS_PRIOR_SCALE
from emp_core.ds.lpvds import LpvDs
from emp_core.ds.policy import Se3Policy
from emp_core.ds.quaternion_ds import DEFAULT_EPS as QDS_DEFAULT_EPS
from emp_core.ds.quaternion_ds import (
    DEFAULT_PRIOR_RATE,
    DEFAULT_PRIOR_SCALE,
    QuaternionDs,
    orientation_prior_samples,
)
from emp_core.exceptions import AdaptationError, EmpError, InvalidInputError
from emp_core.geometry.riemannian import chart_from_quaternions_impl, quaternions_from_chart_impl
from emp_core.geometry.rotations import (
    quaternion_distance,
)
from emp_core.tasks.task import Task

from .laplacian import (
    ChainEditor,
    _transform_mixture,
    apply_segment_maps,
    blend_segment_maps,
    chain_nodes,
)

__all__ = [
    "ElasticMotionPolicy",
    "AdaptationResult",
    "AdaptationReport",
    "PoseValidator",
    "DEFAULT_WORKSPACE",
]

#: Default workspace box [m] (base frame, lower and upper corners) for object poses and
#: the derived start / target end-effector positions. A Franka reaches ~0.86 m; the box
#: is generous on purpose (it catches unit errors and garbage, not reachability).
DEFAULT_WORKSPACE = ((-1.5, -1.5, -1.0), (1.5, 1.5, 2.0))
#: Accepted deviation of an input quaternion's norm from 1 (then renormalised).
DEFAULT_QUATERNION_TOL = 1e-3
#: Tolerance [m] / [rad] between the task's nominal start/end and the policy's.
DEFAULT_CONSISTENCY_TOL = (1e-3, np.deg2rad(0.5))
#: An object-defined start is replaced by the measured robot pose when the robot is within
#: this distance [m] and angle [rad] of it (see ``start_snap`` of ElasticMotionPolicy).
DEFAULT_START_SNAP = (0.02, float(np.deg2rad(10.0)))
#: Default LMI margin [1/s] of the re-learned position matrices (A_k^T P + P A_k <= -eps I):
#: the one :func:`emp_core.ds.lpvds.fit_lpvds` uses for the nominal policy.
DEFAULT_POSITION_EPS = LMI_DEFAULT_EPS
#: Default bound on |A_k| [1/s] of the re-learned matrices (both DS), as in the nominal fits.
DEFAULT_MAX_NORM = LMI_DEFAULT_MAX_NORM
#: Default LMI margin [1/s] of the re-learned orientation matrices (A_k + A_k^T <= -eps I),
#: as in :func:`emp_core.ds.quaternion_ds.fit_quaternion_ds`.
DEFAULT_ORIENTATION_EPS = QDS_DEFAULT_EPS
#: Random states per DS in the certificate of an adapted policy.
DEFAULT_CERTIFY_SAMPLES = 100
_EYE3 = np.eye(3)
_EYE3.setflags(write=False)

#: Default path length [m] before the target held rigidly in the end-object frame (the
#: final approach; measured on the se3_demos: 1 segment (~0.4-2 cm on those demos, whose
#: last Gaussian covers only the final slow-down) let the edited DS approach up to
#: 30-120 deg off the demonstrated direction, 5 cm kept it within a few degrees at K = 12).
DEFAULT_APPROACH_LENGTH = 0.05
#: Default path length [m] after the start held rigidly in the start frame.
DEFAULT_DEPARTURE_LENGTH = 0.0

# duality-gap tolerance of the P-QLF interior point in an update (its default, 1e-9, costs
# ~2 more iterations; the objective differs by < 1e-7 relative, P stays exactly feasible)
_P_QLF_TOL = 1e-6

#: Timed stages of :meth:`ElasticMotionPolicy.adapt` (``AdaptationReport.stage_latency_s``):
#: pose validation; Laplacian editing of the position and orientation chains (with the
#: mixtures and samples); ``position_relearn``: the P-QLF and the position scheduling
#: weights; ``orientation_relearn``: the orientation scheduling weights; ``lmi_fit``: the
#: A_k of both DS (one lockstep interior-point solve); the certificate.
STAGES = (
    "validate",
    "position_edit",
    "orientation_edit",
    "position_relearn",
    "orientation_relearn",
    "lmi_fit",
    "certify",
)


# ============================================================================ reports


@dataclass(frozen=True)
class AdaptationReport:
    """What one adaptation did, and how long it took.

    Attributes
    ----------
    ok : bool
        True when a new certified policy was produced.
    reason : str
        Why not (empty when ``ok``).
    start_pose, target_pose : (7,) or None
        New start and target end-effector poses (base frame), None if validation failed.
    joint_displacement : (K-1,) [m]
        Distance each position joint moved from its nominal place.
    elastic_displacement : (K-1,) [m]
        Distance of each position joint from where the rigid (end-object-centric)
        transform would put it: the elastic part of the motion.
    shape_error : float
        Relative Laplacian residual of the position chain
        ``|L p' - R Delta| / |Delta|`` (0 for a rigid motion).
    orientation_joint_displacement : (K-1,) [rad]
        Rotation angle between each orientation joint and its rigidly moved nominal.
    orientation_shape_error : float
        Relative Laplacian residual of the orientation chain (chart).
    target_error : (float, float)
        Distance [m] and angle [rad] between the new attractor and the task target (0
        up to rounding).
    certificate : CertificateReport or None
    latency_s : float
        Wall-clock time of the whole call [s].
    stage_latency_s : mapping stage -> [s]
        See :data:`STAGES`.
    """

    ok: bool
    reason: str = ""
    start_pose: NDArray[np.float64] | None = None
    target_pose: NDArray[np.float64] | None = None
    joint_displacement: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    elastic_displacement: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    shape_error: float = float("nan")
    orientation_joint_displacement: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    orientation_shape_error: float = float("nan")
    target_error: tuple[float, float] = (float("nan"), float("nan"))
    certificate: CertificateReport | None = None
    latency_s: float = 0.0
    stage_latency_s: Mapping[str, float] = field(default_factory=dict)

    def summary(self) -> str:
        if not self.ok:
            return f"adaptation FAILED ({self.latency_s * 1e3:.2f} ms): {self.reason}"
        jd = float(np.max(self.joint_displacement)) if self.joint_displacement.size else 0.0
        return (
            f"adapted in {self.latency_s * 1e3:.2f} ms: max joint displacement {jd * 1e3:.1f} mm, "
            f"shape error {self.shape_error:.3g} (orientation {self.orientation_shape_error:.3g})"
        )


@dataclass(frozen=True, eq=False)
class AdaptationResult:
    """``policy``: the certified policy to serve (the last valid one if ``report.ok`` is False)."""

    policy: Se3Policy
    report: AdaptationReport


# ============================================================================ validation


class PoseValidator:
    """Checks of externally supplied poses (shared by the EMP and the rigid baseline).

    Parameters
    ----------
    workspace : ((3,), (3,))
        Lower and upper corners [m] of the accepted box (base frame).
    quaternion_tol : float
        Accepted ``| |q| - 1 |``; within it the quaternion is normalised.
    """

    def __init__(
        self, workspace: Any = DEFAULT_WORKSPACE, quaternion_tol: float = DEFAULT_QUATERNION_TOL
    ):
        box = np.asarray(workspace, dtype=float)
        if box.shape != (2, 3) or not np.all(np.isfinite(box)) or np.any(box[0] >= box[1]):
            raise InvalidInputError(
                f"Expected workspace ((xmin, ymin, zmin), (xmax, ymax, zmax)), got {workspace}"
            )
        tol = float(quaternion_tol)
        if not np.isfinite(tol) or tol <= 0.0 or tol >= 1.0:
            raise InvalidInputError(f"Expected 0 < quaternion_tol < 1, got {quaternion_tol}")
        self.workspace = box
        self.quaternion_tol = tol

    def pose(self, value: Any, name: str) -> NDArray[np.float64]:
        """Checked copy (7,) with unit quaternion; raises AdaptationError with a clear reason."""
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError) as exc:
            raise AdaptationError(f"{name}: not a numeric pose ({exc})") from exc
        if arr.shape != (7,):
            raise AdaptationError(
                f"{name}: expected a pose with shape (7,) (x, y, z, qx, qy, qz, qw), "
                f"got shape {arr.shape}"
            )
        if not np.isfinite(arr).all():
            raise AdaptationError(f"{name}: pose contains NaN/inf: {arr}")
        q = arr[3:]
        n = math.sqrt(float(q.dot(q)))  # = np.linalg.norm(q)
        if abs(n - 1.0) > self.quaternion_tol:
            raise AdaptationError(
                f"{name}: quaternion norm {n:.6g} is not 1 (tolerance {self.quaternion_tol:g})"
            )
        arr[3:] /= n
        self.position(arr[:3], name)
        return arr

    def position(self, x: NDArray[np.float64], name: str) -> None:
        lo, hi = self.workspace
        if (x < lo).any() or (x > hi).any():
            raise AdaptationError(
                f"{name}: position {np.round(x, 4).tolist()} m is outside the workspace box "
                f"{lo.tolist()} .. {hi.tolist()} m"
            )

    def object_poses(
        self, object_poses: Any, names: tuple[str, ...]
    ) -> dict[str, NDArray[np.float64]]:
        if not isinstance(object_poses, Mapping):
            raise AdaptationError(
                "object_poses must be a mapping name -> pose (7,), "
                f"got {type(object_poses).__name__}"
            )
        out = {}
        for nm in names:
            if nm not in object_poses:
                raise AdaptationError(
                    f"no pose given for object {nm!r} (the task needs {list(names)})"
                )
            out[nm] = self.pose(object_poses[nm], f"pose of object {nm!r}")
        return out


def _rotation_delta(
    q_new: NDArray[np.float64], q_old: NDArray[np.float64]
) -> tuple[NDArray, NDArray]:
    """(dq (4,), R (3,3)) with dq = q_new q_old^-1: world-frame rotation taking q_old to q_new."""
    x, y, z, w = q_old.tolist()
    dq = _unit(_quat_mul_floats(q_new.tolist(), (-x, -y, -z, w)))
    return np.array(dq), np.array(_matrix_from_quat_floats(dq))


# Scalar forms of rotations.quat_multiply / matrix_from_quaternion (the same formulas, on
# Python floats: an update composes a handful of single quaternions, for which numpy's
# per-call overhead is ~20x the arithmetic).


def _quat_mul_floats(a: Any, b: Any) -> tuple[float, float, float, float]:
    """Hamilton product a * b of two (x, y, z, w) quaternions given as 4 floats."""
    x1, y1, z1, w1 = a
    x2, y2, z2, w2 = b
    return (
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
    )


def _unit(q: Any) -> tuple[float, ...]:
    n = math.sqrt(sum(v * v for v in q))
    return tuple(v / n for v in q)


def _matrix_from_quat_floats(q: Any) -> list[list[float]]:
    """Rotation matrix (3 rows of 3 floats) of a unit (x, y, z, w) quaternion."""
    x, y, z, w = q
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return [
        [1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)],
        [2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)],
        [2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)],
    ]


def _compose_pose(a2b: NDArray[np.float64], c2a: Any) -> NDArray[np.float64]:
    """:func:`emp_core.tasks.task.compose_poses` (``c2b = a2b * c2a``, (7,) poses) on floats."""
    a = a2b.tolist()
    c = c2a.tolist() if isinstance(c2a, np.ndarray) else list(c2a)
    q = _unit(_quat_mul_floats(a[3:], c[3:]))
    Ra = _matrix_from_quat_floats(a[3:])
    cx, cy, cz = c[:3]
    return np.array(
        [a[i] + (Ra[i][0] * cx + Ra[i][1] * cy + Ra[i][2] * cz) for i in range(3)] + list(q)
    )


class _TimeDerivative:
    """``np.gradient(F, t, axis=0)`` (edge order 1) for a fixed sample time vector t (N,),
    with its coefficients computed once: the same formulas (and results) as numpy's."""

    def __init__(self, t: NDArray[np.float64]) -> None:
        dx = np.diff(t)
        if dx.shape[0] < 1:
            raise InvalidInputError("Expected at least two samples")
        self._uniform = bool((dx == dx[0]).all())
        if self._uniform:
            self._dx = float(dx[0])
        else:
            dx1, dx2 = dx[:-1], dx[1:]
            self._a = (-(dx2) / (dx1 * (dx1 + dx2)))[:, None]
            self._b = ((dx2 - dx1) / (dx1 * dx2))[:, None]
            self._c = (dx1 / (dx2 * (dx1 + dx2)))[:, None]
            self._dx0, self._dxn = dx[0], dx[-1]

    def __call__(self, F: NDArray[np.float64]) -> NDArray[np.float64]:
        out = np.empty_like(F)
        if self._uniform:
            out[1:-1] = (F[2:] - F[:-2]) / (2.0 * self._dx)
            out[0] = (F[1] - F[0]) / self._dx
            out[-1] = (F[-1] - F[-2]) / self._dx
        else:
            out[1:-1] = self._a * F[:-2] + self._b * F[1:-1] + self._c * F[2:]
            out[0] = (F[1] - F[0]) / self._dx0
            out[-1] = (F[-1] - F[-2]) / self._dxn
        return out


def _warm(policy: Se3Policy | None, part: str, cvx: bool) -> dict[str, Any]:
    """Warm-start keyword of fit_lpv_matrices (none for the cvxpy reference)."""
    if policy is None or cvx:
        return {}
    return {"A0": np.asarray(getattr(policy, part).A)}


def _segments_covering(nodes: NDArray[np.float64], length: float, *, from_end: bool) -> int:
    """Smallest number of whole segments (>= 1) of the chain covering ``length`` [m]."""
    seg = np.linalg.norm(np.diff(nodes, axis=0), axis=1)
    if from_end:
        seg = seg[::-1]
    cum = np.cumsum(seg)
    n = int(np.searchsorted(cum, float(length) - 1e-12)) + 1
    return int(min(max(n, 1), seg.shape[0]))


def _recover_labels(
    policy: Se3Policy, X: NDArray[np.float64], V: NDArray[np.float64]
) -> NDArray[np.int64]:
    """(N,) clustering labels of the demo samples (see ElasticMotionPolicy, ``labels``)."""
    mix = policy.position.mixture
    K = mix.n_components
    meta_labels = policy.meta.get("labels") if isinstance(policy.meta, Mapping) else None
    if meta_labels is not None:
        lab = np.asarray(meta_labels)
        if lab.shape == (X.shape[0],) and np.issubdtype(lab.dtype, np.integer):
            return lab.astype(np.int64)
    from emp_core.ds.gmm import fit_damm

    for n_comp in (None, K):
        try:
            res = fit_damm(X, V, n_components=n_comp, seed=int(policy.meta.get("seed", 0)))
        except (EmpError, ValueError):
            continue
        m = res.mixture
        if (
            m.n_components == K
            and np.allclose(m.means, mix.means, rtol=0, atol=1e-9)
            and np.allclose(m.covariances, mix.covariances, rtol=0, atol=1e-12)
        ):
            return np.asarray(res.labels, dtype=np.int64)
    return np.argmax(mix.posterior(X), axis=1).astype(np.int64)


def _check_consistency(
    name: str, a: NDArray[np.float64], b: NDArray[np.float64], tol: tuple[float, float]
) -> None:
    dp = float(np.linalg.norm(a[:3] - b[:3]))
    da = float(quaternion_distance(a[3:], b[3:]))
    if dp > tol[0] or da > tol[1]:
        raise InvalidInputError(
            f"The task's nominal {name} pose differs from the policy's by {dp * 1e3:.3g} mm / "
            f"{np.rad2deg(da):.3g} deg (tolerance {tol[0] * 1e3:g} mm / "
            f"{np.rad2deg(tol[1]):g} deg): "
            "build the task from the same demonstration / attractor as the policy"
        )


# ============================================================================ EMP


class PolicyAdapter:
    """What the elastic policy and the rigid baseline share: the nominal and the last valid
    policy, the count of successful adaptations, and :meth:`adapt`'s failure handling.

    A subclass sets ``_nominal``, ``_current``, ``_version`` and ``raise_on_failure`` and
    implements ``_adapt(object_poses, robot_pose, stages) -> (policy, report fields)``,
    raising on failure (``stages``: name -> latency [s], filled as it goes).
    """

    _nominal: Se3Policy
    _current: Se3Policy
    _version: int
    raise_on_failure: bool

    @property
    def nominal_policy(self) -> Se3Policy:
        return self._nominal

    @property
    def current_policy(self) -> Se3Policy:
        """The last valid (certified) policy: the nominal one until an adaptation succeeds."""
        return self._current

    @property
    def version(self) -> int:
        """Number of successful adaptations so far."""
        return self._version

    def _adapt(self, object_poses, robot_pose, stages) -> tuple[Se3Policy, dict[str, Any]]:
        raise NotImplementedError

    def adapt(
        self, object_poses: Mapping[str, npt.ArrayLike], robot_pose: npt.ArrayLike | None = None
    ) -> AdaptationResult:
        """Adapt the nominal policy to ``object_poses`` (name -> ``object2base`` pose (7,)).

        Parameters
        ----------
        object_poses : mapping str -> (7,)
            Current poses of (at least) the task's objects, base frame.
        robot_pose : (7,), optional
            Current end-effector pose (base frame); what it is used for depends on the
            adapter (see its class).

        Returns
        -------
        AdaptationResult
            The new certified policy and the report, or (``report.ok`` False) the last
            valid policy and why the adaptation failed.
        """
        t0 = time.perf_counter()
        stages: dict[str, float] = {}
        try:
            policy, report_fields = self._adapt(object_poses, robot_pose, stages)
        except (EmpError, ValueError, np.linalg.LinAlgError, ArithmeticError) as exc:
            latency = time.perf_counter() - t0
            reason = str(exc) if isinstance(exc, EmpError) else f"{type(exc).__name__}: {exc}"
            if self.raise_on_failure:
                raise AdaptationError(reason) from exc
            return AdaptationResult(
                self._current,
                AdaptationReport(
                    ok=False, reason=reason, latency_s=latency, stage_latency_s=dict(stages)
                ),
            )
        latency = time.perf_counter() - t0
        self._current = policy
        self._version += 1
        return AdaptationResult(
            policy,
            AdaptationReport(
                ok=True, latency_s=latency, stage_latency_s=dict(stages), **report_fields
            ),
        )


class ElasticMotionPolicy(PolicyAdapter):
    """Morph a nominal SE(3) policy to new object poses (see the module docstring).

    Parameters
    ----------
    policy : Se3Policy
        The certified nominal policy, learned from ``demo``.
    demo : Demonstration
        The (preprocessed) demonstration the policy was learned from: its samples are
        moved with the Gaussians and re-learned from.
    task : Task
        Start and end constraints. At the nominal object poses its end pose must equal
        the policy's attractor and its start pose the demo's first pose (within
        ``consistency_tol``).
    labels : (N,) int, optional
        Component of each demo sample (the clustering labels). Default: ``policy.meta``'s
        ``"labels"`` if present, else the clustering is re-run on the demo
        (:func:`emp_core.ds.gmm.fit_damm`, deterministic) and its labels are used when its
        mixture is the policy's; otherwise the most likely Gaussian of each sample.
    max_samples : int or None
        Samples used for re-learning (uniformly subsampled; None = all). Default None: with
        all samples the re-learning problem at identity poses is the nominal one, so the
        nominal policy is reproduced (the solver cost does not grow with N).
    approach_length, departure_length : float
        Path length [m] at the end (start) of the chain held rigidly in the end (start)
        frame: the smallest number of whole segments (at least one) covering it. Defaults
        :data:`DEFAULT_APPROACH_LENGTH`, :data:`DEFAULT_DEPARTURE_LENGTH`.
    refine_iterations : int
        ARAP-style rotation refinements of the chain editor (default 0).
    position_eps, orientation_eps, max_norm : float
        LMI margins [1/s] and the bound on |A_k| [1/s] of the re-learned matrices.
    orientation_prior_rate, orientation_prior_scale : float
        The rate prior of the re-learned orientation DS ([1/s], [rad]; see
        :mod:`emp_core.ds.quaternion_ds`; defaults as in
        :func:`~emp_core.ds.quaternion_ds.fit_quaternion_ds`).
    position_prior_rate, position_prior_scale : float
        The same for the position DS ([1/s], [m]; defaults as in
        :func:`~emp_core.ds.lpvds.fit_lpvds`).
    workspace, quaternion_tol :
        See :class:`PoseValidator`.
    consistency_tol : (float, float)
        [m], [rad]; see ``task``.
    start_snap : (float, float)
        [m], [rad] (default :data:`DEFAULT_START_SNAP`). With an object-defined start
        (``task.start.type == "object"``) and a ``robot_pose`` passed to :meth:`adapt`
        that lies within these of that start, the robot pose is the start. The robot then
        IS where the motion begins (it holds the book it grasped), up to the tracking
        error of the object -- and a start a few millimetres off the morphed one can land
        in the demonstration's slow start region: measured on a camera-recorded sim book
        placing, a robot 2 mm below the book-defined start first crawled 13 cm along the
        table at 7 mm/s (rollout 28 s instead of 4.5 s). ``(0, 0)`` disables it; farther
        robot poses are ignored (the object's start holds).
    certify_samples : int
        Random states per DS in the certificate of each adapted policy.
    warm_start : bool
        Warm-start the A_k solver from the last valid policy. Default False: each adapted
        policy is then a deterministic function of the poses alone (no dependence on the
        history of adaptations; identity poses reproduce the nominal policy bit for bit
        when it was learned with the same solver and data). Warm starts did not make the
        interior-point solver measurably faster.
    sample_maps : {"blend", "label"}
        How the demonstration samples move: "blend" (default) with the segment maps
        blended by the nominal posterior weights (linear blend skinning; the moved
        trajectory stays smooth, velocities are its time derivative), "label" with the map
        of each sample's own Gaussian (jumps where the label changes: measured up to 3x
        the nominal sample spacing on the se3_demos).
    solver : {"fast", "cvxpy"}
        "fast" (default): the project's own solvers (:func:`emp_core.ds.lyapunov.fit_p_gmm`,
        :func:`emp_core.ds.lmi.fit_lpv_matrices`). "cvxpy": the same problems built and
        solved through cvxpy on every call (the reference of ``benchmarks/emp_update``).
    raise_on_failure : bool
        Raise AdaptationError instead of returning a failure report (default False).
    """

    def __init__(
        self,
        policy: Se3Policy,
        demo: Demonstration,
        task: Task,
        *,
        labels: npt.ArrayLike | None = None,
        max_samples: int | None = None,
        approach_length: float = DEFAULT_APPROACH_LENGTH,
        departure_length: float = DEFAULT_DEPARTURE_LENGTH,
        refine_iterations: int = 0,
        position_eps: float = DEFAULT_POSITION_EPS,
        orientation_eps: float = DEFAULT_ORIENTATION_EPS,
        max_norm: float = DEFAULT_MAX_NORM,
        orientation_prior_rate: float = DEFAULT_PRIOR_RATE,
        orientation_prior_scale: float = DEFAULT_PRIOR_SCALE,
        position_prior_rate: float = POS_PRIOR_RATE,
        position_prior_scale: float = POS_PRIOR_SCALE,
        workspace: Any = DEFAULT_WORKSPACE,
        quaternion_tol: float = DEFAULT_QUATERNION_TOL,
        consistency_tol: tuple[float, float] = DEFAULT_CONSISTENCY_TOL,
        start_snap: tuple[float, float] = DEFAULT_START_SNAP,
        certify_samples: int = DEFAULT_CERTIFY_SAMPLES,
        warm_start: bool = False,
        solver: str = "fast",
        sample_maps: str = "blend",
        raise_on_failure: bool = False,
    ) -> None:
        if not isinstance(policy, Se3Policy):
            raise InvalidInputError(f"Expected an Se3Policy, got {type(policy).__name__}")
        if not isinstance(demo, Demonstration) or demo.dim != 3:
            raise InvalidInputError("Expected a 3D Demonstration")
        if not isinstance(task, Task):
            raise InvalidInputError(f"Expected a Task, got {type(task).__name__}")
        for nm, val in (
            ("position_eps", position_eps),
            ("orientation_eps", orientation_eps),
            ("max_norm", max_norm),
        ):
            if not np.isfinite(float(val)) or float(val) <= 0.0:
                raise InvalidInputError(f"Expected {nm} > 0, got {val}")
        for nm, val in (
            ("approach_length", approach_length),
            ("departure_length", departure_length),
        ):
            if not np.isfinite(float(val)) or float(val) < 0.0:
                raise InvalidInputError(f"Expected {nm} >= 0 [m], got {val}")
        if sample_maps not in ("blend", "label"):
            raise InvalidInputError(f"Expected sample_maps 'blend' or 'label', got {sample_maps!r}")
        if solver not in ("fast", "cvxpy"):
            raise InvalidInputError(f"Expected solver 'fast' or 'cvxpy', got {solver!r}")
        if int(certify_samples) < 8:
            raise InvalidInputError(f"Expected certify_samples >= 8, got {certify_samples}")
        K = policy.n_components
        if K < 2:
            raise InvalidInputError(f"Elastic editing needs K >= 2 Gaussians, the policy has {K}")
        if policy.orientation.n_components != K:
            raise InvalidInputError("Position and orientation mixtures have different K")
        snap = np.asarray(start_snap, dtype=float)
        if snap.shape != (2,) or not np.all(np.isfinite(snap)) or np.any(snap < 0.0):
            raise InvalidInputError(
                f"Expected start_snap = (metres >= 0, radians >= 0), got {start_snap}"
            )
        self.start_snap = (float(snap[0]), float(snap[1]))
        self.task = task
        self.validator = PoseValidator(workspace, quaternion_tol)
        self.position_eps = float(position_eps)
        self.orientation_eps = float(orientation_eps)
        self.max_norm = float(max_norm)
        # checked once here (raises InvalidInputError on bad values)
        orientation_prior_samples(np.ones((1, 1)), orientation_prior_rate, orientation_prior_scale)
        self.orientation_prior_rate = float(orientation_prior_rate)
        self.orientation_prior_scale = float(orientation_prior_scale)
        rate_prior_samples(np.ones((1, 1)), position_prior_rate, position_prior_scale)
        self.position_prior_rate = float(position_prior_rate)
        self.position_prior_scale = float(position_prior_scale)
        self.certify_samples = int(certify_samples)
        self.warm_start = bool(warm_start)
        self.solver = solver
        self.raise_on_failure = bool(raise_on_failure)
        self._nominal = policy
        self._current = policy
        self._version = 0

        x_att = np.array(policy.position.attractor, dtype=float)
        q_att = np.array(policy.orientation.attractor, dtype=float)
        self._att_pose = np.concatenate([x_att, q_att])
        demo_poses = np.asarray(demo.poses)
        self._start_pose = demo_poses[0].copy()
        _check_consistency("end", task.nominal_end_pose(), self._att_pose, consistency_tol)
        nominal_start = task.nominal_start_pose()
        if nominal_start is not None:
            _check_consistency("start", nominal_start, self._start_pose, consistency_tol)

        # ---- samples and their components
        X = np.asarray(demo.positions, dtype=float)
        V = demo.velocities()
        N = X.shape[0]
        if labels is None:
            lab = _recover_labels(policy, X, V)
        else:
            lab = np.asarray(labels)
            if (
                lab.shape != (N,)
                or not np.issubdtype(lab.dtype, np.integer)
                or lab.min() < 0
                or lab.max() >= K
            ):
                raise InvalidInputError(f"Expected integer labels (N={N},) in 0..{K - 1}")
        counts = np.bincount(lab, minlength=K)
        if np.any(counts == 0):
            raise InvalidInputError(
                f"Gaussians {np.flatnonzero(counts == 0).tolist()} own no demo samples"
            )
        Z = chart_from_quaternions_impl(q_att, np.asarray(demo.quaternions, dtype=float))
        Zdot = np.gradient(Z, np.asarray(demo.t, dtype=float), axis=0)
        z_start = Z[0].copy()
        idx = None
        if max_samples is not None:
            m = int(max_samples)
            if m < 2 * K:
                raise InvalidInputError(f"Expected max_samples >= 2 K = {2 * K}, got {max_samples}")
            if m < N:
                idx = np.unique(np.round(np.linspace(0, N - 1, m)).astype(int))
                # every Gaussian keeps at least its first sample
                firsts = np.array([np.flatnonzero(lab == k)[0] for k in range(K)])
                idx = np.union1d(idx, firsts)
                X, V, Z, Zdot, lab = X[idx], V[idx], Z[idx], Zdot[idx], lab[idx]
        self._X, self._V, self._Z, self._Zdot, self._labels = X, V, Z, Zdot, lab
        self._t = (
            np.asarray(demo.t, dtype=float)[idx]
            if idx is not None
            else np.asarray(demo.t, dtype=float)
        )
        self._time_derivative = _TimeDerivative(self._t)  # np.gradient(., self._t, axis=0)
        # (K, N): row k averages the samples with label k (their mean as one product)
        avg = np.zeros((K, lab.shape[0]))
        avg[lab, np.arange(lab.shape[0])] = 1.0
        avg /= avg.sum(axis=1, keepdims=True)
        avg.setflags(write=False)
        self._label_average = avg
        self._Wx = policy.position.mixture.posterior(X)
        self._Wz = policy.orientation.mixture.posterior(Z)
        for a in (self._X, self._V, self._Z, self._Zdot, self._labels, self._t, self._Wx, self._Wz):
            a.setflags(write=False)
        self.sample_maps = sample_maps
        # per-component mean velocities (position P-QLF); a nominal with the fixed
        # V = z^T z keeps P = I
        self._mean_v = np.stack([V[lab == k].mean(axis=0) for k in range(K)])
        self._ori_fixed_v = bool(np.array_equal(np.asarray(policy.orientation.P), _EYE3))

        # ---- chains
        self._pos_mixture = policy.position.mixture
        self._ori_mixture = policy.orientation.mixture
        pos_nodes = chain_nodes(self._pos_mixture, self._start_pose[:3], x_att)
        ori_nodes = chain_nodes(self._ori_mixture, z_start, np.zeros(3))
        n_start = _segments_covering(pos_nodes, departure_length, from_end=False)
        n_end = _segments_covering(pos_nodes, approach_length, from_end=True)
        self._pos_editor = ChainEditor(
            pos_nodes,
            start_segments=n_start,
            end_segments=n_end,
            refine_iterations=refine_iterations,
        )
        self._ori_editor = ChainEditor(
            ori_nodes,
            start_segments=n_start,
            end_segments=n_end,
            refine_iterations=refine_iterations,
        )
        # orientations of the start block's orientation nodes (start-frame constraint)
        self._q_start_block = quaternions_from_chart_impl(
            q_att, ori_nodes[self._ori_editor.start_fixed]
        )

    # ------------------------------------------------------------------ properties
    @property
    def n_components(self) -> int:
        return self._nominal.n_components

    # ------------------------------------------------------------------ adaptation
    # adapt(object_poses, robot_pose=None) (PolicyAdapter): ``robot_pose`` (7,) is the
    # current end-effector pose (base frame): the start of a task with a robot start
    # constraint (without it such a task keeps the demonstration's start), and of a task
    # with an object start when it lies within ``start_snap`` of that start.

    def _target_and_start(self, object_poses, robot_pose):
        task = self.task
        poses = self.validator.object_poses(object_poses, task.objects)
        # task.end_pose / task.start_pose (compose_poses) on floats
        target = _compose_pose(poses[task.end.object], task.end.keypose)
        self.validator.position(target[:3], "target end-effector pose")
        if task.start.type == "robot":
            start = (
                self._start_pose.copy()
                if robot_pose is None
                else self.validator.pose(robot_pose, "robot pose")
            )
        else:
            start = _compose_pose(poses[str(task.start.object)], task.start.keypose)
            self.validator.position(start[:3], "start end-effector pose")
            if robot_pose is not None and self.start_snap[0] > 0.0:
                rp = self.validator.pose(robot_pose, "robot pose")
                if (
                    np.linalg.norm(rp[:3] - start[:3]) <= self.start_snap[0]
                    and quaternion_distance(rp[3:], start[3:]) <= self.start_snap[1]
                ):
                    start = rp  # the robot is at the start (see start_snap)
        if target[6] < 0.0:
            target[3:] = -target[3:]
        return start, target

    def _adapt(self, object_poses, robot_pose, stages):
        # looked up at call time (tests inject failures by patching these modules)
        fit_lpv_matrices = _lmi_module.fit_lpv_matrices
        fit_batch = _lmi_module.fit_lpv_matrices_batch_with_lmi
        fit_lpv_matrices_cvxpy = _lmi_module.fit_lpv_matrices_cvxpy
        fit_p_gmm = _lyapunov_module.fit_p_gmm
        fit_p_gmm_cvxpy = _lyapunov_module.fit_p_gmm_cvxpy

        clock = time.perf_counter
        t = clock()
        start, target = self._target_and_start(object_poses, robot_pose)
        dq_s, R_s = _rotation_delta(start[3:], self._start_pose[3:])
        dq_e, R_e = _rotation_delta(target[3:], self._att_pose[3:])
        x_t, q_t = target[:3], target[3:]
        stages["validate"] = clock() - t

        # ---- positions
        t = clock()
        ped = self._pos_editor
        pos = ped.edit_rigid_ends(start[:3], R_s, x_t, R_e, dq_s, dq_e)
        S = pos.segment_maps
        pos_mix = _transform_mixture(self._pos_mixture, ped.nodes, pos.nodes, S)
        if self.sample_maps == "blend":
            Xn = blend_segment_maps(self._X, self._Wx, ped.nodes, pos.nodes, S)
            Vn = self._time_derivative(Xn)
            mean_v = self._label_average @ Vn  # mean edited velocity of each label
        else:
            Xn, Vn = apply_segment_maps(self._X, self._labels, ped.nodes, pos.nodes, S, self._V)
            mean_v = np.einsum("kij,kj->ki", S, self._mean_v)
        stages["position_edit"] = clock() - t

        # ---- orientations (chart at the new attractor, canonical basis)
        t = clock()
        oed = self._ori_editor
        Zold = oed.nodes
        if self._q_start_block.shape[0]:
            # start-block nodes rotated with the start frame; node 0 = the new start exactly
            dqs = dq_s.tolist()
            q_sb = np.array([_unit(_quat_mul_floats(dqs, q)) for q in self._q_start_block.tolist()])
            q_sb[0] = start[3:]
            start_anchors = chart_from_quaternions_impl(q_t, q_sb)
        else:
            start_anchors = np.zeros((0, 3))
        end_anchors = Zold[oed.end_fixed] @ R_e.T
        ori = oed.edit(start_anchors, end_anchors, R_s, R_e, dq_s, dq_e)
        So = ori.segment_maps
        ori_mix = _transform_mixture(self._ori_mixture, Zold, ori.nodes, So)
        if self.sample_maps == "blend":
            Zn = blend_segment_maps(self._Z, self._Wz, Zold, ori.nodes, So)
            Zdn = self._time_derivative(Zn)
        else:
            Zn, Zdn = apply_segment_maps(self._Z, self._labels, Zold, ori.nodes, So, self._Zdot)
        stages["orientation_edit"] = clock() - t

        # ---- re-learning
        t = clock()
        warm = self._current if self.warm_start else None
        cvx = self.solver == "cvxpy"
        means_rel = pos_mix.means - x_t
        if cvx:
            P = fit_p_gmm_cvxpy(means_rel, mean_v)
        else:
            P = fit_p_gmm(means_rel, mean_v, tol=_P_QLF_TOL)
        gamma = pos_mix._posterior_stacked(Xn)
        # (rate_prior_samples with the rate and scale checked in the constructor)
        Xp, Vp, Gp = rate_prior_samples_impl(
            gamma, self.position_prior_rate, self.position_prior_scale, 3
        )
        pos_problem = {
            "x_rel": np.vstack([Xn - x_t, Xp]), "xdot": np.vstack([Vn, Vp]),
            "gamma": np.vstack([gamma, Gp]), "P": P,
            "eps": self.position_eps, "max_norm": self.max_norm,
            "rate": self._nominal.position.rate,
            **_warm(warm, "position", cvx),
        }  # fmt: skip
        stages["position_relearn"] = clock() - t
        t = clock()
        # orientation P-QLF: the nominal one carried with the chart, which turns with the
        # attractor (z -> R_e z; the end block moves rigidly with it): R_e P R_e^T. A
        # re-fit (fit_p_gmm on the edited chart means) cost 1.5-2 ms per update, as much
        # as the position P-QLF, for the same certificate (checked below).
        if self._ori_fixed_v:
            Po = _EYE3
        else:
            Po = R_e @ self._nominal.orientation.P @ R_e.T
            Po = 0.5 * (Po + Po.T)
        gz = ori_mix._posterior_stacked(Zn)
        # orientation_prior_samples (= rate_prior_samples in 3-D), checked in the constructor
        Zp, Zdp, Gp = rate_prior_samples_impl(
            gz, self.orientation_prior_rate, self.orientation_prior_scale, 3
        )
        ori_problem = {
            "x_rel": np.vstack([Zn, Zp]), "xdot": np.vstack([Zdn, Zdp]),
            "gamma": np.vstack([gz, Gp]), "P": Po,
            "eps": self.orientation_eps, "max_norm": self.max_norm,
            "rate": self._nominal.orientation.rate,
            **_warm(warm, "orientation", cvx),
        }  # fmt: skip
        stages["orientation_relearn"] = clock() - t
        t = clock()
        if not cvx and fit_lpv_matrices is _FIT_LPV_MATRICES:
            # both problems in one lockstep interior-point solve (same results, ~30 % faster)
            (A, Ao), (_, lmi_o) = fit_batch([pos_problem, ori_problem])
            # the solver verified these (P positive definite, the LMIs from exactly these A):
            # no re-checks, the orientation DS takes its LMI eigenvalues from the solver
            position_ds = LpvDs._trusted(pos_mix, A, x_t, P, self._nominal.position.rate)
            orientation_ds = QuaternionDs._trusted(
                ori_mix, Ao, q_t, lmi_o, Po, self._nominal.orientation.rate
            )
        else:
            if cvx:
                A = fit_lpv_matrices_cvxpy(**pos_problem)
                Ao = fit_lpv_matrices_cvxpy(**ori_problem)
            else:  # fit_lpv_matrices replaced (e.g. instrumented or failure-injecting tests)
                A = fit_lpv_matrices(**pos_problem)
                Ao = fit_lpv_matrices(**ori_problem)
            position_ds = LpvDs(
                mixture=pos_mix, A=A, attractor=x_t, P=P, rate=self._nominal.position.rate
            )
            orientation_ds = QuaternionDs(
                mixture=ori_mix, A=Ao, attractor=q_t, P=Po, rate=self._nominal.orientation.rate
            )
        stages["lmi_fit"] = clock() - t

        # ---- certificate
        t = clock()
        meta = dict(self._nominal.meta)
        meta.update({"adapted": True, "version": self._version + 1})
        new_policy = Se3Policy(
            position=position_ds,
            orientation=orientation_ds,
            orientation_dt=self._nominal.orientation_dt,
            meta=meta,
        )
        cert = certify(new_policy, n_samples=self.certify_samples)
        stages["certify"] = clock() - t
        if not cert.ok:
            raise AdaptationError("adapted policy failed its certificate: " + cert.summary())

        # ---- report
        joints = slice(1, -1)
        nj = Zold.shape[0] - 2
        # the rigidly moved and the edited orientation joints, one chart call
        q_both = quaternions_from_chart_impl(
            q_t, np.vstack([Zold[joints] @ R_e.T, ori.nodes[joints]])
        )
        # quaternion_distance(q_new, q_rigid)
        q_ang = 2.0 * np.arccos(np.minimum(np.abs((q_both[nj:] * q_both[:nj]).sum(axis=1)), 1.0))
        rigid_pos = (ped.nodes[joints] - self._att_pose[:3]) @ R_e.T + x_t
        att = position_ds.attractor
        q_att = orientation_ds.attractor
        dx_att = att - x_t
        fields = {
            "start_pose": start,
            "target_pose": np.concatenate([att, q_att]),
            "joint_displacement": np.linalg.norm(pos.nodes[joints] - ped.nodes[joints], axis=1),
            "elastic_displacement": np.linalg.norm(pos.nodes[joints] - rigid_pos, axis=1),
            "shape_error": pos.shape_error,
            "orientation_joint_displacement": np.atleast_1d(q_ang),
            "orientation_shape_error": ori.shape_error,
            "target_error": (
                math.sqrt(float(dx_att.dot(dx_att))),
                2.0 * math.acos(min(abs(float(q_att.dot(q_t))), 1.0)),
            ),
            "certificate": cert,
        }
        return new_policy, fields
