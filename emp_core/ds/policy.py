"""SE(3) LPV-DS policy: a position LPV-DS and a quaternion DS, learned from a few demonstrations.

``Se3Policy.fit(demos)`` clusters the demonstrations (ordered, directionality-aware
mixture), learns the position DS (P-QLF + A_k) and the orientation DS (tangent-space
mixture at the attractor + A_k), and certifies both; a policy that fails its own
certificate is never returned.

Several demonstrations. ``demos`` is one :class:`~emp_core.data.demonstration.Demonstration`
or a sequence of them (the paper's "very few (1-2)"), of the same task: they are brought
to one goal first (:func:`emp_core.data.demo_set.make_demo_set`: the final poses must
agree within 5 cm and 25 deg, each is warped to end exactly at their mean; demonstrations
recorded in different object layouts are moved to one by ``make_demo_set(...,
object_poses=...)`` and the :class:`~emp_core.data.demo_set.DemoSet` is passed here). The
clustering sees every demonstration as its own trajectory (``trajectory_ids``), and the
position P-QLF, the orientation P-QLF and both sets of A_k are fitted to the samples of
all of them; the certificate is global (the LMIs), so it covers the union. The certified
rates use the LONGEST demonstration's duration. One demonstration gives exactly the
single-demonstration fit.

``velocity(pose)`` gives the desired linear velocity [m/s] and angular velocity [rad/s],
both expressed in the base frame (the frame of the demonstration).

Certified rate
--------------
Both parts are fitted with a certified minimum exponential rate ``alpha`` (``A_k^T P + P A_k
<= -eps I - 2 alpha P``, so the P-norm of the position and of the orientation error decay at
least as ``exp(-alpha t)`` from ANY state, not only along the demonstration). It is chosen
from the demonstration's time scale: ``alpha = DEFAULT_RATE_PER_DURATION / T`` (orientation;
the position's factor is below) with T the demonstration's duration, i.e. whatever the
state, the error (P-norm) shrinks at least by a factor e per demonstrated duration. This is
a floor, not the speed the policy moves at (that follows the data): a demonstration
converges from its start to its goal in T, so its average contraction ln(e_0 / e_T) / T is
several times 1 / T (ln(100) / T = 4.6 / T for a 100-fold reduction) and a floor of 1 / T
leaves the fit free to follow it; a component whose data barely converge (a hand that first
turns away from its goal, a pause) is held to at least 1 / T instead of the LMI margin eps /
2 = 0.005 1/s, at which a rollout lingers for several T. ``rate=0`` gives the margin-only fit
of the paper.

The position floor is lower, ``DEFAULT_POSITION_RATE_PER_DURATION = 0.1`` (alpha = 0.1 / T).
A position floor constrains every A_k from any state, also far from the data, and bends the
field an elastic update then carries to new object poses: larger factors worsened the elastic
acceptance test's approach angles and stalled a Table II run, 0.05 / T gave the same results.
0.1 / T keeps a certified position rate (the P-norm of the position error shrinks at least
e-fold in 10 T) without that regression.

Files: :meth:`Se3Policy.save` writes a versioned ``.npz`` (plain arrays plus a JSON
header, loadable with ``numpy.load(path, allow_pickle=False)``); the layout is in
:data:`FILE_FORMAT`.
"""

from __future__ import annotations

import json
import time
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.data.demo_set import DemoSet, make_demo_set
from emp_core.data.demonstration import Demonstration
from emp_core.exceptions import (
    CertificateError,
    DemonstrationError,
    InvalidInputError,
    PolicyFileError,
)
from emp_core.geometry.rotations import (
    check_pose,
    quat_multiply,
    quaternion_distance,
    quaternion_from_rotvec,
)

from .certificate import CertificateReport, certify
from .lpvds import LpvDs, fit_lpvds
from .mixture import GaussianMixture
from .quaternion_ds import QuaternionDs, fit_quaternion_ds

__all__ = [
    "Se3Policy",
    "RolloutResult",
    "FILE_FORMAT",
    "FILE_VERSION",
    "DEFAULT_RATE_PER_DURATION",
    "DEFAULT_POSITION_RATE_PER_DURATION",
    "certified_rate_for",
]

