"""Laplacian editing of the Gaussian chain of an ordered mixture (the geometry of EMP).

Notation (d = 3 for positions and for quaternion chart coordinates)
-------------------------------------------------------------------
* An ordered mixture of K Gaussians (component 0 at the start of the demonstration,
  K-1 at the attractor) defines a **chain** of K+1 nodes (K+1, d):
  ``p_0`` = demonstration start, ``p_k`` (k = 1..K-1) = the **joint** between Gaussians
  k-1 and k (the mean of their product, :func:`joints_from_mixture`), ``p_K`` =
  attractor. Segment k (``p_k -> p_{k+1}``) carries Gaussian k.
* ``L`` is the symmetric Laplacian of the path graph on the nodes (uniform weights,
  ``(L p)_i = 2 p_i - p_{i-1} - p_{i+1}``, ``p_0 - p_1`` and ``p_K - p_{K-1}`` at the
  ends), ``Delta = L p`` the **differential coordinates** (the local shape).

Editing (:class:`ChainEditor`)
------------------------------
The first ``s`` segments are held rigidly in the start frame and the last ``e`` segments in
the end frame (``s = e = 1`` by default: nodes 0, 1 and K-1, K fixed). Given the new places
of those fixed nodes and one rotation per node, the edited chain solves
``min || L p' - R_i Delta_i ||^2`` over the free nodes (hard constraints on the fixed ones).
This is a linear least-squares problem whose matrix depends on the chain only: its
pseudo-inverse is computed once in the constructor and each edit is one small matrix
product.

* Per-node rotations: by default the geodesic interpolation ``R(s_i) = slerp(R_start,
  R_end, s_i)`` at the node's normalised arc length ``s_i`` (0 at the start, 1 at the
  attractor), so a rigid motion of both ends by the same rotation is reproduced exactly.
  Optionally ``refine_iterations`` ARAP-style local/global steps re-estimate each node's
  rotation from its two incident edges (a Procrustes fit regularised towards the
  interpolated rotation) and solve again.
* Overlapping blocks (short chains, ``K = 2``): a node cannot follow both frames; the
  **end** wins (the approach to the target is what the task is about). For ``K = 2`` with
  one segment per block, node 1 follows the end frame and the first segment stretches and
  turns to meet the new start. There may be no free node at all (``K = 3``): then the chain
  is given by the blocks and the segment between them.
* Shape error: ``|| L p' - R_i Delta_i ||_F / || Delta ||_F`` with the rotations actually
  used (0 for a rigid motion of the whole chain).

Segment maps (:func:`segment_maps`)
-----------------------------------
Each segment k moves by the similarity ``x -> p'_k + S_k (x - p_k)`` with
``S_k = R_k (I + (s_k - 1) u u^T)``: ``u`` the old unit direction, ``s_k`` the stretch ratio
``|p'_{k+1} - p'_k| / |p_{k+1} - p_k|`` and ``R_k`` the rotation that takes ``F_k u`` to the
new direction composed with the segment's frame rotation ``F_k`` (the start rotation for
the first segment, the end rotation for the last, the interpolated rotation at the
segment's mid arc length in between), so segments do not twist arbitrarily about their own
axis. The map sends ``p_k -> p'_k`` and ``p_{k+1} -> p'_{k+1}``; covariances transform as
``S_k Sigma S_k^T`` (SPD by construction), velocities as ``S_k v``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core._validate import readonly
from emp_core.ds.mixture import GaussianMixture
from emp_core.exceptions import InvalidInputError
from emp_core.geometry.poses import matrix_from_quaternion_floats, quat_multiply_floats
from emp_core.geometry.rotations import quaternion_from_matrix

from . import edit_kernels

__all__ = [
    "joints_from_mixture",
    "chain_nodes",
    "path_laplacian",
    "arc_length_parameters",
    "interpolate_rotations",
    "rotation_between",
    "segment_maps",
    "apply_segment_maps",
    "blend_segment_maps",
    "transform_mixture",
    "transform_mixture_impl",
    "transform_mixtures_impl",
    "ChainEdit",
    "ChainEditor",
    "ChainPair",
]

# Segments shorter than this (in the chain's units) are not stretched, only rotated.
_MIN_SEGMENT = 1e-9
_I1, _I2 = np.array([1, 2, 0]), np.array([2, 0, 1])
# (3, 9): v @ _CROSS is the row-major [v]x (cross-product matrix) of v (3,)
_CROSS = np.array(
    [
        [0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0],
        [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    ]
)
# Weight of the interpolated rotation in the ARAP-style local step (relative to the
# squared edge lengths of the node, see ChainEditor).
_ARAP_PRIOR = 0.5


# ----------------------------------------------------------------------------- chain


def joints_from_mixture(mixture: GaussianMixture) -> NDArray[np.float64]:
    """(K-1, d) joints between consecutive Gaussians of an ordered mixture.

    ``beta_k`` is the mean of the (normalised) product of Gaussians k and k+1:
    ``Sigma_t = (Sigma_k^-1 + Sigma_{k+1}^-1)^-1``,
    ``beta_k = Sigma_t (Sigma_k^-1 mu_k + Sigma_{k+1}^-1 mu_{k+1})``, computed in the
    equivalent inverse-free form
    ``beta_k = Sigma_{k+1} S^-1 mu_k + Sigma_k S^-1 mu_{k+1}``, ``S = Sigma_k + Sigma_{k+1}``.
    Units are those of the mixture (m for positions, rad for chart coordinates).
    """
    mu = np.asarray(mixture.means)
    cov = np.asarray(mixture.covariances)
    if mu.shape[0] < 2:
        return np.zeros((0, mu.shape[1]))
    Sa, Sb = cov[:-1], cov[1:]
    S = Sa + Sb
    # Sigma_b S^-1 mu_a + Sigma_a S^-1 mu_b  (S symmetric, solve once for both right-hand sides)
    rhs = np.stack([mu[:-1], mu[1:]], axis=2)  # (K-1, d, 2)
    sol = np.linalg.solve(S, rhs)
    return np.einsum("kij,kj->ki", Sb, sol[..., 0]) + np.einsum("kij,kj->ki", Sa, sol[..., 1])


def chain_nodes(
    mixture: GaussianMixture, start: npt.ArrayLike, attractor: npt.ArrayLike
) -> NDArray[np.float64]:
    """(K+1, d) chain nodes: ``start``, the K-1 joints of ``mixture``, ``attractor``."""
    s = np.asarray(start, dtype=float)
    a = np.asarray(attractor, dtype=float)
    d = mixture.dim
    if s.shape != (d,) or a.shape != (d,):
        raise InvalidInputError(
            f"Expected start and attractor with shape ({d},), got {s.shape} and {a.shape}"
        )
    return np.vstack([s[None], joints_from_mixture(mixture), a[None]])


def path_laplacian(n_nodes: int) -> NDArray[np.float64]:
    """(n, n) symmetric Laplacian ``D - W`` of the path graph with ``n >= 2`` nodes."""
    if n_nodes < 2:
        raise InvalidInputError(f"Expected a path with at least 2 nodes, got {n_nodes}")
    L = 2.0 * np.eye(n_nodes) - np.eye(n_nodes, k=1) - np.eye(n_nodes, k=-1)
    L[0, 0] = L[-1, -1] = 1.0
    return L


def arc_length_parameters(nodes: npt.ArrayLike) -> NDArray[np.float64]:
    """(n,) normalised arc length of each node along the chain, 0 at node 0, 1 at the last.

    A chain of zero length gets uniformly spaced parameters.
    """
    X = np.asarray(nodes, dtype=float)
    seg = np.linalg.norm(np.diff(X, axis=0), axis=1)
    total = float(np.sum(seg))
    if total <= _MIN_SEGMENT:
        return np.linspace(0.0, 1.0, X.shape[0])
    return np.concatenate([[0.0], np.cumsum(seg)]) / total


def interpolate_rotations(
    R_start: npt.ArrayLike, R_end: npt.ArrayLike, s: npt.ArrayLike
) -> NDArray[np.float64]:
    """(n, 3, 3) geodesic interpolation ``R_start expm(s log(R_start^T R_end))`` at s (n,).

    Uses the shorter arc (rotation angle of ``R_start^T R_end`` in [0, pi]).
    """
    qs = quaternion_from_matrix(np.asarray(R_start, dtype=float))
    qe = quaternion_from_matrix(np.asarray(R_end, dtype=float))
    return _interpolate_quaternions(qs, qe, s)


def _interpolate_quaternions(
    qs: NDArray[np.float64], qe: NDArray[np.float64], s: npt.ArrayLike
) -> NDArray[np.float64]:
    """(n, 3, 3) rotation matrices of slerp(qs, qe, s) (unit xyzw quaternions, shorter arc).

    ``R(qs) expm(s [r]x)`` with ``r = rotvec(qs^-1 qe)`` (angle in [0, pi]), Rodrigues'
    formula vectorised over s (on a few floats and one (n, 3, 3) product: this runs twice
    per elastic update).
    """
    x1, y1, z1, w1 = (float(v) for v in qs)
    q2 = [float(v) for v in qe]
    # relative rotation conj(qs) * qe, shorter arc (w >= 0)
    rx, ry, rz, rw = quat_multiply_floats((-x1, -y1, -z1, w1), q2)
    if rw < 0.0:
        rx, ry, rz, rw = -rx, -ry, -rz, -rw
    sv = math.sqrt(rx * rx + ry * ry + rz * rz)
    R0 = np.array(matrix_from_quaternion_floats((x1, y1, z1, w1)))
    ss = np.asarray(s, dtype=float)
    if sv == 0.0:
        return np.broadcast_to(R0, (ss.shape[0], 3, 3)).copy()
    angle = 2.0 * math.atan2(sv, min(rw, 1.0))
    ux, uy, uz = rx / sv, ry / sv, rz / sv
    U = np.array([[0.0, -uz, uy], [uz, 0.0, -ux], [-uy, ux, 0.0]])
    th = (angle * ss)[:, None, None]
    R_rel = np.eye(3) + np.sin(th) * U + (1.0 - np.cos(th)) * (U @ U)
    return R0 @ R_rel


def rotation_between(a: npt.ArrayLike, b: npt.ArrayLike) -> NDArray[np.float64]:
    """(..., 3, 3) minimal rotation taking unit vector(s) ``a`` to unit vector(s) ``b`` (..., 3).

    Antiparallel pairs get a half turn about an axis orthogonal to ``a``.
    """
    A = np.asarray(a, dtype=float)
    B = np.asarray(b, dtype=float)
    single = A.ndim == 1
    A = A.reshape(-1, 3)
    B = B.reshape(-1, 3)
    # a x b by components (np.cross costs ~4x more on these small arrays)
    v = A[:, _I1] * B[:, _I2] - A[:, _I2] * B[:, _I1]
    c = (A * B).sum(axis=1)
    # Rodrigues with 1 / (1 + c): R = I + [v]x + [v]x^2 / (1 + c), and for unit a, b
    # [v]x^2 = v v^T - |v|^2 I with |v|^2 = 1 - c^2: R = c I + [v]x + v v^T / (1 + c)
    anti = c < -1.0 + 1e-9
    denom = np.where(anti, 1.0, 1.0 + c)
    vs = v / denom[:, None]
    R = (v @ _CROSS).reshape(-1, 3, 3)
    R += vs[:, :, None] * v[:, None, :]
    R.reshape(-1, 9)[:, ::4] += c[:, None]  # + c I (the diagonal only)
    for i in np.flatnonzero(anti) if anti.any() else ():
        # any axis orthogonal to a: cross with the coordinate axis least aligned with it
        e = np.zeros(3)
        e[int(np.argmin(np.abs(A[i])))] = 1.0
        n = np.cross(A[i], e)
        n /= np.linalg.norm(n)
        R[i] = 2.0 * np.outer(n, n) - np.eye(3)
    return R[0] if single else R


# ----------------------------------------------------------------------------- segment maps


def segment_maps(
    old_nodes: npt.ArrayLike, new_nodes: npt.ArrayLike, frame_rotations: npt.ArrayLike
) -> NDArray[np.float64]:
    """(K, d, d) linear parts ``S_k`` of the segment similarities (see module docstring).

    Parameters
    ----------
    old_nodes, new_nodes : (K+1, d) chain before and after editing (d = 3).
    frame_rotations : (K, 3, 3) frame rotation ``F_k`` of each segment (fixes the twist).
    """
    X = np.asarray(old_nodes, dtype=float)
    return _segment_maps(
        _OldChain(X), np.asarray(new_nodes, dtype=float), np.asarray(frame_rotations, dtype=float)
    )


class _OldChain:
    """Per-segment quantities of a chain that :func:`segment_maps` needs (precomputed once
    per :class:`ChainEditor`): unit directions u_k, lengths l_k, projectors u_k u_k^T."""

    def __init__(self, X: NDArray[np.float64]) -> None:
        d_old = np.diff(X, axis=0)
        self.length = np.linalg.norm(d_old, axis=1)
        self.short = self.length < _MIN_SEGMENT
        self.u = d_old / np.where(self.short, 1.0, self.length)[:, None]
        self.uu = self.u[:, :, None] * self.u[:, None, :]

    @classmethod
    def stacked(cls, a: _OldChain, b: _OldChain) -> _OldChain:
        """The segments of ``a`` then ``b`` (the same per-segment values)."""
        self = object.__new__(cls)
        for nm in ("length", "short", "u", "uu"):
            setattr(self, nm, np.concatenate([getattr(a, nm), getattr(b, nm)]))
        return self


def _segment_maps(old: _OldChain, Y: NDArray[np.float64], F: NDArray[np.float64]):
    return _segment_maps_of_edges(old, np.diff(Y, axis=0), F)


def _segment_maps_of_edges(old: _OldChain, d_new: NDArray[np.float64], F: NDArray[np.float64]):
    """:func:`_segment_maps` from the new edges ``d_new`` (K, 3) (row-wise: the edges of
    several chains stacked give their maps stacked, bit for bit)."""
    l_new = np.linalg.norm(d_new, axis=1)
    short = old.short | (l_new < _MIN_SEGMENT)
    l_old = np.where(short, 1.0, old.length)
    u_new = d_new / np.where(short, 1.0, l_new)[:, None]
    Fu = (F @ old.u[:, :, None])[:, :, 0]
    if short.any():
        e1 = np.array([1.0, 0.0, 0.0])
        Fu = np.where(short[:, None], e1, Fu)
        u_new = np.where(short[:, None], e1, u_new)
    R = rotation_between(Fu, u_new) @ F
    s = np.where(short, 1.0, l_new / l_old)
    stretch = np.eye(3) + (s - 1.0)[:, None, None] * old.uu
    return R @ stretch


def apply_segment_maps(
    X: npt.ArrayLike,
    labels: npt.ArrayLike,
    old_nodes: npt.ArrayLike,
    new_nodes: npt.ArrayLike,
    S: npt.ArrayLike,
    V: npt.ArrayLike | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """Move points X (N, d) (and their velocities V (N, d)) with the map of their segment.

    ``x -> p'_k + S_k (x - p_k)``, ``v -> S_k v`` with ``k = labels[n]`` (N,) in 0..K-1.
    Returns new arrays (the inputs are not modified).
    """
    Xa = np.asarray(X, dtype=float)
    lab = np.asarray(labels, dtype=int)
    P0 = np.asarray(old_nodes, dtype=float)[lab]
    P1 = np.asarray(new_nodes, dtype=float)[lab]
    Sk = np.asarray(S, dtype=float)[lab]
    Xn = P1 + np.einsum("nij,nj->ni", Sk, Xa - P0)
    Vn = None if V is None else np.einsum("nij,nj->ni", Sk, np.asarray(V, dtype=float))
    return Xn, Vn


def blend_segment_maps(
    X: npt.ArrayLike,
    weights: npt.ArrayLike,
    old_nodes: npt.ArrayLike,
    new_nodes: npt.ArrayLike,
    S: npt.ArrayLike,
) -> NDArray[np.float64]:
    """Move points X (N, d) with the weight-blended segment maps (linear blend skinning).

    ``x -> sum_k w_nk (p'_k + S_k (x - p_k))`` with ``weights`` (N, K), rows summing to 1
    (e.g. the nominal mixture's posterior). Unlike :func:`apply_segment_maps` the moved
    trajectory is as smooth as the weights: no jumps where the hard label changes.
    """
    Xa = np.asarray(X, dtype=float)
    W = np.asarray(weights, dtype=float)
    P0 = np.asarray(old_nodes, dtype=float)[:-1]
    P1 = np.asarray(new_nodes, dtype=float)[:-1]
    Sa = np.asarray(S, dtype=float)
    # per segment: p'_k - S_k p_k + S_k x
    K, d = Sa.shape[0], Sa.shape[1]
    offs = P1 - np.einsum("kij,kj->ki", Sa, P0)  # (K, d)
    # all K maps applied to all points at once: (N, d) @ (d, K d) -> (N, K, d)
    Y = (Xa @ Sa.transpose(2, 0, 1).reshape(d, K * d)).reshape(-1, K, d)
    return W @ offs + np.einsum("nk,nkd->nd", W, Y)


def transform_mixture(
    mixture: GaussianMixture, old_nodes: npt.ArrayLike, new_nodes: npt.ArrayLike, S: npt.ArrayLike
) -> GaussianMixture:
    """Mixture with ``mu'_k = p'_k + S_k (mu_k - p_k)`` and ``Sigma'_k = S_k Sigma_k S_k^T``.

    Priors are unchanged.
    """
    Sa = np.asarray(S, dtype=float)
    P0 = np.asarray(old_nodes, dtype=float)[:-1]
    P1 = np.asarray(new_nodes, dtype=float)[:-1]
    mu, cov = _moved_gaussians(mixture, P0, P1, Sa)
    return GaussianMixture(priors=np.asarray(mixture.priors), means=mu, covariances=cov)


def _moved_gaussians(mixture, P0, P1, S):
    mu = P1 + np.einsum("kij,kj->ki", S, mixture.means - P0)
    return mu, S @ mixture.covariances @ np.swapaxes(S, 1, 2)


def transform_mixture_impl(
    mixture: GaussianMixture,
    old_nodes: NDArray[np.float64],
    new_nodes: NDArray[np.float64],
    S: NDArray[np.float64],
) -> GaussianMixture:
    """:func:`transform_mixture` of float arrays an editor has just produced (the same
    mixture, built by the internal :meth:`GaussianMixture._trusted`: no shape checks)."""
    mu, cov = _moved_gaussians(mixture, old_nodes[:-1], new_nodes[:-1], S)
    return GaussianMixture._trusted(mixture.priors, mu, cov)


def transform_mixtures_impl(
    edits: tuple[
        tuple[GaussianMixture, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]], ...
    ],
) -> list[GaussianMixture]:
    """``[transform_mixture_impl(*e) for e in edits]`` (the same mixtures, bit for bit), the
    new mixtures' tables computed together (:meth:`GaussianMixture._trusted_many`). With
    the compiled kernels on (:func:`emp_core.adapt.edit_kernels.use_kernels`) each 3-D
    mixture is moved and tabulated by one compiled call instead (equal up to rounding)."""
    if edit_kernels.use_kernels() and all(e[0].dim == 3 for e in edits):
        out = []
        for m, old, new, S in edits:
            tables = edit_kernels.move_gaussians(m.priors, m.means, m.covariances, old, new, S)
            g = object.__new__(GaussianMixture)
            g._set(*tables)  # stored as computed, read-only (as _trusted_many does)
            out.append(g)
        return out
    moved = [_moved_gaussians(m, old[:-1], new[:-1], S) for m, old, new, S in edits]
    return GaussianMixture._trusted_many(
        [e[0].priors for e in edits], [mu for mu, _ in moved], [cov for _, cov in moved]
    )


# ----------------------------------------------------------------------------- editor


@dataclass(frozen=True, eq=False)
class ChainEdit:
    """Result of :meth:`ChainEditor.edit`.

    Attributes
    ----------
    nodes : (K+1, d) edited chain.
    node_rotations : (K+1, 3, 3) rotation applied to each node's differential coordinates.
    segment_rotations : (K, 3, 3) frame rotation ``F_k`` of each segment.
    segment_maps : (K, 3, 3) linear parts ``S_k`` (see :func:`segment_maps`).
    shape_error : relative Laplacian residual ``|L p' - R Delta| / |Delta|`` (>= 0).
    """

    nodes: NDArray[np.float64]
    node_rotations: NDArray[np.float64]
    segment_rotations: NDArray[np.float64]
    segment_maps: NDArray[np.float64]
    shape_error: float


class ChainEditor:
    """Closed-form Laplacian editor of one chain (see module docstring).

    Parameters
    ----------
    nodes : array-like, shape (K+1, 3)
        The nominal chain (K >= 2 segments), e.g. from :func:`chain_nodes`.
    start_segments, end_segments : int
        Number of segments held rigidly in the start / end frame (>= 1 each; default 1).
        Nodes ``0 .. start_segments`` follow the start frame and nodes
        ``K - end_segments .. K`` the end frame; where the two overlap, the end wins.
    refine_iterations : int
        ARAP-style rotation refinements after the interpolated-rotation solve (0 = none).

    Notes
    -----
    The constructor computes ``M = (L_f^T L_f)^-1 L_f^T`` for the free nodes f once; an
    edit costs ``O(K^2)`` flops. Stored arrays are read-only copies.
    """

    def __init__(
        self,
        nodes: npt.ArrayLike,
        *,
        start_segments: int = 1,
        end_segments: int = 1,
        refine_iterations: int = 0,
    ) -> None:
        X = np.array(nodes, dtype=float)
        if X.ndim != 2 or X.shape[1] != 3 or X.shape[0] < 3:
            raise InvalidInputError(
                f"Expected chain nodes with shape (K+1, 3), K >= 2, got {X.shape}"
            )
        if not np.all(np.isfinite(X)):
            raise InvalidInputError("Expected finite chain nodes")
        if int(refine_iterations) < 0:
            raise InvalidInputError(f"Expected refine_iterations >= 0, got {refine_iterations}")
        n = X.shape[0]
        K = n - 1
        for nm, val in (("start_segments", start_segments), ("end_segments", end_segments)):
            if int(val) != val or not 1 <= int(val) <= K:
                raise InvalidInputError(f"Expected 1 <= {nm} <= K = {K}, got {val}")
        e = int(end_segments)
        sseg = min(int(start_segments), K - e)  # the end wins where they overlap
        self.n_segments = K
        self.refine_iterations = int(refine_iterations)
        self.nodes = readonly(X, dtype=float)
        L = path_laplacian(n)
        self._L = readonly(L, dtype=float)
        self.delta = readonly(L @ X, dtype=float)
        self._delta_norm = max(float(np.linalg.norm(self.delta)), 1e-12)
        self.arc_length = readonly(arc_length_parameters(X), dtype=float)
        self.end_fixed = np.arange(K - e, K + 1)
        self.start_fixed = np.arange(0, sseg + 1) if sseg >= 1 else np.zeros(1, dtype=int)
        self.start_fixed = self.start_fixed[self.start_fixed < K - e]
        for a in (self.end_fixed, self.start_fixed):
            a.setflags(write=False)
        # segment frame parameters: start block = start frame, end block = end frame
        sarc = self.arc_length
        mid = 0.5 * (sarc[:-1] + sarc[1:])
        k = np.arange(K)
        if self.start_fixed.size:
            mid[k + 1 <= self.start_fixed[-1]] = 0.0
        mid[k >= K - e] = 1.0
        self._segment_s = readonly(mid, dtype=float)
        # slerp parameters of the node rotations, then of the segment rotations
        self._interp_params = readonly(np.concatenate([self.arc_length, mid]), dtype=float)
        fixed = np.concatenate([self.start_fixed, self.end_fixed])
        self._fixed = fixed
        self._free = np.array([i for i in range(n) if i not in set(fixed.tolist())], dtype=int)
        self._L_fixed = readonly(L[:, fixed], dtype=float)
        if self._free.size:
            Lf = L[:, self._free]
            # L_f has full column rank (every free node has two neighbours), so the
            # normal matrix is SPD.
            self._M = readonly(np.linalg.solve(Lf.T @ Lf, Lf.T), dtype=float)
        else:
            self._M = np.zeros((0, n))
        self._old_chain = _OldChain(X)
        # edges (for the ARAP local step)
        self._edges = readonly(np.diff(X, axis=0), dtype=float)

    # ------------------------------------------------------------------ solving
    def _solve(
        self, anchors: NDArray[np.float64], delta_target: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        n = self.n_segments + 1
        Y = np.empty((n, 3))
        Y[self._fixed] = anchors
        if self._free.size:
            Y[self._free] = self._M @ (delta_target - self._L_fixed @ anchors)
        return Y

    def _refine_rotations(
        self, Y: NDArray[np.float64], R_prior: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Per node: argmax_R tr(R^T (sum_edges e' e^T + lambda |e|^2 R_prior)) (Procrustes)."""
        e_old = self._edges
        e_new = np.diff(Y, axis=0)
        C = np.einsum("ki,kj->kij", e_new, e_old)  # (K, 3, 3) per edge
        M = np.zeros((Y.shape[0], 3, 3))
        M[:-1] += C
        M[1:] += C
        w = np.zeros(Y.shape[0])
        sq = np.sum(e_old * e_old, axis=1)
        w[:-1] += sq
        w[1:] += sq
        M += _ARAP_PRIOR * w[:, None, None] * R_prior
        U, _, Vt = np.linalg.svd(M)
        D = np.ones((Y.shape[0], 3))
        D[:, 2] = np.sign(np.linalg.det(U @ Vt))
        return (U * D[:, None, :]) @ Vt

    def edit(
        self,
        start_anchors: npt.ArrayLike,
        end_anchors: npt.ArrayLike,
        R_start: npt.ArrayLike,
        R_end: npt.ArrayLike,
        q_start: npt.ArrayLike | None = None,
        q_end: npt.ArrayLike | None = None,
    ) -> ChainEdit:
        """Edit the chain given the new places of its fixed nodes and the end rotations.

        Parameters
        ----------
        start_anchors : (len(start_fixed), 3)
            New positions of the nodes :attr:`start_fixed` (node 0 first).
        end_anchors : (len(end_fixed), 3)
            New positions of the nodes :attr:`end_fixed` (the last node last).
        R_start, R_end : (3, 3)
            World-frame rotation changes of the start and end frames.
        q_start, q_end : (4,), optional
            The same rotations as unit (x, y, z, w) quaternions (saves two conversions).

        Unchecked beyond what numpy does (internal hot path; callers validate poses).
        """
        anchors = np.concatenate(
            (np.asarray(start_anchors, dtype=float), np.asarray(end_anchors, dtype=float))
        )
        node_s = self.arc_length
        params = self._interp_params
        if q_start is not None and q_end is not None:
            qs = np.asarray(q_start, dtype=float)
            R_interp = _interpolate_quaternions(qs, np.asarray(q_end, dtype=float), params)
        else:
            R_interp = interpolate_rotations(R_start, R_end, params)
        R_nodes = R_interp[: node_s.shape[0]]
        R_seg = R_interp[node_s.shape[0] :]
        target = np.einsum("nij,nj->ni", R_nodes, self.delta)
        Y = self._solve(anchors, target)
        for _ in range(self.refine_iterations):
            R_nodes = self._refine_rotations(Y, R_interp[: node_s.shape[0]])
            target = np.einsum("nij,nj->ni", R_nodes, self.delta)
            Y = self._solve(anchors, target)
        resid = float(np.linalg.norm(self._L @ Y - target)) / self._delta_norm
        S = _segment_maps(self._old_chain, Y, R_seg)
        return ChainEdit(
            nodes=Y,
            node_rotations=R_nodes,
            segment_rotations=R_seg,
            segment_maps=S,
            shape_error=resid,
        )

    def edit_rigid_ends(
        self,
        start: npt.ArrayLike,
        R_start: npt.ArrayLike,
        end: npt.ArrayLike,
        R_end: npt.ArrayLike,
        q_start: npt.ArrayLike | None = None,
        q_end: npt.ArrayLike | None = None,
    ) -> ChainEdit:
        """Edit with the start block rigid in the start frame and the end block in the end frame.

        ``p'_i = start + R_start (p_i - p_0)`` for i in :attr:`start_fixed`,
        ``p'_i = end + R_end (p_i - p_K)`` for i in :attr:`end_fixed` (positions [m], (3,);
        rotations (3, 3) are the world-frame changes of the start and end frames).
        """
        Rs = np.asarray(R_start, dtype=float)
        Re = np.asarray(R_end, dtype=float)
        sa, ea = self.rigid_end_anchors(start, Rs, end, Re)
        return self.edit(sa, ea, Rs, Re, q_start, q_end)

    def rigid_end_anchors(
        self,
        start: npt.ArrayLike,
        R_start: npt.ArrayLike,
        end: npt.ArrayLike,
        R_end: npt.ArrayLike,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The anchors of :meth:`edit_rigid_ends`: the start block's nodes (len(start_fixed), 3)
        moved rigidly to ``start`` (3,) with ``R_start`` (3, 3), the end block's
        (len(end_fixed), 3) to ``end`` with ``R_end``."""
        X = self.nodes
        st = np.asarray(start, dtype=float)
        en = np.asarray(end, dtype=float)
        sa = st + (X[self.start_fixed] - X[0]) @ np.asarray(R_start, dtype=float).T
        ea = en + (X[self.end_fixed] - X[-1]) @ np.asarray(R_end, dtype=float).T
        return sa, ea


class ChainPair:
    """Two chain editors that are always edited together with the same end rotations (the
    position and the orientation chains of an elastic policy): :meth:`edit` returns what
    ``a.edit(...)`` and ``b.edit(...)`` return, bit for bit, with the rotation
    interpolation, the rotated differential coordinates and the segment maps of both chains
    computed as one set of array operations (row-wise operations on the two chains stacked).

    Parameters
    ----------
    a, b : ChainEditor
        The editors (any sizes). With ARAP refinements (``refine_iterations > 0``) in either,
        :meth:`edit` simply calls both editors.
    """

    def __init__(self, a: ChainEditor, b: ChainEditor) -> None:
        self.a, self.b = a, b
        self._stacked = a.refine_iterations == 0 and b.refine_iterations == 0
        na, nb = a.arc_length.shape[0], b.arc_length.shape[0]
        self._n_nodes = (na, nb)
        # slerp parameters: the nodes of a, of b, then the segments of a, of b
        self._params = readonly(
            np.concatenate([a.arc_length, b.arc_length, a._segment_s, b._segment_s]), dtype=float
        )
        self._delta = readonly(np.concatenate([a.delta, b.delta]), dtype=float)
        self._old_chain = _OldChain.stacked(a._old_chain, b._old_chain)
        # the tables of the compiled edit (edit_kernels.edit_pair), C-ordered
        oc = self._old_chain
        self._kernel_old = tuple(
            np.ascontiguousarray(x) for x in (oc.length, oc.short, oc.u, oc.uu)
        )
        self._kernel_chains = tuple(
            (
                np.ascontiguousarray(ed._M, dtype=float),
                np.ascontiguousarray(ed._free, dtype=np.int64),
                np.ascontiguousarray(ed._fixed, dtype=np.int64),
                np.ascontiguousarray(ed._L_fixed, dtype=float),
                np.ascontiguousarray(ed._L, dtype=float),
            )
            for ed in (a, b)
        )

    def edit(
        self,
        anchors_a: tuple[NDArray[np.float64], NDArray[np.float64]],
        anchors_b: tuple[NDArray[np.float64], NDArray[np.float64]],
        R_start: NDArray[np.float64],
        R_end: NDArray[np.float64],
        q_start: NDArray[np.float64],
        q_end: NDArray[np.float64],
    ) -> tuple[ChainEdit, ChainEdit]:
        """``(a.edit(*anchors_a, R_start, R_end, q_start, q_end), b.edit(*anchors_b, ...))``.

        ``anchors_*``: (start anchors, end anchors) of each editor (see
        :meth:`ChainEditor.edit`); ``R_start``, ``R_end`` (3, 3) and the same rotations as
        unit (x, y, z, w) quaternions ``q_start``, ``q_end`` (4,). Unchecked (hot path).
        """
        a, b = self.a, self.b
        if not self._stacked:
            return (
                a.edit(*anchors_a, R_start, R_end, q_start, q_end),
                b.edit(*anchors_b, R_start, R_end, q_start, q_end),
            )
        if edit_kernels.use_kernels():
            return self._edit_compiled(anchors_a, anchors_b, q_start, q_end)
        na, nb = self._n_nodes
        R_interp = _interpolate_quaternions(q_start, q_end, self._params)
        R_nodes = R_interp[: na + nb]
        R_seg = R_interp[na + nb :]
        target = np.einsum("nij,nj->ni", R_nodes, self._delta)
        edges, solved = [], []
        for ed, anchors, tgt in ((a, anchors_a, target[:na]), (b, anchors_b, target[na:])):
            Y = ed._solve(np.concatenate(anchors), tgt)
            resid = float(np.linalg.norm(ed._L @ Y - tgt)) / ed._delta_norm
            edges.append(np.diff(Y, axis=0))
            solved.append((Y, resid))
        S = _segment_maps_of_edges(self._old_chain, np.concatenate(edges), R_seg)
        ka = na - 1
        (Ya, ra), (Yb, rb) = solved
        return (
            ChainEdit(Ya, R_nodes[:na], R_seg[:ka], S[:ka], ra),
            ChainEdit(Yb, R_nodes[na:], R_seg[ka:], S[ka:], rb),
        )

    def _edit_compiled(
        self,
        anchors_a: tuple[NDArray[np.float64], NDArray[np.float64]],
        anchors_b: tuple[NDArray[np.float64], NDArray[np.float64]],
        q_start: NDArray[np.float64],
        q_end: NDArray[np.float64],
    ) -> tuple[ChainEdit, ChainEdit]:
        """:meth:`edit` by the compiled kernel (:func:`emp_core.adapt.edit_kernels.edit_pair`:
        the same steps, equal up to rounding): the slerp's start rotation, axis and angle
        computed here as in :func:`_interpolate_quaternions`."""
        x1, y1, z1, w1 = (float(v) for v in q_start)
        rx, ry, rz, rw = quat_multiply_floats((-x1, -y1, -z1, w1), [float(v) for v in q_end])
        if rw < 0.0:
            rx, ry, rz, rw = -rx, -ry, -rz, -rw
        sv = math.sqrt(rx * rx + ry * ry + rz * rz)
        R0 = np.array(matrix_from_quaternion_floats((x1, y1, z1, w1)))
        if sv == 0.0:
            angle, U = 0.0, np.zeros((3, 3))  # R = R0 (I + 0): R0 exactly
        else:
            angle = 2.0 * math.atan2(sv, min(rw, 1.0))
            ux, uy, uz = rx / sv, ry / sv, rz / sv
            U = np.array([[0.0, -uz, uy], [uz, 0.0, -ux], [-uy, ux, 0.0]])
        (ta, tb) = self._kernel_chains
        R_interp, Ya, Yb, S, (ra, rb) = edit_kernels.edit_pair(
            R0, U, angle, self._params, self._delta,
            (*ta, np.concatenate(anchors_a)), (*tb, np.concatenate(anchors_b)),
            self._kernel_old, _MIN_SEGMENT, self._n_nodes,
        )  # fmt: skip
        na, nb = self._n_nodes
        R_nodes = R_interp[: na + nb]
        R_seg = R_interp[na + nb :]
        ka = na - 1
        return (
            ChainEdit(Ya, R_nodes[:na], R_seg[:ka], S[:ka], ra / self.a._delta_norm),
            ChainEdit(Yb, R_nodes[na:], R_seg[ka:], S[ka:], rb / self.b._delta_norm),
        )
