"""Segmentation of a multi-step demonstration into sub-goal segments (UVD).

Reference: Z. Zhang, Y. Li, O. Bastani, A. Gupta, D. Jayaraman, Y. J. Ma, L. Weihs,
"Universal Visual Decomposer: Long-Horizon Manipulation Made Easy", ICRA 2024.

Idea: inside one phase of a task, the per-frame embedding moves monotonically towards the
embedding of the phase's goal frame. Walking back from the last frame (the final goal),
the embedding distance to the current goal keeps increasing; where it stops doing so the
previous phase, which was heading somewhere else, ends: that frame is the next sub-goal.
Repeat from there until the beginning.

The algorithm as implemented (:func:`segment_uvd`)
--------------------------------------------------
Embeddings ``E`` (N, D), any units (metres for the built-in ones).

1. Smoothing: each embedding dimension is smoothed along time with a Gaussian kernel of
   standard deviation ``smooth_window / 4`` samples truncated at +-2 sigma (a window of
   ``smooth_window + 1`` samples), edges by nearest-value padding. The embeddings are
   smoothed *before* taking distances, so noise averages out instead of adding a positive
   bias to the distance curve (which it does near the goal, where the true distance is 0).
2. Distance curve to the current goal g: ``d_i = |E_i - E_g|`` for i in [0, g], normalised
   by its maximum over [0, g], so ``0 <= d <= 1`` and ``d_g = 0`` whatever the embedding's
   scale.
3. Walk back from g with the running peak ``p = max d[i..g]``. The curve is monotone
   (within the threshold) as long as ``d_i >= p - gamma``. At the first frame i where
   ``d_i < p - gamma`` (default gamma = 0.003, i.e. 0.3 % of the largest distance to the
   goal) the phase ends, and the sub-goal lies on the *peak plateau*: the frames around
   the peak whose distance is within gamma of it. If the demonstrator stops there (the
   smoothed embedding's speed ``|dE/di|`` below ``STILL_FRACTION`` = 5 % of its maximum in
   the chunk), the sub-goal is the centre of the longest stop on the plateau (the middle
   of the dwell at a via point); otherwise it is the peak frame, as in UVD.
4. Noise floor (``noise_floor=True``): the threshold actually used is
   ``max(gamma, 2 sigma / D)``, with D the curve's normaliser and sigma a robust estimate
   of the norm of the noise left in the smoothed embeddings (MAD of the raw embeddings'
   second differences, times the smoothing kernel's noise gain), so tracker noise on a
   stop does not create sub-goals. It is ~0 for noise-free or heavily smoothed data,
   leaving gamma in charge.
5. Segments shorter than ``min_segment_len`` samples are not created: a sub-goal closer
   than that to the current goal is not cut (the phase heading to it joins the current
   segment and the walk goes on from it, on the distance curve to it), and the walk stops
   when a sub-goal would leave less than that before it (the start joins the current
   segment).

Demonstrations (:func:`segment_demonstration`)
-----------------------------------------------
Gripper open/close events ALWAYS cut (when ``cut_on_gripper`` and the demonstration has a
gripper signal): the demonstration is first cut at every event, then UVD runs on each
gripper-constant chunk with the chunk's last frame as its goal (smoothing does not blend
across cuts). Only an event within the first or last 9 frames, which cannot leave a valid
(>= 10 samples) segment on its short side, is absorbed; events closer than that to each
other raise :class:`~emp_core.exceptions.DemonstrationError` (debounce the signal).
Time-based defaults: ``min_segment_s = 0.3`` s, ``smooth_s = 0.2`` s, converted with the
median sample period.

Built-in embeddings (no learned weights; all in metres so they can be concatenated)

* ``"position"`` -- the end-effector position (N, 3) [m], base frame.
* ``"pose"`` -- position and orientation: ``[x, s / sqrt(2) vec(R)]`` (N, 12) with R the
  end-effector rotation matrix and ``s = orientation_scale = 0.1`` m/rad; the embedding
  distance is ``sqrt(|dx|^2 + (2 s sin(dtheta / 2))^2)`` (a 1 rad turn weighs like 10 cm),
  independent of the quaternions' signs.
* ``"object_relative"`` -- the same pose features expressed in every object's frame
  (``R_o^T (x - p_o)``, ``R_o^T R``), concatenated over objects (sorted by name) and
  divided by ``sqrt(n_objects)``. Object poses (7,) are static; (N, 7) per-frame poses
  (e.g. from a tracker; a grasped object then moves with the hand) make the embedding
  object-centric. With static objects it measures the same distances as ``"pose"``;
  without objects it *is* ``"pose"`` (the base frame is the only frame).
* ``"gripper"`` -- the gripper state (N, 1) as 0 / ``gripper_scale`` (0.05 m) (all zeros
  without a gripper signal). Combine names with ``+``, e.g. ``"pose+gripper"``.

Any other embedding (e.g. a visual model's features per frame, computed elsewhere) is
passed as an (N, D) array, an ``.npy`` file holding one, or a callable
``demo -> (N, D)``.

Segments share their boundary frame: segment k covers frames ``start .. goal_index``
(``stop = goal_index + 1``, slice-ready) and segment k + 1 starts at ``goal_index``. A
gripper event between frames e - 1 and e (``gripper[e] != gripper[e - 1]``) gives the
boundary e - 1: the segment before reaches its goal with the old state and
``gripper_after`` (the state to command there) is ``gripper[e]``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter1d

from emp_core.exceptions import DemonstrationError, InvalidInputError
from emp_core.geometry.rotations import check_pose, matrix_from_quaternion

from .demonstration import MIN_SAMPLES, Demonstration

__all__ = [
    "DEFAULT_GAMMA",
    "DEFAULT_MIN_SEGMENT_LEN",
    "DEFAULT_SMOOTH_WINDOW",
    "DEFAULT_MIN_SEGMENT_S",
    "DEFAULT_SMOOTH_S",
    "ORIENTATION_SCALE",
    "GRIPPER_SCALE",
    "EMBEDDINGS",
    "SEGMENT_REASONS",
    "Segment",
    "goal_distance_curve",
    "segment_uvd",
    "gripper_events",
    "embed_position",
    "embed_pose",
    "embed_object_relative",
    "embed_gripper",
    "demonstration_embedding",
    "segment_demonstration",
    "split_demonstration",
]

DEFAULT_GAMMA = 0.003
DEFAULT_MIN_SEGMENT_LEN = 20  # [samples]
DEFAULT_SMOOTH_WINDOW = 15  # [samples]
DEFAULT_MIN_SEGMENT_S = 0.3  # [s]
DEFAULT_SMOOTH_S = 0.2  # [s]
ORIENTATION_SCALE = 0.1  # [m/rad]
GRIPPER_SCALE = 0.05  # [m]
STILL_FRACTION = 0.05  # a frame is still below this fraction of the chunk's peak speed
NOISE_FACTOR = 2.0  # noise floor of the threshold, in units of the estimated noise norm
EMBEDDINGS = ("position", "pose", "object_relative", "gripper")
SEGMENT_REASONS = ("uvd", "gripper", "end")

#: an embedding: built-in name(s), (N, D) array, .npy path, or callable demo -> (N, D)
EmbeddingSpec = str | PathLike | Callable[[Demonstration], npt.ArrayLike] | npt.ArrayLike


@dataclass(frozen=True)
class Segment:
    """One sub-goal segment of a demonstration (frame indices).

    Attributes
    ----------
    start : int
        First frame (inclusive).
    stop : int
        One past the last frame (``demo.t[start:stop]``).
    goal_index : int
        The sub-goal frame, the segment's last frame (``stop - 1``): the attractor of a DS
        learned on the segment.
    reason : {"uvd", "gripper", "end"}
        Why the segment ends: a UVD sub-goal, a gripper event, or the end of the
        demonstration.
    gripper_after : bool or None
        Gripper state (True = closed) to command on reaching the goal: the state of the
        frame after it (of the goal itself for the last segment); None without a gripper
        signal.
    """

    start: int
    stop: int
    goal_index: int
    reason: str
    gripper_after: bool | None = None

    def __post_init__(self) -> None:
        for name in ("start", "stop", "goal_index"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise InvalidInputError(f"Expected an integer Segment.{name}, got {value!r}")
            object.__setattr__(self, name, int(value))
        if not 0 <= self.start < self.goal_index < self.stop:
            raise InvalidInputError(
                f"Expected 0 <= start < goal_index < stop, got start={self.start}, "
                f"goal_index={self.goal_index}, stop={self.stop}"
            )
        if self.reason not in SEGMENT_REASONS:
            raise InvalidInputError(
                f"Unknown segment reason {self.reason!r}; expected one of {SEGMENT_REASONS}"
            )
        if self.gripper_after is not None:
            object.__setattr__(self, "gripper_after", bool(self.gripper_after))

    @property
    def n_samples(self) -> int:
        return self.stop - self.start


# --------------------------------------------------------------------------- checks


def _check_embeddings(embeddings: Any, n: int | None = None) -> NDArray[np.float64]:
    arr = np.array(embeddings, dtype=float)
    if arr.ndim != 2 or arr.shape[0] < 2 or arr.shape[1] < 1:
        raise InvalidInputError(f"Expected embeddings with shape (N, D), N >= 2, got {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise InvalidInputError(
            f"Expected embeddings with one row per sample ({n}), got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise InvalidInputError(f"Embeddings contain NaN/inf (first at frame {bad})")
    return arr


def _check_gamma(gamma: float) -> float:
    g = float(gamma)
    if not np.isfinite(g) or not 0.0 < g < 1.0:
        raise InvalidInputError(f"Expected gamma in (0, 1) (normalised distance), got {gamma}")
    return g


def _check_count(value: Any, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise InvalidInputError(f"Expected an integer {name} >= {minimum}, got {value!r}")
    return int(value)


def _check_demo(demo: Any) -> Demonstration:
    if not isinstance(demo, Demonstration):
        raise InvalidInputError(f"Expected a Demonstration, got {type(demo).__name__}")
    return demo


# --------------------------------------------------------------------------- UVD core


def _smooth(E: NDArray[np.float64], smooth_window: int) -> NDArray[np.float64]:
    if smooth_window < 2:
        return E
    return gaussian_filter1d(E, sigma=smooth_window / 4.0, axis=0, mode="nearest", truncate=2.0)


def _noise_level(E: NDArray[np.float64], smooth_window: int) -> float:
    """Robust estimate of the norm of the white noise left in the smoothed embeddings.

    Per dimension, sigma = 1.4826 MAD(second differences) / sqrt(6) (a smooth, densely
    sampled signal has nearly zero second differences; white noise gives variance 6
    sigma^2), times the noise gain sqrt(sum w^2) of the smoothing kernel w.
    """
    if E.shape[0] < 5:
        return 0.0
    r = E[2:] - 2.0 * E[1:-1] + E[:-2]
    mad = np.median(np.abs(r - np.median(r, axis=0)), axis=0)
    sigma = 1.4826 * mad / np.sqrt(6.0)
    if smooth_window >= 2:
        impulse = np.zeros(4 * smooth_window + 1)
        impulse[2 * smooth_window] = 1.0
        w = gaussian_filter1d(impulse, sigma=smooth_window / 4.0, mode="constant", truncate=2.0)
        sigma = sigma * np.sqrt(np.sum(w**2))
    return float(np.linalg.norm(sigma))


def _distances(Es: NDArray[np.float64], goal: int) -> tuple[NDArray[np.float64], float]:
    """Distance curve to the goal (goal + 1,), normalised, and its normaliser."""
    d = np.linalg.norm(Es[: goal + 1] - Es[goal], axis=1)
    top = float(np.max(d))
    return (d / top if top > 0.0 else d), top


def _still_mask(Es: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Frames where the (smoothed) embedding moves slower than STILL_FRACTION of its peak."""
    v = np.linalg.norm(np.gradient(Es, axis=0), axis=1)
    top = float(np.max(v))
    return v <= STILL_FRACTION * top if top > 0.0 else np.ones(len(Es), dtype=bool)