#: ``alpha * T`` of the orientation DS's certified rate for a demonstration of duration T
#: (module docstring, "Certified rate").
DEFAULT_RATE_PER_DURATION = 1.0
#: ``alpha * T`` of the position DS's certified rate (module docstring, "Certified rate").
DEFAULT_POSITION_RATE_PER_DURATION = 0.1

FILE_VERSION = 2
FILE_FORMAT = """\
emp-se3-policy, version 2 (.npz, no pickles; version 1 files, without the rates and ori_P,
load as rate 0 and ori_P = I):
  header              () str   JSON: {"format": "emp-se3-policy", "version": 2, "orientation_dt": s,
                               "position_rate": 1/s, "orientation_rate": 1/s, "meta": {...}}
  pos_priors          (K,)     position mixture priors
  pos_means           (K,3)    [m], base frame
  pos_covariances     (K,3,3)  [m^2]
  pos_A               (K,3,3)  [1/s]
  pos_P               (3,3)    Lyapunov matrix (trace-normalised)
  pos_attractor       (3,)     [m]
  ori_priors          (K,)
  ori_means           (K,3)    chart coordinates at the orientation attractor [rad]
  ori_covariances     (K,3,3)
  ori_A               (K,3,3)  [1/s]
  ori_P               (3,3)    orientation Lyapunov matrix (chart at the attractor)
  ori_attractor       (4,)     unit quaternion (x, y, z, w), w >= 0
"""


def certified_rate_for(
    demo: Demonstration | DemoSet, rate_per_duration: float = DEFAULT_RATE_PER_DURATION
) -> float:
    """The certified rate [1/s] chosen for ``demo``: ``rate_per_duration / duration``.

    For a :class:`~emp_core.data.demo_set.DemoSet` the duration of its longest demonstration.
    """
    r = float(rate_per_duration)
    if not (np.isfinite(r) and r >= 0.0):
        raise InvalidInputError(f"Expected rate_per_duration >= 0, got {rate_per_duration}")
    duration = (
        float(np.max(demo.durations)) if isinstance(demo, DemoSet) else float(demo.duration)
    )
    return r / max(duration, 1e-9)


@dataclass(frozen=True)
class RolloutResult:
    """Integrated trajectory of a policy.

    poses : (M, 7) poses along the rollout, base frame.
    t : (M,) [s].
    converged : True when position and orientation errors fell below the tolerances.
    position_error : final |x - x*| [m]; orientation_error : final angle to q* [rad].
    status : "converged", "max_steps" or "diverged".
    """

    poses: NDArray[np.float64]
    t: NDArray[np.float64]
    converged: bool
    position_error: float
    orientation_error: float
    status: str


