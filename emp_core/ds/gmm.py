"""Directionality-aware clustering of demonstrations into an ordered Gaussian mixture.

In the spirit of DAMM (Sun, Gao, Figueroa, "Directionality-aware mixture model parallel
sampling for efficient linear parameter varying dynamical system learning", 2024), each
sample is described by its position ``x`` (N, d) [m] and the direction of its velocity
``u = v / |v|`` (a unit vector). A component is a Gaussian in position times a von
Mises-Fisher (vMF) distribution on the direction, so two points that are close but move
in different directions fall into different components. The returned mixture is the
POSITION part only (what an LPV-DS schedules on), ordered along the demonstration.

Algorithm (deterministic: no random numbers are drawn)
------------------------------------------------------
1. Directions. ``u_n = v_n / |v_n|`` where the speed exceeds ``min_speed`` times the
   trajectory's median speed; slower samples (e.g. LASA near its attractor) have an
   undefined direction and enter the position part only.
2. Over-segmentation. Each trajectory is cut into ``n_init_segments`` contiguous pieces
   of equal length in the coordinate ``(arc length fraction + time fraction) / 2`` (so
   pauses and fast stretches both get pieces), each of at least ``min_samples`` samples.
3. Agglomeration. Pieces are nodes of a graph whose edges join pieces consecutive in time
   and, for several trajectories, each piece to its two nearest pieces (by mean position)
   of every other trajectory. The edge whose merge raises the hard-assignment negative
   log-likelihood least is merged, repeatedly, down to one component. The likelihood of a
   component with ``n`` samples is that of prior ``n / N``, a Gaussian with maximum
   likelihood mean and covariance plus ``(cov_floor * scale)^2 I`` (``scale`` = RMS
   distance of the positions from their centroid, so a straight segment keeps a
   well-conditioned covariance), and, weighted by ``direction_weight``, a vMF with maximum
   likelihood mean direction and concentration (Banerjee et al. 2005 approximation,
   capped at ``kappa_max``).
4. Choice of K (``n_components=None``). Along the merge path the criterion
   ``BIC(K) = (N_eff / N) * NLL(K) + 0.5 * p * K * log(N_eff)`` is evaluated, with ``p``
   the free parameters of one component (prior, mean, covariance, vMF direction and
   concentration) and ``N_eff = effective_samples``. Samples of a densely sampled
   trajectory are strongly correlated; tempering the data term to a fixed effective sample
   count makes K independent of the sampling rate and of how many similar demonstrations
   are stacked, while the penalty keeps K from growing with the demo's detail beyond the
   covariance floor. K minimising the criterion (within ``[min_components,
   max_components]``) is kept. An explicit ``n_components`` stops the merging at exactly
   that K.
5. Refinement. Piece boundaries are quantised to the over-segmentation, so each
   trajectory is re-aligned ``n_refine`` times to its sequence of components (a left-to-
   right Viterbi pass over the per-sample joint position + direction log-likelihood,
   every run keeping at least ``min_samples`` samples), and the components re-estimated.
6. Ordering. Components are sorted by the mean arc-length phase (0 at a trajectory's
   start, 1 at its end) of their samples: component 0 covers the start, K-1 the end
   (the attractor). For one trajectory the labels are contiguous in time and consecutive
   components are neighbours along the path. For several (demonstrations of one task from
   different starts) the order is that of the mixture's flow: a component shared by the
   trajectories sits at its mean phase among them, and two consecutive components may lie on
   different trajectories at the same phase (the elastic step builds its chain in this
   order, :mod:`emp_core.adapt.elastic`).

The choice of a deterministic agglomeration over DAMM's collapsed Gibbs sampler follows
from what the rest of the pipeline needs: identical output for identical input, a chain of
Gaussians along the demonstration for elastic editing, and a few milliseconds per demo.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray
from scipy.special import gammaln, ive

from emp_core._validate import positive, readonly
from emp_core.exceptions import DemonstrationError, InvalidInputError

from .mixture import GaussianMixture

__all__ = ["ClusteringResult", "fit_damm"]

# Defaults (documented in fit_damm).
N_INIT_SEGMENTS = 40
MIN_SAMPLES = 4
COV_FLOOR = 0.03
DIRECTION_WEIGHT = 1.0
KAPPA_MAX = 50.0
MIN_SPEED = 0.05
EFFECTIVE_SAMPLES = 100.0
N_REFINE = 2
N_CROSS_NEIGHBOURS = 2


@dataclass(frozen=True, eq=False)
class ClusteringResult:
    """Output of :func:`fit_damm`: an ordered position-space mixture and diagnostics.

    Attributes
    ----------
    mixture : GaussianMixture
        K Gaussians in position space, priors (K,), means (K, d) [m], covariances
        (K, d, d) [m^2], ordered along the demonstration (0 = start, K-1 = attractor end).
    labels : NDArray[np.int64]
        (N,) component of each sample (hard assignment), in the same order.
    directions : NDArray[np.float64]
        (K, d) unit mean velocity direction of each component.
    concentrations : NDArray[np.float64]
        (K,) vMF concentration of the directions of each component (0 = no preferred
        direction, at most ``kappa_max``).
    phases : NDArray[np.float64]
        (K,) mean arc-length phase of each component's samples, in [0, 1], increasing.
    spans : NDArray[np.int64]
        (K, 2) first and last row index (into the input arrays) holding each label.
    criterion : NDArray[np.float64]
        (M,) value of the selection criterion for K = 1 .. M along the merge path
        (NaN where not evaluated). Lowest = chosen K when K was picked automatically.
    """

    mixture: GaussianMixture
    labels: NDArray[np.int64]
    directions: NDArray[np.float64]
    concentrations: NDArray[np.float64]
    phases: NDArray[np.float64]
    spans: NDArray[np.int64]
    criterion: NDArray[np.float64]

    def __post_init__(self) -> None:
        K = self.mixture.n_components
        for nm, shape in (("directions", (K, self.mixture.dim)), ("concentrations", (K,)),
                          ("phases", (K,)), ("spans", (K, 2))):
            arr = getattr(self, nm)
            if np.shape(arr) != shape:
                raise InvalidInputError(f"Expected {nm} with shape {shape}, got {np.shape(arr)}")
        for nm in ("labels", "directions", "concentrations", "phases", "spans", "criterion"):
            object.__setattr__(self, nm, readonly(getattr(self, nm)))

    @property
    def n_components(self) -> int:
        return self.mixture.n_components


# --------------------------------------------------------------------------- likelihoods


def _log_vmf_norm(kappa: NDArray[np.float64] | float, d: int) -> NDArray[np.float64]:
    """log C_d(kappa) of the vMF density C_d(kappa) exp(kappa m^T u) on S^(d-1)."""
    k = np.maximum(np.asarray(kappa, dtype=float), 1e-12)
    nu = 0.5 * d - 1.0
    # log I_nu(k) = log ive(nu, k) + k  (exponentially scaled: no overflow)
    out = nu * np.log(k) - 0.5 * d * np.log(2.0 * np.pi) - (np.log(ive(nu, k)) + k)
    # kappa -> 0: uniform density 1 / area(S^(d-1)) = Gamma(d/2) / (2 pi^(d/2))
    uniform = gammaln(0.5 * d) - np.log(2.0) - 0.5 * d * np.log(np.pi)
    return np.where(np.asarray(kappa) < 1e-8, uniform, out)


def _kappa_from_rbar(rbar: NDArray[np.float64], d: int, kappa_max: float) -> NDArray[np.float64]:
    """Banerjee et al. (2005) approximation of the ML vMF concentration, capped."""
    r = np.clip(rbar, 0.0, 1.0 - 1e-12)
    return np.minimum(r * (d - r * r) / (1.0 - r * r), kappa_max)


@dataclass(frozen=True)
class _Model:
    """Constants of one fit: dimension, covariance floor, weights, total sample count."""

    d: int
    floor: float
    direction_weight: float
    kappa_max: float
    n_total: float


def _nll(m: _Model, n: NDArray, sx: NDArray, sxx: NDArray, nu: NDArray, su: NDArray) -> NDArray:
    """Hard-assignment negative log-likelihood of clusters given sufficient statistics.

    Batched over a leading axis B: n (B,), sx (B, d), sxx (B, d, d), nu (B,), su (B, d).
    """
    d = m.d
    mu = sx / n[:, None]
    S = sxx / n[:, None, None] - mu[:, :, None] * mu[:, None, :]
    ev = np.clip(np.linalg.eigvalsh(S), 0.0, None)
    # 0.5 n (d log 2 pi + log det(S + f I) + tr((S + f I)^-1 S))
    gauss = 0.5 * n * (d * np.log(2.0 * np.pi) + np.sum(np.log(ev + m.floor), axis=1)
                       + np.sum(ev / (ev + m.floor), axis=1))
    prior = -n * np.log(n / m.n_total)
    has = nu > 0
    nu_safe = np.where(has, nu, 1.0)
    rbar = np.linalg.norm(su, axis=1) / nu_safe
    kappa = _kappa_from_rbar(rbar, d, m.kappa_max)
    vmf = np.where(has, -nu * (_log_vmf_norm(kappa, d) + kappa * rbar), 0.0)
    return gauss + prior + m.direction_weight * vmf


# ------------------------------------------------------------------------------ helpers


def _check_inputs(positions, velocities, trajectory_ids):
    x = np.array(positions, dtype=float, copy=True)
    v = np.array(velocities, dtype=float, copy=True)
    if x.ndim != 2 or x.shape[1] < 2:
        raise InvalidInputError(f"Expected positions with shape (N, d), d >= 2, got {x.shape}")
    if v.shape != x.shape:
        raise InvalidInputError(f"Expected velocities with shape {x.shape}, got {v.shape}")
    for nm, a in (("positions", x), ("velocities", v)):
        if not np.all(np.isfinite(a)):
            raise InvalidInputError(f"Expected finite {nm}")
    N = x.shape[0]
    if trajectory_ids is None:
        tid = np.zeros(N, dtype=np.int64)
    else:
        raw = np.asarray(trajectory_ids)
        if raw.shape != (N,):
            raise InvalidInputError(f"Expected trajectory_ids with shape ({N},), got {raw.shape}")
        if not np.issubdtype(raw.dtype, np.integer):
            raise InvalidInputError(f"Expected integer trajectory_ids, got dtype {raw.dtype}")
        tid = raw.astype(np.int64)
    if N == 0:
        raise DemonstrationError("Expected at least one sample")
    change = np.flatnonzero(np.diff(tid) != 0) + 1
    starts = np.concatenate([[0], change])
    if len(np.unique(tid)) != len(starts):
        raise InvalidInputError("Expected the samples of each trajectory to be consecutive rows")
    ends = np.concatenate([change, [N]])
    return x, v, list(zip(starts.tolist(), ends.tolist(), strict=True))


def _check_count(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or int(value) < minimum:
        raise InvalidInputError(f"Expected {name} to be an integer >= {minimum}, got {value!r}")
    return int(value)


def _segment_edges(arc: NDArray[np.float64], n_seg: int, min_samples: int) -> list[int]:
    """Edges [0, e_1, ..., n] of n_seg contiguous pieces of one trajectory (local indices)."""
    n = arc.shape[0]
    total = arc[-1]
    frac_s = arc / total if total > 0.0 else np.zeros(n)
    c = 0.5 * (frac_s + np.arange(n) / max(n - 1, 1))
    targets = np.searchsorted(c, np.arange(1, n_seg) / n_seg, side="left")
    edges = [0]
    for e in targets.tolist():
        if e - edges[-1] >= min_samples and n - e >= min_samples:
            edges.append(int(e))
    edges.append(n)
    return edges


def _viterbi_runs(loglik: NDArray[np.float64], runs: list[int], min_len: int) -> NDArray[np.int64]:
    """Left-to-right alignment of the samples of one trajectory to a run sequence.

    loglik (n, K) per-sample log-likelihoods, runs: component of each run in time order.
    Each run expands into ``min_len`` chained states, the last one with a self-loop, so a
    run keeps at least ``min_len`` samples. Returns the (n,) component of each sample.
    """
    n = loglik.shape[0]
    m = len(runs)
    S = m * min_len
    comp = np.repeat(np.asarray(runs, dtype=np.int64), min_len)
    loop = np.zeros(S, dtype=bool)
    loop[min_len - 1::min_len] = True
    emis = loglik[:, comp]  # (n, S)
    D = np.full(S, -np.inf)
    D[0] = emis[0, 0]
    stay = np.zeros((n, S), dtype=bool)
    adv = np.full(S, -np.inf)
    for i in range(1, n):
        adv[1:] = D[:-1]
        st = loop & (D >= adv)
        stay[i] = st
        D = np.where(st, D, adv) + emis[i]
    s = S - 1
    states = np.empty(n, dtype=np.int64)
    for i in range(n - 1, -1, -1):
        states[i] = s
        if i > 0 and not stay[i, s]:
            s -= 1
    return comp[states]


# ------------------------------------------------------------------------------ public


def fit_damm(
    positions: npt.ArrayLike,
    velocities: npt.ArrayLike,
    *,
    n_components: int | None = None,
    trajectory_ids: npt.ArrayLike | None = None,
    seed: int = 0,
    n_init_segments: int = N_INIT_SEGMENTS,
    min_samples: int = MIN_SAMPLES,
    cov_floor: float = COV_FLOOR,
    direction_weight: float = DIRECTION_WEIGHT,
    kappa_max: float = KAPPA_MAX,
    min_speed: float = MIN_SPEED,
    effective_samples: float = EFFECTIVE_SAMPLES,
    min_components: int = 1,
    max_components: int | None = None,
    n_refine: int = N_REFINE,
) -> ClusteringResult:
    """Cluster demonstrations on position + velocity direction into ordered Gaussians.

    See the module docstring for the algorithm.

    Parameters
    ----------
    positions : array_like, shape (N, d)
        Positions [m] (any consistent length unit works: every threshold is relative),
        d >= 2. With several trajectories, the samples of one trajectory are consecutive
        rows in time order, each ending at (or near) the attractor.
    velocities : array_like, shape (N, d)
        Velocities [m/s] of the same samples (only their direction and relative speed are
        used). Zero or tiny velocities are allowed.
    n_components : int or None, default None
        None picks K by the tempered BIC (module docstring, step 4); an int forces exactly
        that K (requires enough samples: K * min_samples per trajectory at least).
    trajectory_ids : array_like of int, shape (N,), optional
        Trajectory of each sample (LASA "all" protocol); default: one trajectory.
    seed : int, default 0
        Accepted for interface compatibility with sampling-based DAMM; the algorithm is
        deterministic and draws no random numbers, so the result does not depend on it.
    n_init_segments : int, default 40
        Pieces per trajectory before merging (raised to 2 * n_components when forced).
    min_samples : int, default 4
        Minimum samples per piece and per run of a component along a trajectory.
    cov_floor : float, default 0.03
        Standard deviation added to every covariance (as ``cov_floor^2 scale^2 I``), as a
        fraction of the data's RMS radius ``scale``; sets the spatial resolution.
    direction_weight : float, default 1.0
        Weight of the vMF direction log-likelihood relative to the position Gaussian
        (0 = position-only clustering).
    kappa_max : float, default 50.0
        Cap on the vMF concentration (50 ~ 8 deg angular spread in 3D).
    min_speed : float, default 0.05
        Samples slower than this fraction of their trajectory's median speed have no
        direction.
    effective_samples : float, default 100.0
        Effective number of independent samples the data term of the criterion counts
        (larger = more components).
    min_components, max_components : int, default 1 and None (no limit)
        Bounds of the automatic choice of K (ignored when n_components is given).
    n_refine : int, default 2
        Boundary re-alignment passes (0 = keep the over-segmentation's boundaries).

    Returns
    -------
    ClusteringResult
        The position-space :class:`~emp_core.ds.mixture.GaussianMixture` ordered along the
        demonstration, the (N,) labels and diagnostics.

    Raises
    ------
    InvalidInputError
        Bad shapes, non-finite values, non-consecutive trajectories, bad hyper-parameters,
        or a forced K the data cannot support.
    DemonstrationError
        A trajectory is too short or does not move.
    """
    del seed  # deterministic by construction (see docstring)
    x, v, trajs = _check_inputs(positions, velocities, trajectory_ids)
    min_samples = _check_count("min_samples", min_samples, 1)
    n_init_segments = _check_count("n_init_segments", n_init_segments, 1)
    min_components = _check_count("min_components", min_components, 1)
    n_refine = _check_count("n_refine", n_refine, 0)
    if max_components is not None:
        max_components = _check_count("max_components", max_components, min_components)
    if n_components is not None:
        n_components = _check_count("n_components", n_components, 1)
        n_init_segments = max(n_init_segments, 2 * n_components)
    cov_floor = positive(cov_floor, "cov_floor")
    direction_weight = positive(direction_weight, "direction_weight", allow_zero=True)
    kappa_max = positive(kappa_max, "kappa_max")
    min_speed = positive(min_speed, "min_speed", allow_zero=True)
    effective_samples = positive(effective_samples, "effective_samples")

    N, d = x.shape
    scale = float(np.sqrt(np.mean(np.sum((x - x.mean(axis=0)) ** 2, axis=1))))
    if scale <= 0.0:
        raise DemonstrationError("The positions do not move: cannot cluster a single point")
    model = _Model(d=d, floor=(cov_floor * scale) ** 2, direction_weight=direction_weight,
                   kappa_max=kappa_max, n_total=float(N))

    # 1. directions and arc-length phase, per trajectory
    speed = np.linalg.norm(v, axis=1)
    valid = np.zeros(N, dtype=bool)
    phase = np.zeros(N)
    piece_edges: list[int] = []  # global start index of every piece
    piece_traj: list[int] = []
    for j, (a, b) in enumerate(trajs):
        if b - a < 2 * min_samples:
            raise DemonstrationError(
                f"Trajectory {j} has {b - a} samples, need >= {2 * min_samples}")
        med = float(np.median(speed[a:b]))
        if med <= 0.0:
            raise DemonstrationError(f"Trajectory {j} has zero median speed: no motion")
        valid[a:b] = speed[a:b] > min_speed * med
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(x[a:b], axis=0), axis=1))])
        phase[a:b] = arc / arc[-1] if arc[-1] > 0.0 else np.linspace(0.0, 1.0, b - a)
        edges = _segment_edges(arc, n_init_segments, min_samples)
        piece_edges.extend(a + e for e in edges[:-1])
        piece_traj.extend([j] * (len(edges) - 1))
    u = np.zeros_like(v)
    u[valid] = v[valid] / speed[valid, None]

    M = len(piece_edges)
    if n_components is not None and n_components > M:
        raise InvalidInputError(
            f"n_components={n_components} exceeds the {M} pieces the data supports "
            f"(min_samples={min_samples})")

    # 2. sufficient statistics of the pieces
    starts = np.asarray(piece_edges)
    st_n = np.diff(np.append(starts, N)).astype(float)
    st_sx = np.add.reduceat(x, starts, axis=0)
    st_sxx = np.add.reduceat(x[:, :, None] * x[:, None, :], starts, axis=0)
    st_nu = np.add.reduceat(valid.astype(float), starts)
    st_su = np.add.reduceat(u, starts, axis=0)

    # 3. graph: temporal neighbours + nearest pieces of the other trajectories
    ptraj = np.asarray(piece_traj)
    edges_set: set[tuple[int, int]] = set()
    for i in range(M - 1):
        if ptraj[i] == ptraj[i + 1]:
            edges_set.add((i, i + 1))
    if len(trajs) > 1:
        pmean = st_sx / st_n[:, None]
        dist = np.linalg.norm(pmean[:, None, :] - pmean[None, :, :], axis=2)
        for j in range(len(trajs)):
            cols = np.flatnonzero(ptraj == j)
            rows = np.flatnonzero(ptraj != j)
            k = min(N_CROSS_NEIGHBOURS, cols.size)
            nearest = cols[np.argsort(dist[np.ix_(rows, cols)], axis=1, kind="stable")[:, :k]]
            for r, nb in zip(rows.tolist(), nearest.tolist(), strict=True):
                for c in nb:
                    edges_set.add((min(r, c), max(r, c)))
    neigh: list[set[int]] = [set() for _ in range(M)]
    for a, b in edges_set:
        neigh[a].add(b)
        neigh[b].add(a)

    node_nll = _nll(model, st_n, st_sx, st_sxx, st_nu, st_su)
    total_nll = float(np.sum(node_nll))
    edge_list = sorted(edges_set)
    ea = np.array([e[0] for e in edge_list], dtype=np.int64)
    eb = np.array([e[1] for e in edge_list], dtype=np.int64)
    merged_nll = _nll(model, st_n[ea] + st_n[eb], st_sx[ea] + st_sx[eb], st_sxx[ea] + st_sxx[eb],
                      st_nu[ea] + st_nu[eb], st_su[ea] + st_su[eb]) if edge_list else np.zeros(0)
    heap = [(float(merged_nll[i] - node_nll[a] - node_nll[b]), a, b, 0, 0)
            for i, (a, b) in enumerate(edge_list)]
    heapq.heapify(heap)
    version = np.zeros(M, dtype=np.int64)
    alive = np.ones(M, dtype=bool)
    parent = np.arange(M)

    n_eff = min(effective_samples, float(N))
    p = 1 + d + d * (d + 1) // 2 + (d - 1) + 1
    criterion = np.full(M, np.nan)

    def crit(nll: float, k: int) -> float:
        return (n_eff / N) * nll + 0.5 * p * k * np.log(n_eff)

    criterion[M - 1] = crit(total_nll, M)
    snapshots: dict[int, NDArray[np.int64]] = {M: parent.copy()}
    target = n_components if n_components is not None else 1
    n_alive = M
    while n_alive > target and heap:
        cost, a, b, va, vb = heapq.heappop(heap)
        if not (alive[a] and alive[b]) or version[a] != va or version[b] != vb:
            continue
        # merge b into a
        st_n[a] += st_n[b]
        st_sx[a] += st_sx[b]
        st_sxx[a] += st_sxx[b]
        st_nu[a] += st_nu[b]
        st_su[a] += st_su[b]
        alive[b] = False
        parent[parent == b] = a
        version[a] += 1
        node_nll[a] = node_nll[a] + node_nll[b] + cost
        total_nll += cost
        neigh[a] |= neigh[b]
        neigh[a] -= {a, b}
        for c in neigh[b]:
            neigh[c].discard(b)
            if c != a:
                neigh[c].add(a)
        neigh[b] = set()
        n_alive -= 1
        nbs = sorted(neigh[a])
        if nbs:
            nb = np.asarray(nbs)
            mn = _nll(model, st_n[a] + st_n[nb], st_sx[a] + st_sx[nb], st_sxx[a] + st_sxx[nb],
                      st_nu[a] + st_nu[nb], st_su[a] + st_su[nb])
            for c, val in zip(nbs, mn.tolist(), strict=True):
                lo, hi = (a, c) if a < c else (c, a)
                heapq.heappush(heap, (val - node_nll[a] - node_nll[c], lo, hi,
                                      int(version[lo]), int(version[hi])))
        criterion[n_alive - 1] = crit(total_nll, n_alive)
        snapshots[n_alive] = parent.copy()
    if n_components is not None:
        if n_alive != n_components:
            raise InvalidInputError(f"Could not reach n_components={n_components}")
        K_sel = n_components
    else:
        ks = np.arange(1, M + 1)
        ok = ~np.isnan(criterion) & (ks >= min_components)
        if max_components is not None:
            ok &= ks <= max_components
        if not np.any(ok):
            raise InvalidInputError(
                f"No K in [{min_components}, {max_components}] is reachable with {M} pieces")
        K_sel = int(ks[ok][np.argmin(criterion[ok])])
    piece_root = snapshots[K_sel]
    sample_piece = np.repeat(np.arange(M), np.diff(np.append(starts, N)).astype(np.int64))
    _, labels = np.unique(piece_root[sample_piece], return_inverse=True)
    labels = labels.astype(np.int64)

    # 5. refinement: re-align boundaries per trajectory, re-estimate
    for _ in range(n_refine):
        stats = _label_stats(model, x, u, valid, labels, K_sel)
        loglik = _sample_loglik(model, x, u, valid, stats)
        new = labels.copy()
        for a, b in trajs:
            lab = labels[a:b]
            cut = np.flatnonzero(np.diff(lab) != 0) + 1
            runs = lab[np.concatenate([[0], cut])].tolist()
            if len(runs) * min_samples > b - a:
                continue
            new[a:b] = _viterbi_runs(loglik[a:b], runs, min_samples)
        if np.any(np.bincount(new, minlength=K_sel) < min_samples) or np.array_equal(new, labels):
            break
        labels = new

    # 6. order by mean phase
    cnt = np.bincount(labels, minlength=K_sel).astype(float)
    mean_phase = np.bincount(labels, weights=phase, minlength=K_sel) / cnt
    order = np.argsort(mean_phase, kind="stable")
    rank = np.empty(K_sel, dtype=np.int64)
    rank[order] = np.arange(K_sel)
    labels = rank[labels]
    stats = _label_stats(model, x, u, valid, labels, K_sel)
    mixture = GaussianMixture(priors=stats["priors"], means=stats["means"],
                              covariances=stats["covariances"])
    idx = np.arange(N)
    spans = np.stack([np.array([idx[labels == k].min(), idx[labels == k].max()])
                      for k in range(K_sel)]).astype(np.int64)
    return ClusteringResult(mixture=mixture, labels=labels, directions=stats["directions"],
                            concentrations=stats["kappas"], phases=mean_phase[order],
                            spans=spans, criterion=criterion)


def _label_stats(model: _Model, x, u, valid, labels, K) -> dict[str, NDArray[np.float64]]:
    """Per-component priors, means, floored covariances, mean directions, vMF kappas."""
    N, d = x.shape
    cnt = np.bincount(labels, minlength=K).astype(float)
    means = np.stack([np.bincount(labels, weights=x[:, i], minlength=K) for i in range(d)], 1)
    means = means / cnt[:, None]
    covs = np.empty((K, d, d))
    su = np.zeros((K, d))
    nu = np.bincount(labels, weights=valid.astype(float), minlength=K)
    for k in range(K):
        sel = labels == k
        diff = x[sel] - means[k]
        covs[k] = diff.T @ diff / cnt[k] + model.floor * np.eye(d)
        su[k] = u[sel].sum(axis=0)
    norm = np.linalg.norm(su, axis=1)
    directions = np.where(norm[:, None] > 0.0, su / np.where(norm > 0.0, norm, 1.0)[:, None], 0.0)
    rbar = np.where(nu > 0, norm / np.where(nu > 0, nu, 1.0), 0.0)
    kappas = _kappa_from_rbar(rbar, d, model.kappa_max)
    return {"priors": cnt / N, "means": means, "covariances": covs, "directions": directions,
            "kappas": kappas}


def _sample_loglik(model: _Model, x, u, valid, stats) -> NDArray[np.float64]:
    """(N, K) joint log-likelihood log pi_k + log N(x | k) + w [valid] log vMF(u | k)."""
    gm = GaussianMixture(priors=stats["priors"], means=stats["means"],
                         covariances=stats["covariances"])
    ll = gm._log_joint(x)
    kap = stats["kappas"]
    vm = _log_vmf_norm(kap, model.d)[None, :] + kap[None, :] * (u @ stats["directions"].T)
    return ll + model.direction_weight * np.where(valid[:, None], vm, 0.0)