def _plateau_goal(still: NDArray[np.bool_], lo: int, hi: int, peak: int) -> int:
    """Centre of the longest still run in [lo, hi], or the peak frame if there is none."""
    run = still[lo : hi + 1]
    if not np.any(run):
        return peak
    padded = np.concatenate([[False], run, [False]])
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    starts, ends = edges[::2], edges[1::2]  # runs [start, end)
    k = int(np.argmax(ends - starts))
    return lo + (int(starts[k]) + int(ends[k]) - 1) // 2


def _find_subgoal(
    d: NDArray[np.float64], still: NDArray[np.bool_], gamma: float, min_len: int
) -> int | None:
    """First sub-goal (< len(d) - 1, >= min_len) walking back on a normalised curve, or None."""
    g = len(d) - 1
    peak_val, peak_idx = float(d[g]), g
    for i in range(g - 1, -1, -1):
        di = float(d[i])
        if di > peak_val:
            peak_val, peak_idx = di, i
        elif di < peak_val - gamma:
            # frames i+1 .. peak_idx are within gamma of the peak (else the walk had stopped
            # earlier); extend the plateau towards the goal too
            hi = peak_idx
            while hi < g and d[hi + 1] >= peak_val - gamma:
                hi += 1
            k = _plateau_goal(still, i + 1, hi, peak_idx)
            return k if k >= min_len else None
    return None