@dataclass(frozen=True, eq=False)
class Se3Policy:
    """Position LPV-DS + quaternion DS (see module docstring).

    Parameters
    ----------
    position : LpvDs
    orientation : QuaternionDs
    orientation_dt : float
        Look-ahead step [s] used to turn the orientation DS into an angular velocity
        (``omega = rotvec(q_next q^-1) / dt``).
    meta : dict
        Free-form JSON-serialisable provenance (source demo, K, timings...).
    """

    position: LpvDs
    orientation: QuaternionDs
    orientation_dt: float = 0.01
    meta: dict[str, Any] = field(default_factory=dict, compare=False)

    # ------------------------------------------------------------------ learning
    @classmethod
    def fit(
        cls, demo: Demonstration | Sequence[Demonstration] | DemoSet, **options: Any
    ) -> Se3Policy:
        """Learn a certified policy from one or a few (preprocessed) demonstrations.

        :meth:`fit_with_labels` without the labels: the same keyword arguments (documented
        there, with their defaults), result and errors.
        """
        return cls.fit_with_labels(demo, **options)[0]

    @classmethod
    def fit_with_labels(
        cls,
        demo: Demonstration | Sequence[Demonstration] | DemoSet,
        *,
        n_components: int | None = None,
        p_method: str = "gmm",
        seed: int = 0,
        orientation_dt: float = 0.01,
        certify_samples: int = 400,
        orientation_p_method: str = "gmm",
        rate_per_duration: float | None = None,
        position_rate_per_duration: float | None = None,
        orientation_prior_scale: float | None = None,
    ) -> tuple[Se3Policy, NDArray[np.int64]]:
        """Learn a certified policy from one or a few demonstrations, with its labels.

        The labels are the clustering's (:func:`emp_core.ds.gmm.fit_damm`): the component
        (0 .. K-1, ordered along the demonstrations) of each demonstration sample, from which
        both mixtures and DSs were built -- what the elastic step edits. With several
        demonstrations they are the labels of the stacked samples
        (:meth:`~emp_core.data.demo_set.DemoSet.stacked`, in the order given).

        Parameters
        ----------
        demo : Demonstration, sequence of Demonstration, or DemoSet
            3D demonstration(s) in the base frame; use
            :func:`emp_core.data.preprocess.preprocess` first for raw recordings. Several
            must share their goal (module docstring; DemonstrationError naming those that
            do not).
        n_components : int or None
            Number of Gaussians; None picks it automatically.
        p_method : {"gmm", "convex", "baseline"}
            P-QLF formulation of the position DS.
        seed : int
            Seed of the clustering (results are deterministic).
        orientation_p_method : {"gmm", "convex", "identity"}
            P-QLF of the orientation DS (:func:`emp_core.ds.quaternion_ds.fit_quaternion_ds`);
            "identity" is the paper's fixed ``V = z^T z``.
        rate_per_duration, position_rate_per_duration : float or None
            Certified rate of the orientation and of the position DS times the
            demonstration's duration (module docstring, "Certified rate"; None: the
            module's :data:`DEFAULT_RATE_PER_DURATION`, :data:`DEFAULT_POSITION_RATE_PER_DURATION`,
            read at call time; 0: the margin only).
        orientation_prior_scale : float or None
            Weight of the orientation DS's rate prior [rad] (None: its default).

        Returns
        -------
        (Se3Policy, NDArray of shape (N,))
            The certified policy and the labels (read-only).

        Raises
        ------
        DemonstrationError
            Planar demonstrations (use :mod:`emp_core.ds.lpvds` directly for 2D data), or
            demonstrations whose goals disagree.
        CertificateError
            The learned policy fails its own certificate (never returned).
        """
        from .gmm import fit_damm

        if isinstance(demo, Demonstration) and demo.dim != 3:
            raise DemonstrationError("Se3Policy needs a 3D demonstration")
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        dset = make_demo_set(demo)
        single = dset.n_demos == 1
        one = dset.reference
        x = np.asarray(one.positions) if single else dset.positions
        xdot = one.velocities() if single else dset.velocities()
        tids = None if single else dset.trajectory_ids
        if rate_per_duration is None:
            rate_per_duration = DEFAULT_RATE_PER_DURATION
        if position_rate_per_duration is None:
            position_rate_per_duration = DEFAULT_POSITION_RATE_PER_DURATION
        rate = certified_rate_for(dset, rate_per_duration)
        pos_rate = certified_rate_for(dset, position_rate_per_duration)
        clustering = fit_damm(x, xdot, n_components=n_components, seed=seed, trajectory_ids=tids)
        timings["clustering_s"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        pos = fit_lpvds(
            x,
            xdot,
            clustering.mixture,
            attractor=dset.goal[:3] if not single else x[-1],
            p_method=p_method,
            labels=clustering.labels,
            rate=pos_rate,
        )
        timings["position_ds_s"] = time.perf_counter() - t1
        t2 = time.perf_counter()
        ori_kw: dict[str, Any] = (
            {} if orientation_prior_scale is None else {"prior_scale": orientation_prior_scale}
        )
        if not single:
            ori_kw["trajectory_ids"] = tids
            ori_kw["attractor"] = dset.goal[3:]
        ori = fit_quaternion_ds(
            dset.quaternions if not single else np.asarray(one.quaternions),
            np.concatenate([np.asarray(d.t) for d in dset.demos]),
            clustering.labels,
            p_method=orientation_p_method,
            rate=rate,
            **ori_kw,
        )
        timings["orientation_ds_s"] = time.perf_counter() - t2
        meta: dict[str, Any] = {
            "demo": one.name if single else " + ".join(dset.source_names),
            "n_components": int(clustering.mixture.n_components),
            "p_method": p_method,
            "orientation_p_method": orientation_p_method,
            "rate_per_duration": float(rate_per_duration),
            "position_rate_per_duration": float(position_rate_per_duration),
            "seed": seed,
            "timings": timings,
        }
        if not single:
            meta["demos"] = dset.provenance()
            meta["demo_ranges"] = [list(r) for r in dset.ranges]
        policy = cls(position=pos, orientation=ori, orientation_dt=orientation_dt, meta=meta)
        report = policy.certify(n_samples=certify_samples)
        if not report.ok:
            raise CertificateError("learned policy failed its certificate: " + report.summary())
        return policy, clustering.labels

    def certify(self, **kwargs: Any) -> CertificateReport:
        """Stability certificate of this policy (see :func:`emp_core.ds.certificate.certify`)."""
        return certify(self, **kwargs)

    # ------------------------------------------------------------------ evaluation
    @property
    def n_components(self) -> int:
        return int(self.position.mixture.n_components)

    @property
    def attractor_pose(self) -> NDArray[np.float64]:
        """(7,) target pose (x*, q*)."""
        return np.concatenate(
            [np.asarray(self.position.attractor), np.asarray(self.orientation.attractor)]
        )

    def velocity(self, pose: npt.ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Desired (linear velocity (3,) [m/s], angular velocity (3,) [rad/s]) at ``pose`` (7,).

        Both are expressed in the base frame. The pose quaternion is normalised.
        """
        p = check_pose(pose)
        return self._velocity(p)

    def _velocity(self, p: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Unchecked :meth:`velocity` for the control loop (p: (7,), unit quaternion)."""
        v = self.position._velocity(p[:3])
        w = self.orientation.angular_velocity_impl(p[3:], self.orientation_dt)
        return v, w

    def rollout(
        self,
        start_pose: npt.ArrayLike,
        *,
        dt: float = 0.01,
        max_steps: int = 5000,
        position_tol: float = 1e-3,
        orientation_tol: float = np.deg2rad(0.5),
        max_speed: float | None = None,
    ) -> RolloutResult:
        """Integrate the policy from ``start_pose`` (7,) with explicit Euler steps of ``dt`` [s].

        Positions: ``x += f(x) dt``; orientations: ``q <- exp(omega dt) q`` (base-frame
        omega, as a robot executes it). Stops when both errors are below the tolerances
        (``status="converged"``), after ``max_steps``, or when the state stops being finite.
        ``max_speed`` [m/s] optionally saturates the linear velocity, as a controller would.
        """
        p = check_pose(start_pose)
        if dt <= 0 or not np.isfinite(dt):
            raise ValueError(f"Expected dt > 0, got {dt}")
        x_att = np.asarray(self.position.attractor)
        q_att = np.asarray(self.orientation.attractor)
        poses = [p.copy()]
        status = "max_steps"
        for _ in range(int(max_steps)):
            v, w = self._velocity(p)
            if max_speed is not None:
                s = np.linalg.norm(v)
                if s > max_speed:
                    v = v * (max_speed / s)
            p = p.copy()
            p[:3] = p[:3] + v * dt
            q = quat_multiply(quaternion_from_rotvec(w * dt), p[3:])
            p[3:] = q / np.linalg.norm(q)
            if not np.all(np.isfinite(p)):
                status = "diverged"
                break
            poses.append(p)
            if (
                np.linalg.norm(p[:3] - x_att) < position_tol
                and quaternion_distance(p[3:], q_att) < orientation_tol
            ):
                status = "converged"
                break
        arr = np.asarray(poses)
        last = arr[-1]
        return RolloutResult(
            poses=arr,
            t=np.arange(arr.shape[0], dtype=np.float64) * float(dt),
            converged=status == "converged",
            position_error=float(np.linalg.norm(last[:3] - x_att))
            if np.all(np.isfinite(last))
            else float("inf"),
            orientation_error=float(quaternion_distance(last[3:], q_att))
            if np.all(np.isfinite(last))
            else float("inf"),
            status=status,
        )

    # ------------------------------------------------------------------ files
    def to_arrays(self) -> dict[str, NDArray]:
        """The file payload (see :data:`FILE_FORMAT`)."""
        pos, ori = self.position, self.orientation
        header = {
            "format": "emp-se3-policy",
            "version": FILE_VERSION,
            "orientation_dt": self.orientation_dt,
            "position_rate": float(pos.rate),
            "orientation_rate": float(ori.rate),
            "meta": self.meta,
        }
        return {
            "header": np.array(json.dumps(header, default=_json_default)),
            "pos_priors": np.asarray(pos.mixture.priors),
            "pos_means": np.asarray(pos.mixture.means),
            "pos_covariances": np.asarray(pos.mixture.covariances),
            "pos_A": np.asarray(pos.A),
            "pos_P": np.asarray(pos.P),
            "pos_attractor": np.asarray(pos.attractor),
            "ori_priors": np.asarray(ori.mixture.priors),
            "ori_means": np.asarray(ori.mixture.means),
            "ori_covariances": np.asarray(ori.mixture.covariances),
            "ori_A": np.asarray(ori.A),
            "ori_P": np.asarray(ori.P),
            "ori_attractor": np.asarray(ori.attractor),
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray]) -> Se3Policy:
        """Inverse of :meth:`to_arrays`; raises PolicyFileError on malformed content."""
        try:
            header = json.loads(str(arrays["header"]))
            if header.get("format") != "emp-se3-policy":
                raise PolicyFileError(
                    f"not an emp-se3-policy file (format={header.get('format')!r})"
                )
            version = int(header.get("version", -1))
            if version not in (1, FILE_VERSION):
                raise PolicyFileError(f"unsupported policy file version {header.get('version')}")
            pos = LpvDs(
                mixture=GaussianMixture(
                    arrays["pos_priors"], arrays["pos_means"], arrays["pos_covariances"]
                ),
                A=np.asarray(arrays["pos_A"], dtype=float),
                attractor=np.asarray(arrays["pos_attractor"], dtype=float),
                P=np.asarray(arrays["pos_P"], dtype=float),
                rate=float(header.get("position_rate", 0.0)),
            )
            ori = QuaternionDs(
                mixture=GaussianMixture(
                    arrays["ori_priors"], arrays["ori_means"], arrays["ori_covariances"]
                ),
                A=np.asarray(arrays["ori_A"], dtype=float),
                attractor=np.asarray(arrays["ori_attractor"], dtype=float),
                P=np.asarray(arrays["ori_P"], dtype=float) if version >= 2 else None,
                rate=float(header.get("orientation_rate", 0.0)),
            )
        except KeyError as exc:
            raise PolicyFileError(f"policy file lacks array {exc}") from exc
        except (ValueError, TypeError, json.JSONDecodeError) as exc:
            if isinstance(exc, PolicyFileError):
                raise
            raise PolicyFileError(f"malformed policy file: {exc}") from exc
        return cls(
            position=pos,
            orientation=ori,
            orientation_dt=float(header.get("orientation_dt", 0.01)),
            meta=dict(header.get("meta", {})),
        )

    def save(self, path: str | Path) -> Path:
        """Write the policy to ``path`` (``.npz``); returns the path written."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(".npz")
        np.savez(path, **self.to_arrays())  # type: ignore[arg-type]  # numpy stubs: **kwds
        return path

    @classmethod
    def load(cls, path: str | Path, *, verify: bool = True) -> Se3Policy:
        """Read a policy file; with ``verify`` (default) the certificate must pass."""
        path = Path(path)
        if not path.is_file():
            raise PolicyFileError(f"policy file not found: {path}")
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise PolicyFileError(f"cannot read policy file {path}: {exc}") from exc
        policy = cls.from_arrays(arrays)
        if verify:
            report = policy.certify()
            if not report.ok:
                raise CertificateError(
                    f"policy file {path} fails its certificate: {report.summary()}"
                )
        return policy


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
