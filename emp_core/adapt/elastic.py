"""Elastic Motion Policy: morph a certified SE(3) LPV-DS to new object poses in real time.

Given a nominal :class:`~emp_core.ds.policy.Se3Policy` learned from one demonstration, the
demonstration itself, and a :class:`~emp_core.tasks.task.Task` (which object frames hold the
start and the end of the motion), :meth:`ElasticMotionPolicy.adapt` returns a new,
certified policy for new object poses. Stages (each timed in the report, :data:`STAGES`):

1. **validate** the object poses (and the robot pose for a robot start): present,
   finite, quaternion norm within ``quaternion_tol`` of 1 (then normalised), positions and
   the derived start/target inside the workspace box
   (:class:`~emp_core.adapt.validation.PoseValidator`). New start pose ``T_s'`` and target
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
   the demonstration samples (:class:`~emp_core.adapt.samples.DemoSamples`) move with the
   maps blended by the nominal posterior weights (``sample_maps="blend"``; ``"label"``:
   each with its own Gaussian's map), their velocities are the time derivative of the
   moved trajectory.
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

Several demonstrations (a policy learned from a few, :mod:`emp_core.data.demo_set`; ``demo``
is then their stacked form, :meth:`~emp_core.data.demo_set.DemoSet.stacked`): the Gaussians
do not lie on one demonstration, so the chain follows the mixture's flow. The clustering
orders them by the mean arc-length phase of their samples over all demonstrations (0 at
each start, 1 at the shared goal), and the chain runs from the first (reference)
demonstration's start through the joints of phase-consecutive Gaussians to the goal, with
the Laplacian of that path; the other demonstrations' samples move with the blended maps
of their own Gaussians and are re-learned from like the reference's. The start and end
constraints are the chain's ends, exact as above. At the same K the update costs a little
more than a single demonstration's (the per-sample stages see all the samples, the LMI
solve does not grow with them; ``max_samples`` caps them: ``benchmarks/few_demos.py``).

Why a 5 cm approach block: when the last Gaussian covers only the final slow-down, a
single rigid segment lets the Laplacian edit bend the approach itself; holding the final
5 cm rigid keeps the approach direction in the end-object frame (``tests/test_elastic.py``).

Failures (bad poses, solver errors, certificate failures) never raise from
:meth:`~ElasticMotionPolicy.adapt` (unless ``raise_on_failure=True``): the result carries
the last valid policy and a report with ``ok=False`` and the reason
(:class:`~emp_core.adapt.adapter.PolicyAdapter`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.data.demonstration import Demonstration
from emp_core.ds import lmi as _lmi_module
from emp_core.ds import lyapunov as _lyapunov_module
from emp_core.ds import mixture_kernels
from emp_core.ds.certificate import CertificateReport, certify
from emp_core.ds.lmi import DEFAULT_EPS as LMI_DEFAULT_EPS
from emp_core.ds.lmi import DEFAULT_MAX_NORM as LMI_DEFAULT_MAX_NORM
from emp_core.ds.lmi import fit_lpv_matrices as _FIT_LPV_MATRICES
from emp_core.ds.lmi import rate_prior_samples, rate_prior_samples_impl
from emp_core.ds.lpvds import DEFAULT_PRIOR_RATE as POS_PRIOR_RATE
from emp_core.ds.lpvds import DEFAULT_PRIOR_SCALE as POS_PRIOR_SCALE
from emp_core.ds.lpvds import LpvDs
from emp_core.ds.mixture import GaussianMixture
from emp_core.ds.policy import Se3Policy
from emp_core.ds.quaternion_ds import DEFAULT_EPS as QDS_DEFAULT_EPS
from emp_core.ds.quaternion_ds import (
    DEFAULT_PRIOR_RATE,
    DEFAULT_PRIOR_SCALE,
    QuaternionDs,
    orientation_prior_samples,
)
from emp_core.exceptions import AdaptationError, InvalidInputError
from emp_core.geometry.poses import (
    compose_poses_floats,
    quat_multiply_floats,
    quat_normalize_floats,
    rotation_delta,
)
from emp_core.geometry.riemannian import quaternions_from_chart_impl
from emp_core.geometry.rotations import quaternion_distance
from emp_core.tasks.task import Task

from . import edit_kernels
from .adapter import DEFAULT_CERTIFY_SAMPLES, PolicyAdapter
from .laplacian import (
    ChainEdit,
    ChainEditor,
    ChainPair,
    apply_segment_maps,
    blend_segment_maps,
    chain_nodes,
    transform_mixtures_impl,
)
from .report import AdaptationReport, AdaptationResult
from .samples import DemoSamples
from .validation import (
    DEFAULT_CONSISTENCY_TOL,
    DEFAULT_QUATERNION_TOL,
    DEFAULT_WORKSPACE,
    PoseValidator,
    check_consistency,
)

__all__ = [
    "ElasticMotionPolicy",
    "AdaptationResult",
    "AdaptationReport",
    "PoseValidator",
    "DEFAULT_WORKSPACE",
    "STAGES",
]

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
_EYE3 = np.eye(3)
_EYE3.setflags(write=False)

#: Default path length [m] before the target held rigidly in the end-object frame (the
#: final approach; see the module docstring).
DEFAULT_APPROACH_LENGTH = 0.05
#: Default path length [m] after the start held rigidly in the start frame.
DEFAULT_DEPARTURE_LENGTH = 0.0

# duality-gap tolerance of the P-QLF interior point in an update: looser than its default
# (1e-9) to save iterations; P stays exactly feasible, the objective barely changes
_P_QLF_TOL = 1e-6

#: Timed stages of :meth:`ElasticMotionPolicy.adapt` (``AdaptationReport.stage_latency_s``):
#: pose validation; Laplacian editing of the position and orientation chains (with the
#: mixtures and samples; the two chain edits and the two moved mixtures are computed
#: together and counted in ``position_edit``); ``position_relearn``: the P-QLF and the
#: scheduling weights of both DS (normalised together); ``orientation_relearn``: the
#: orientation problem; ``lmi_fit``: the A_k of both DS (one lockstep interior-point
#: solve); the certificate.
STAGES = (
    "validate",
    "position_edit",
    "orientation_edit",
    "position_relearn",
    "orientation_relearn",
    "lmi_fit",
    "certify",
)


def _warm(policy: Se3Policy | None, part: str, cvx: bool) -> dict[str, Any]:
    """Warm-start keyword of fit_lpv_matrices (none for the cvxpy reference)."""
    if policy is None or cvx:
        return {}
    return {"A0": np.asarray(getattr(policy, part).A)}


def _blend() -> Any:
    """The blend of the samples with the segment maps: compiled when the kernels are on."""
    return edit_kernels.blend_segment_maps if edit_kernels.use_kernels() else blend_segment_maps


def _chart_floats(q_att: list[float], q: list[float] | tuple[float, ...]) -> list[float]:
    """:func:`~emp_core.geometry.riemannian.chart_from_quaternions_impl` of one unit
    quaternion ``q`` (x, y, z, w) at ``q_att`` on floats: ``z = theta / sin(theta) v`` with
    ``(v, cos(theta)) = q' q_att^-1`` (``q'`` in the hemisphere of ``q_att``; ``B^T q' = v``
    for the tangent basis B of ``q_att``, ``theta`` the angle between ``q'`` and ``q_att``),
    i.e. half the world-frame rotation vector of ``q q_att^-1``."""
    x, y, z, w = q_att
    vx, vy, vz, c = quat_multiply_floats(q, (-x, -y, -z, w))
    if c < 0.0:
        vx, vy, vz, c = -vx, -vy, -vz, -c
    s = math.sqrt(vx * vx + vy * vy + vz * vz)
    f = math.atan2(s, c) / s if s > 0.0 else 1.0
    return [f * vx, f * vy, f * vz]


def _segments_covering(nodes: NDArray[np.float64], length: float, *, from_end: bool) -> int:
    """Smallest number of whole segments (>= 1) of the chain covering ``length`` [m]."""
    seg = np.linalg.norm(np.diff(nodes, axis=0), axis=1)
    if from_end:
        seg = seg[::-1]
    cum = np.cumsum(seg)
    n = int(np.searchsorted(cum, float(length) - 1e-12)) + 1
    return int(min(max(n, 1), seg.shape[0]))


def _check_arguments(
    policy: Any,
    demo: Any,
    task: Any,
    *,
    position_eps: float,
    orientation_eps: float,
    max_norm: float,
    approach_length: float,
    departure_length: float,
    sample_maps: str,
    solver: str,
    certify_samples: int,
    start_snap: tuple[float, float],
) -> tuple[float, float]:
    """The constructor's argument checks (InvalidInputError); returns ``start_snap`` as floats."""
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
    return (float(snap[0]), float(snap[1]))