def _uvd_goals(
    E: NDArray, gamma: float, min_len: int, smooth_window: int, noise_floor: bool
) -> list[int]:
    """Sorted sub-goal frames of one chunk, the last frame included."""
    Es = _smooth(E, smooth_window)
    still = _still_mask(Es)
    noise = _noise_level(E, smooth_window) if noise_floor else 0.0
    goals = [E.shape[0] - 1]
    ref = goals[-1]  # frame the distance curve is measured to
    while ref >= 2 * min_len:
        d, top = _distances(Es, ref)
        if top == 0.0:
            break
        threshold = max(gamma, NOISE_FACTOR * noise / top)
        k = _find_subgoal(d, still, threshold, min_len)
        if k is None:
            break
        if goals[-1] - k >= min_len:
            goals.append(k)
        # else: too close to the current goal; the phase heading to k joins the current
        # segment and the walk goes on from k
        ref = k
    return goals[::-1]


def goal_distance_curve(
    embeddings: npt.ArrayLike, goal_index: int, *, smooth_window: int = DEFAULT_SMOOTH_WINDOW
) -> NDArray[np.float64]:
    """The normalised, smoothed distance curve UVD walks on (for plots and diagnostics).

    Parameters
    ----------
    embeddings : array-like, shape (N, D)
    goal_index : int
        Goal frame g, 0 < g < N.
    smooth_window : int
        Gaussian smoothing window [samples] of the embeddings (0 or 1: none).

    Returns
    -------
    ndarray, shape (g + 1,)
        ``|E_i - E_g| / max_j |E_j - E_g|`` for i = 0..g (1 at the farthest frame, 0 at g).
    """
    E = _check_embeddings(embeddings)
    g = _check_count(goal_index, "goal_index", 1)
    if g >= E.shape[0]:
        raise InvalidInputError(f"Expected goal_index < {E.shape[0]}, got {g}")
    win = _check_count(smooth_window, "smooth_window", 0)
    return _distances(_smooth(E, win), g)[0]


def _segments_from_goals(
    goals: list[int], reasons: list[str], gripper: NDArray[np.bool_] | None
) -> list[Segment]:
    out = []
    start = 0
    n = goals[-1] + 1
    for goal, reason in zip(goals, reasons, strict=True):
        after = None if gripper is None else bool(gripper[min(goal + 1, n - 1)])
        out.append(Segment(start, goal + 1, goal, reason, after))
        start = goal
    return out


def segment_uvd(
    embeddings: npt.ArrayLike,
    *,
    gamma: float = DEFAULT_GAMMA,
    min_segment_len: int = DEFAULT_MIN_SEGMENT_LEN,
    smooth_window: int = DEFAULT_SMOOTH_WINDOW,
    noise_floor: bool = True,
) -> list[Segment]:
    """UVD decomposition of an embedding sequence into sub-goal segments.

    Parameters
    ----------
    embeddings : array-like, shape (N, D)
        One embedding per frame, any units (the distances are normalised).
    gamma : float
        Monotonicity threshold on the normalised distance curve, in (0, 1) (default 0.003).
    min_segment_len : int
        Minimum segment length [samples], >= 2 (default 20).
    smooth_window : int
        Gaussian smoothing window [samples] of the embeddings, >= 0 (default 15; 0 or 1:
        no smoothing).
    noise_floor : bool
        Raise the threshold to the estimated noise of the distance curve (default True;
        see the module docstring).

    Returns
    -------
    list of Segment
        In time order, covering frames 0..N-1, consecutive segments sharing their boundary
        frame; reasons "uvd" and (last) "end"; ``gripper_after`` None.

    Raises
    ------
    InvalidInputError
        Bad shapes, non-finite embeddings, or out-of-range parameters.
    """
    E = _check_embeddings(embeddings)
    g = _check_gamma(gamma)
    min_len = _check_count(min_segment_len, "min_segment_len", 2)
    win = _check_count(smooth_window, "smooth_window", 0)
    goals = _uvd_goals(E, g, min_len, win, bool(noise_floor))
    return _segments_from_goals(goals, ["uvd"] * (len(goals) - 1) + ["end"], None)