@dataclass(frozen=True, eq=False)
class _EditedPart:
    """One DS's edit (stage 2 or 3): the edited chain, the moved mixture, samples (N, d)
    and their velocities (N, d)."""

    chain: ChainEdit
    mixture: GaussianMixture
    samples: NDArray[np.float64]
    velocities: NDArray[np.float64]
    #: (K, d) mean edited velocity of each label's samples (positions: for the P-QLF)
    mean_velocities: NDArray[np.float64] | None = None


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
        See :class:`~emp_core.adapt.validation.PoseValidator`.
    consistency_tol : (float, float)
        [m], [rad]; see ``task``.
    start_snap : (float, float)
        [m], [rad] (default :data:`DEFAULT_START_SNAP`). With an object-defined start
        (``task.start.type == "object"``) and a ``robot_pose`` passed to :meth:`adapt`
        that lies within these of that start, the robot pose is the start. The robot then
        IS where the motion begins (it holds the book it grasped), up to the tracking
        error of the object, and a start a few millimetres off the morphed one can land
        in the demonstration's slow start region (the robot crawls before it moves).
        ``(0, 0)`` disables it; farther robot poses are ignored (the object's start holds).
    certify_samples : int
        Random states per DS in the certificate of each adapted policy.
    warm_start : bool
        Warm-start the A_k solver from the last valid policy. Default False: each adapted
        policy is then a deterministic function of the poses alone (no dependence on the
        history of adaptations; identity poses reproduce the nominal policy bit for bit
        when it was learned with the same solver and data).
    sample_maps : {"blend", "label"}
        How the demonstration samples move: "blend" (default) with the segment maps
        blended by the nominal posterior weights (linear blend skinning; the moved
        trajectory stays smooth, velocities are its time derivative), "label" with the map
        of each sample's own Gaussian (the moved samples jump where the label changes).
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
        self.start_snap = _check_arguments(
            policy, demo, task,
            position_eps=position_eps, orientation_eps=orientation_eps, max_norm=max_norm,
            approach_length=approach_length, departure_length=departure_length,
            sample_maps=sample_maps, solver=solver, certify_samples=certify_samples,
            start_snap=start_snap,
        )  # fmt: skip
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
        self.sample_maps = sample_maps
        self._nominal = policy
        self._current = policy
        self._version = 0
        self._check_task(policy, demo, task, consistency_tol)
        self._samples = DemoSamples.from_demo(policy, demo, labels, max_samples)
        # a nominal with the fixed V = z^T z keeps P = I
        self._ori_fixed_v = bool(np.array_equal(np.asarray(policy.orientation.P), _EYE3))
        self._build_chains(approach_length, departure_length, refine_iterations)

    def _check_task(
        self,
        policy: Se3Policy,
        demo: Demonstration,
        task: Task,
        consistency_tol: tuple[float, float],
    ) -> None:
        """Keep the nominal attractor and start poses; check the task describes them."""
        x_att = np.array(policy.position.attractor, dtype=float)
        q_att = np.array(policy.orientation.attractor, dtype=float)
        self._att_pose = np.concatenate([x_att, q_att])
        self._start_pose = np.asarray(demo.poses)[0].copy()
        check_consistency("end", task.nominal_end_pose(), self._att_pose, consistency_tol)
        nominal_start = task.nominal_start_pose()
        if nominal_start is not None:
            check_consistency("start", nominal_start, self._start_pose, consistency_tol)

    def _build_chains(
        self, approach_length: float, departure_length: float, refine_iterations: int
    ) -> None:
        """The position and orientation chains and their editors (same start/end blocks)."""
        self._pos_mixture = self._nominal.position.mixture
        self._ori_mixture = self._nominal.orientation.mixture
        pos_nodes = chain_nodes(self._pos_mixture, self._start_pose[:3], self._att_pose[:3])
        ori_nodes = chain_nodes(self._ori_mixture, self._samples.z_start, np.zeros(3))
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
        # both chains edited as one set of array operations (the same results)
        self._chains = ChainPair(self._pos_editor, self._ori_editor)
        # orientations of the start block's orientation nodes (start-frame constraint)
        self._q_start_block = quaternions_from_chart_impl(
            self._att_pose[3:], ori_nodes[self._ori_editor.start_fixed]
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

    def _adapt(self, object_poses, robot_pose, stages):
        clock = time.perf_counter
        t = clock()
        start, target = self._target_and_start(object_poses, robot_pose)
        dq_s, R_s = rotation_delta(start[3:], self._start_pose[3:])
        dq_e, R_e = rotation_delta(target[3:], self._att_pose[3:])
        stages["validate"] = clock() - t

        t = clock()
        # both chains (stage 2 and 3's Laplacian edits) at once, timed with the positions
        pos_chain, ori_chain = self._chains.edit(
            self._pos_editor.rigid_end_anchors(start[:3], R_s, target[:3], R_e),
            self._orientation_anchors(start, target, R_e, dq_s),
            R_s, R_e, dq_s, dq_e,
        )  # fmt: skip
        # both moved mixtures (their tables computed together), timed with the positions
        pos_mix, ori_mix = transform_mixtures_impl(
            (
                (self._pos_mixture, self._pos_editor.nodes, pos_chain.nodes,
                 pos_chain.segment_maps),
                (self._ori_mixture, self._ori_editor.nodes, ori_chain.nodes,
                 ori_chain.segment_maps),
            )
        )  # fmt: skip
        pos = self._edit_positions(pos_chain, pos_mix)
        stages["position_edit"] = clock() - t
        t = clock()
        ori = self._edit_orientations(ori_chain, ori_mix)
        stages["orientation_edit"] = clock() - t

        position_ds, orientation_ds = self._relearn(pos, ori, target, R_e, stages)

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
        return new_policy, self._report_fields(start, target, R_e, pos, ori, new_policy, cert)

    def _target_and_start(self, object_poses, robot_pose):
        """Validated start and target end-effector poses (7,) of an update (stage 1)."""
        task = self.task
        poses = self.validator.object_poses(object_poses, task.objects)
        # task.end_pose / task.start_pose on floats
        target = compose_poses_floats(poses[task.end.object], task.end.keypose)
        self.validator.position(target[:3], "target end-effector pose")
        if task.start.type == "robot":
            start = (
                self._start_pose.copy()
                if robot_pose is None
                else self.validator.pose(robot_pose, "robot pose")
            )
        else:
            start = compose_poses_floats(poses[str(task.start.object)], task.start.keypose)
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

    def _edit_positions(self, pos, pos_mix):
        """Stage 2 (an :class:`_EditedPart`) from the edited position chain ``pos`` (start
        block rigid in the start frame, end block in the end frame) and its moved mixture:
        the samples and their velocities."""
        s = self._samples
        ped = self._pos_editor
        S = pos.segment_maps
        if self.sample_maps == "blend":
            Xn = _blend()(s.X, s.Wx, ped.nodes, pos.nodes, S)
            Vn = s.time_derivative(Xn)
            mean_v = s.label_average @ Vn  # mean edited velocity of each label
        else:
            Xn, Vn = apply_segment_maps(s.X, s.labels, ped.nodes, pos.nodes, S, s.V)
            mean_v = np.einsum("kij,kj->ki", S, s.mean_v)
        return _EditedPart(pos, pos_mix, Xn, Vn, mean_v)

    def _orientation_anchors(self, start, target, R_e, dq_s):
        """The orientation chain's (start, end) anchors in the chart at the new attractor
        (stage 3; see the module docstring)."""
        Zold = self._ori_editor.nodes
        if self._q_start_block.shape[0]:
            # start-block nodes rotated with the start frame; node 0 = the new start exactly
            dqs = dq_s.tolist()
            q_sb = [start[3:].tolist()] + [
                quat_normalize_floats(quat_multiply_floats(dqs, q))
                for q in self._q_start_block[1:].tolist()
            ]
            start_anchors = np.array([_chart_floats(target[3:].tolist(), q) for q in q_sb])
        else:
            start_anchors = np.zeros((0, 3))
        end_anchors = Zold[self._ori_editor.end_fixed] @ R_e.T
        return start_anchors, end_anchors

    def _edit_orientations(self, ori, ori_mix):
        """Stage 3 (an :class:`_EditedPart`) from the edited orientation chain ``ori`` (chart
        at the new attractor, canonical basis) and its moved mixture: the chart samples and
        their time derivatives."""
        s = self._samples
        Zold = self._ori_editor.nodes
        So = ori.segment_maps
        if self.sample_maps == "blend":
            Zn = _blend()(s.Z, s.Wz, Zold, ori.nodes, So)
            Zdn = s.time_derivative(Zn)
        else:
            Zn, Zdn = apply_segment_maps(s.Z, s.labels, Zold, ori.nodes, So, s.Zdot)
        return _EditedPart(ori, ori_mix, Zn, Zdn)

    def _relearn(self, pos, ori, target, R_e, stages) -> tuple[LpvDs, QuaternionDs]:
        """Stage 4: P-QLFs, scheduling weights and the A_k of both DS from the edited data."""
        # looked up at call time (tests inject failures by patching these modules)
        fit_lpv_matrices = _lmi_module.fit_lpv_matrices
        fit_batch = _lmi_module.fit_lpv_matrices_batch_with_lmi
        fit_lpv_matrices_cvxpy = _lmi_module.fit_lpv_matrices_cvxpy
        fit_p_gmm = _lyapunov_module.fit_p_gmm
        fit_p_gmm_cvxpy = _lyapunov_module.fit_p_gmm_cvxpy

        clock = time.perf_counter
        t = clock()
        x_t, q_t = target[:3], target[3:]
        pos_mix, Xn, Vn = pos.mixture, pos.samples, pos.velocities
        ori_mix, Zn, Zdn = ori.mixture, ori.samples, ori.velocities
        warm = self._current if self.warm_start else None
        cvx = self.solver == "cvxpy"
        means_rel = pos_mix.means - x_t
        if cvx:
            P = fit_p_gmm_cvxpy(means_rel, pos.mean_velocities)
        else:
            P = fit_p_gmm(means_rel, pos.mean_velocities, tol=_P_QLF_TOL)
        if mixture_kernels.use_kernels():
            # the scheduling weights by the compiled loop (equal up to rounding)
            gamma = mixture_kernels.posteriors(pos_mix, Xn)
            gz = mixture_kernels.posteriors(ori_mix, Zn)
        else:
            # both DS's scheduling weights, normalised together (the same as one at a time)
            gamma, gz = GaussianMixture._posteriors_stacked((pos_mix, ori_mix), (Xn, Zn))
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
        # attractor (z -> R_e z; the end block moves rigidly with it): R_e P R_e^T, as
        # good a certificate as a re-fit and much cheaper (checked by the certificate)
        if self._ori_fixed_v:
            Po = _EYE3
        else:
            Po = R_e @ self._nominal.orientation.P @ R_e.T
            Po = 0.5 * (Po + Po.T)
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
            # both problems in one lockstep interior-point solve (the same results, faster)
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
        return position_ds, orientation_ds

    def _report_fields(
        self,
        start: NDArray[np.float64],
        target: NDArray[np.float64],
        R_e: NDArray[np.float64],
        pos: _EditedPart,
        ori: _EditedPart,
        policy: Se3Policy,
        cert: CertificateReport,
    ) -> dict[str, Any]:
        """The :class:`AdaptationReport` fields of a successful update."""
        x_t, q_t = target[:3], target[3:]
        pos_chain, ori_chain = pos.chain, ori.chain
        ped = self._pos_editor
        Zold = self._ori_editor.nodes
        joints = slice(1, -1)
        if edit_kernels.use_kernels():
            # the same distances by one compiled loop (equal up to rounding)
            jd, ed, q_ang = edit_kernels.joint_distances(
                ped.nodes, pos_chain.nodes, self._att_pose[:3], x_t, R_e, Zold, ori_chain.nodes
            )
        else:
            nj = Zold.shape[0] - 2
            # the rigidly moved and the edited orientation joints, one chart call
            q_both = quaternions_from_chart_impl(
                q_t, np.vstack([Zold[joints] @ R_e.T, ori_chain.nodes[joints]])
            )
            # quaternion_distance(q_new, q_rigid)
            q_ang = 2.0 * np.arccos(
                np.minimum(np.abs((q_both[nj:] * q_both[:nj]).sum(axis=1)), 1.0)
            )
            rigid_pos = (ped.nodes[joints] - self._att_pose[:3]) @ R_e.T + x_t
            jd = np.linalg.norm(pos_chain.nodes[joints] - ped.nodes[joints], axis=1)
            ed = np.linalg.norm(pos_chain.nodes[joints] - rigid_pos, axis=1)
        att = policy.position.attractor
        q_att = policy.orientation.attractor
        dx_att = att - x_t
        return {
            "start_pose": start,
            "target_pose": np.concatenate([att, q_att]),
            "joint_displacement": jd,
            "elastic_displacement": ed,
            "shape_error": pos_chain.shape_error,
            "orientation_joint_displacement": np.atleast_1d(q_ang),
            "orientation_shape_error": ori_chain.shape_error,
            "target_error": (
                math.sqrt(float(dx_att.dot(dx_att))),
                2.0 * math.acos(min(abs(float(q_att.dot(q_t))), 1.0)),
            ),
            "certificate": cert,
            "joint_positions": pos_chain.nodes[joints].copy(),
        }