# --------------------------------------------------------------------------- embeddings


def _rotation_features(R: NDArray[np.float64], scale: float) -> NDArray[np.float64]:
    return (scale / np.sqrt(2.0)) * R.reshape(R.shape[0], 9)


def _check_scale(value: float, name: str) -> float:
    v = float(value)
    if not np.isfinite(v) or v < 0.0:
        raise InvalidInputError(f"Expected a non-negative {name}, got {value}")
    return v


def embed_position(demo: Demonstration) -> NDArray[np.float64]:
    """(N, 3) end-effector positions [m], base frame."""
    return np.array(_check_demo(demo).positions, dtype=float)


def embed_pose(
    demo: Demonstration, *, orientation_scale: float = ORIENTATION_SCALE
) -> NDArray[np.float64]:
    """(N, 12) pose features ``[x, s / sqrt(2) vec(R)]`` [m] (see the module docstring).

    ``orientation_scale`` s [m/rad] weighs rotations against translations.
    """
    demo = _check_demo(demo)
    s = _check_scale(orientation_scale, "orientation_scale [m/rad]")
    R = matrix_from_quaternion(demo.quaternions)
    return np.hstack([demo.positions, _rotation_features(R, s)])


def _object_poses(objects: Mapping[str, Any], n: int) -> list[tuple[str, NDArray]]:
    if not isinstance(objects, Mapping):
        raise InvalidInputError(
            f"Expected objects as a dict name -> pose, got {type(objects).__name__}"
        )
    out = []
    for name in sorted(objects):
        arr = np.array(objects[name], dtype=float)
        if arr.shape == (7,):
            arr = np.tile(check_pose(arr, name=f"pose of object {name!r}"), (n, 1))
        elif arr.shape == (n, 7):
            if not np.all(np.isfinite(arr)):
                raise InvalidInputError(f"Expected finite poses of object {name!r}")
            qn = np.linalg.norm(arr[:, 3:], axis=1)
            if np.any(qn < 1e-12):
                raise InvalidInputError(f"Object {name!r} has a zero quaternion")
            arr[:, 3:] /= qn[:, None]
        else:
            raise InvalidInputError(
                f"Expected the pose of object {name!r} with shape (7,) or ({n}, 7), got {arr.shape}"
            )
        out.append((str(name), arr))
    return out


def embed_object_relative(
    demo: Demonstration,
    objects: Mapping[str, npt.ArrayLike] | None,
    *,
    orientation_scale: float = ORIENTATION_SCALE,
) -> NDArray[np.float64]:
    """(N, 12 K) end-effector pose features in each of K object frames, / sqrt(K) [m].

    Parameters
    ----------
    demo : Demonstration
        3D demonstration (base frame).
    objects : dict name -> pose, or None
        Object poses in the base frame, (7,) = (x, y, z, qx, qy, qz, qw) static, or (N, 7)
        per frame. None or empty: the base frame only (= :func:`embed_pose`).
    orientation_scale : float
        [m/rad], as in :func:`embed_pose`.
    """
    demo = _check_demo(demo)
    if demo.dim != 3:
        raise InvalidInputError("object_relative embedding needs a 3D demonstration")
    s = _check_scale(orientation_scale, "orientation_scale [m/rad]")
    if not objects:
        return embed_pose(demo, orientation_scale=s)
    poses = _object_poses(objects, demo.n_samples)
    R_ee = matrix_from_quaternion(demo.quaternions)
    feats = []
    for _, pose in poses:
        R_o = matrix_from_quaternion(pose[:, 3:])
        rel_x = np.einsum("nji,nj->ni", R_o, demo.positions - pose[:, :3])  # R_o^T (x - p)
        rel_R = np.einsum("nji,njk->nik", R_o, R_ee)  # R_o^T R_ee
        feats.append(np.hstack([rel_x, _rotation_features(rel_R, s)]))
    return np.hstack(feats) / np.sqrt(len(feats))


def embed_gripper(
    demo: Demonstration, *, gripper_scale: float = GRIPPER_SCALE
) -> NDArray[np.float64]:
    """(N, 1) gripper state: ``gripper_scale`` [m] when closed, 0 when open or unknown."""
    demo = _check_demo(demo)
    s = _check_scale(gripper_scale, "gripper_scale [m]")
    if demo.gripper is None:
        return np.zeros((demo.n_samples, 1))
    return s * demo.gripper.astype(float)[:, None]


def demonstration_embedding(
    demo: Demonstration,
    embedding: EmbeddingSpec = "pose",
    *,
    objects: Mapping[str, npt.ArrayLike] | None = None,
    orientation_scale: float = ORIENTATION_SCALE,
) -> NDArray[np.float64]:
    """Per-frame embedding (N, D) of a demonstration.

    Parameters
    ----------
    demo : Demonstration
    embedding : str, callable, array-like (N, D) or path
        A built-in name or names joined by ``+`` (``"position"``, ``"pose"``,
        ``"object_relative"``, ``"gripper"``); a path to an ``.npy`` file (str ending in
        ``.npy`` or a ``PathLike``); a callable ``demo -> (N, D)``; or the (N, D) array itself.
    objects : dict name -> pose (7,) or (N, 7), optional
        For ``"object_relative"``.
    orientation_scale : float
        [m/rad] for the built-in pose features.

    Raises
    ------
    InvalidInputError
        Unknown name, unreadable file, wrong shape or non-finite values.
    """
    demo = _check_demo(demo)
    n = demo.n_samples
    is_path = isinstance(embedding, str) and embedding.endswith(".npy")
    if isinstance(embedding, PathLike | str) and (is_path or isinstance(embedding, PathLike)):
        path = Path(embedding)
        try:
            arr = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise InvalidInputError(f"Cannot read embeddings from {str(path)!r}: {exc}") from exc
        return _check_embeddings(arr, n)
    if isinstance(embedding, str):
        parts = []
        for name in embedding.split("+"):
            name = name.strip()
            if name == "position":
                parts.append(embed_position(demo))
            elif name == "pose":
                parts.append(embed_pose(demo, orientation_scale=orientation_scale))
            elif name == "object_relative":
                parts.append(
                    embed_object_relative(demo, objects, orientation_scale=orientation_scale)
                )
            elif name == "gripper":
                parts.append(embed_gripper(demo))
            else:
                raise InvalidInputError(
                    f"Unknown embedding {name!r}; expected one of {EMBEDDINGS} (joined by '+'), "
                    "an (N, D) array, a .npy path or a callable"
                )
        return _check_embeddings(np.hstack(parts), n)
    if callable(embedding):
        return _check_embeddings(embedding(demo), n)
    return _check_embeddings(embedding, n)


# --------------------------------------------------------------------------- demonstrations


def gripper_events(gripper: npt.ArrayLike) -> NDArray[np.intp]:
    """Frames e with ``gripper[e] != gripper[e - 1]`` (the first frame of the new state)."""
    g = np.asarray(gripper).astype(bool)
    if g.ndim != 1:
        raise InvalidInputError(f"Expected a gripper signal with shape (N,), got {g.shape}")
    return np.flatnonzero(g[1:] != g[:-1]) + 1


def segment_demonstration(
    demo: Demonstration,
    *,
    embedding: EmbeddingSpec = "object_relative",
    objects: Mapping[str, npt.ArrayLike] | None = None,
    gamma: float = DEFAULT_GAMMA,
    cut_on_gripper: bool = True,
    min_segment_s: float = DEFAULT_MIN_SEGMENT_S,
    smooth_s: float = DEFAULT_SMOOTH_S,
    orientation_scale: float = ORIENTATION_SCALE,
    noise_floor: bool = True,
) -> list[Segment]:
    """Cut a demonstration into sub-goal segments: gripper events, then UVD inside.

    Parameters
    ----------
    demo : Demonstration
    embedding : str, callable, array-like (N, D) or path
        See :func:`demonstration_embedding` (default ``"object_relative"``).
    objects : dict name -> pose (7,) or (N, 7), optional
        Object poses [m, xyzw] in the base frame for ``"object_relative"``.
    gamma : float
        UVD threshold on the normalised distance curve (default 0.003).
    cut_on_gripper : bool
        Cut at every gripper open/close event (default True; ignored without a gripper).
    min_segment_s : float
        [s] minimum length of a UVD segment (gripper cuts are never dropped).
    smooth_s : float
        [s] smoothing window of the embeddings.
    orientation_scale : float
        [m/rad] for the built-in pose features.
    noise_floor : bool
        As in :func:`segment_uvd`.

    Returns
    -------
    list of Segment
        In time order, covering the whole demonstration, consecutive segments sharing
        their boundary frame; reasons "uvd", "gripper" and (last) "end".

    Raises
    ------
    InvalidInputError
        Bad arguments or embeddings.
    DemonstrationError
        Gripper events leave a segment shorter than 10 samples (debounce the gripper
        signal first).
    """
    demo = _check_demo(demo)
    g = _check_gamma(gamma)
    min_s = _check_scale(min_segment_s, "min_segment_s [s]")
    sm_s = _check_scale(smooth_s, "smooth_s [s]")
    E = demonstration_embedding(
        demo, embedding, objects=objects, orientation_scale=orientation_scale
    )
    n = demo.n_samples
    dt = float(np.median(np.diff(demo.t)))
    min_len = max(2, int(round(min_s / dt)))
    win = int(round(sm_s / dt))
    cuts: list[int] = []
    if cut_on_gripper and demo.gripper is not None:
        # an event in the first / last MIN_SAMPLES - 1 frames cannot leave a valid segment
        # before / after it: it is absorbed (the last segment's gripper_after is the final
        # state, the first segment starts in the initial one)
        cuts = [int(e) - 1 for e in gripper_events(demo.gripper)
                if MIN_SAMPLES <= e <= n - MIN_SAMPLES + 1]
    chunk_ends = [*cuts, n - 1]
    for a, b in zip([0, *cuts], chunk_ends, strict=True):
        if b - a + 1 < MIN_SAMPLES:
            raise DemonstrationError(
                f"Gripper events leave frames {a}..{b} ({b - a + 1} samples) of "
                f"{demo.name!r}, fewer than {MIN_SAMPLES}; debounce the gripper signal"
            )
    goals: list[int] = []
    reasons: list[str] = []
    for c, (a, b) in enumerate(zip([0, *cuts], chunk_ends, strict=True)):
        local = _uvd_goals(E[a : b + 1], g, min_len, win, bool(noise_floor))
        goals += [a + k for k in local]
        reasons += ["uvd"] * (len(local) - 1) + ["gripper" if c < len(cuts) else "end"]
    return _segments_from_goals(goals, reasons, demo.gripper)


def split_demonstration(demo: Demonstration, segments: list[Segment]) -> list[Demonstration]:
    """One :class:`Demonstration` per segment (frames ``start .. stop - 1``).

    Time stamps are kept (not re-zeroed); per-sample arrays in ``meta`` are sliced; the
    new ``meta['segment']`` records index, start, stop, goal_index, reason, gripper_after
    and the source name. Names are ``"<name>/segment<k>"``.

    Raises
    ------
    InvalidInputError
        A segment is not a :class:`Segment` or exceeds the demonstration.
    DemonstrationError
        A segment has fewer than 10 samples.
    """
    demo = _check_demo(demo)
    n = demo.n_samples
    out = []
    for k, seg in enumerate(segments):
        if not isinstance(seg, Segment):
            raise InvalidInputError(
                f"Expected segment {k} to be a Segment, got {type(seg).__name__}"
            )
        if seg.stop > n:
            raise InvalidInputError(
                f"Segment {k} ends at frame {seg.stop - 1}, past the last ({n - 1})"
            )
        if seg.n_samples < MIN_SAMPLES:
            raise DemonstrationError(
                f"Segment {k} (frames {seg.start}..{seg.stop - 1}) has {seg.n_samples} samples, "
                f"need >= {MIN_SAMPLES}"
            )
        sl = slice(seg.start, seg.stop)
        meta: dict[str, Any] = {}
        for key, value in demo.meta.items():
            if isinstance(value, np.ndarray) and value.ndim >= 1 and value.shape[0] == n:
                value = np.array(value[sl], copy=True)
                value.setflags(write=False)
            meta[key] = value
        meta["segment"] = {
            "index": k, "start": seg.start, "stop": seg.stop, "goal_index": seg.goal_index,
            "reason": seg.reason, "gripper_after": seg.gripper_after, "source": demo.name,
        }
        out.append(Demonstration(
            t=demo.t[sl], positions=demo.positions[sl], quaternions=demo.quaternions[sl],
            gripper=None if demo.gripper is None else demo.gripper[sl],
            name=f"{demo.name}/segment{k}", meta=meta,
        ))
    return out
