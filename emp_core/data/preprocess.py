"""Preprocessing of demonstrations: trim, resample, smooth, validate.

Pure functions: each takes a :class:`~emp_core.data.demonstration.Demonstration` and returns a NEW one
(the input and its arrays are never modified). Quaternions are (x, y, z, w), positions
[m], times [s], angular velocities [rad/s] in the base frame.

:func:`preprocess` chains them with the defaults below, which were checked on every file
of the data sets in ``data/`` (first demo of each ``se3_demos`` file, all LASA motions):

* :func:`trim_still` -- drop the still start and end. A sample "moves" when its
  speed (norm of the mean velocity over a centred ``filter_window_s`` = 0.1 s) exceeds
  ``min(speed_threshold, relative_threshold * peak speed)`` = min(0.01 m/s, 5 % of the
  peak) or its angular speed exceeds min(0.05 rad/s, 5 % of the peak). One sample of
  margin is kept on each side.
* :func:`resample` -- uniform grid of exactly ``dt`` (0.01 s) ending at the last sample
  (the attractor is kept; less than ``dt`` is lost at the start). Positions by cubic
  spline (``"linear"``/``"pchip"`` available), quaternions by slerp between the
  bracketing samples (sign-continuous).
* :func:`smooth` -- Savitzky-Golay (window 0.2 s, cubic) on positions; quaternions by
  the same filter applied to rotation vectors ``log(q_i^* q_j)`` of the window relative
  to each sample's own orientation, mapped back and renormalised.
* :func:`check_demonstration` -- path length >= 0.01 m or total rotation >= 0.05 rad
  ("no motion" otherwise), at least 10 samples and 0.2 s. Both are noise-robust: the path
  length counted is at most twice the largest distance from the median position (the
  rotation likewise from the mean orientation), so a hand held still under 0.5 mm / 0.2 deg
  of tracking noise (sample-to-sample path 0.7 m over 10 s) is "no motion"; positions or
  times whose scale is implausible for a robot arm (coordinates beyond
  :data:`MAX_PLAUSIBLE_POSITION_M`, sample periods over :data:`MAX_PLAUSIBLE_DT_S` with a
  duration over :data:`MAX_PLAUSIBLE_DURATION_S`) are refused naming the likely unit (mm,
  ms).
* noise in :func:`trim_still`: the window speeds of white noise of standard deviation
  sigma have a floor of about ``4 sqrt(2) sigma / window``; the tracking noise is
  estimated from the second differences (median absolute deviation) and the window is
  widened until that floor is below half the threshold, so a still end under 0.5 mm of
  noise is trimmed as a clean one.

NaN/inf, too few samples and non-increasing time stamps are already rejected when a
:class:`~emp_core.data.demonstration.Demonstration` is built (``DemonstrationError``).

Per-sample arrays in ``meta`` (first dimension N, e.g. joint data of the Franka files)
are sliced by :func:`trim_still`, kept by :func:`smooth` (not smoothed) and dropped by
:func:`resample`; ``meta['preprocessing']`` lists the steps applied.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline, PchipInterpolator
from scipy.signal import savgol_coeffs, savgol_filter

from emp_core._validate import positive
from emp_core.exceptions import DemonstrationError, InvalidInputError
from emp_core.geometry.rotations import (
    make_sign_continuous,
    quat_conjugate,
    quat_multiply,
    quaternion_distance,
    quaternion_from_rotvec,
    rotvec_from_quaternion,
    slerp,
)

from .demonstration import MIN_SAMPLES, Demonstration

__all__ = [
    "DEFAULT_DT",
    "check_demonstration",
    "trim_still",
    "resample",
    "smooth",
    "preprocess",
    "total_rotation",
]

#: Default sample period [s] of :func:`preprocess`.
DEFAULT_DT = 0.01
#: Absolute still thresholds of :func:`trim_still`: [m/s] and [rad/s].
DEFAULT_SPEED_THRESHOLD = 0.01
DEFAULT_ANGULAR_SPEED_THRESHOLD = 0.05
#: Fraction of the peak (filtered) speed below which a sample counts as still.
DEFAULT_RELATIVE_THRESHOLD = 0.05
#: Moving-average window [s] applied to speeds before thresholding.
DEFAULT_FILTER_WINDOW_S = 0.1
#: Savitzky-Golay window [s] and polynomial order of :func:`smooth`.
DEFAULT_SMOOTH_WINDOW_S = 0.2
DEFAULT_POLYORDER = 3
#: Minimum path length [m] / total rotation [rad] / duration [s] of a usable demonstration.
DEFAULT_MIN_PATH_LENGTH = 0.01
DEFAULT_MIN_ROTATION = 0.05
DEFAULT_MIN_DURATION = 0.2
#: Largest plausible |coordinate| [m] of an end-effector position (a robot arm's reach is
#: ~1 m; a recording in millimetres has coordinates of hundreds).
MAX_PLAUSIBLE_POSITION_M = 20.0
#: A median sample period above this [s] together with a duration above
#: MAX_PLAUSIBLE_DURATION_S [s] is a recording in milliseconds.
MAX_PLAUSIBLE_DT_S = 0.5
MAX_PLAUSIBLE_DURATION_S = 600.0
#: Quantile factor of the noise floor of the window speeds (module docstring).
_NOISE_FLOOR_FACTOR = 4.0 * np.sqrt(2.0)

_UNIFORM_RTOL = 1e-6


# --------------------------------------------------------------------------- helpers


def _check_demo(demo: Any) -> Demonstration:
    if not isinstance(demo, Demonstration):
        raise InvalidInputError(f"Expected a Demonstration, got {type(demo).__name__}")
    return demo


def _meta_with_step(
    demo: Demonstration,
    step: dict[str, Any],
    per_sample: str,
    index: NDArray[np.intp] | None = None,
) -> dict[str, Any]:
    """Copy of ``demo.meta`` with ``step`` appended; per-sample arrays 'keep'/'slice'/'drop'."""
    n = demo.n_samples
    meta: dict[str, Any] = {}
    for key, value in demo.meta.items():
        if key == "preprocessing":
            continue
        if isinstance(value, np.ndarray) and value.ndim >= 1 and value.shape[0] == n:
            if per_sample == "drop":
                continue
            if per_sample == "slice":
                value = np.array(value[index], copy=True)
                value.setflags(write=False)
        meta[key] = value
    meta["preprocessing"] = (*demo.meta.get("preprocessing", ()), step)
    return meta


def _rebuild(
    demo: Demonstration,
    t: NDArray,
    x: NDArray,
    q: NDArray,
    gripper: NDArray | None,
    meta: dict[str, Any],
) -> Demonstration:
    return Demonstration(
        t=t, positions=x, quaternions=q, gripper=gripper, name=demo.name, meta=meta
    )


def _is_uniform(t: NDArray[np.float64]) -> tuple[bool, float]:
    dt = np.diff(t)
    h = float(np.median(dt))
    return bool(np.max(np.abs(dt - h)) <= _UNIFORM_RTOL * max(h, 1e-12) + 1e-12), h


def total_rotation(demo: Demonstration) -> float:
    """Accumulated rotation [rad] along the demonstration (sum of sample-to-sample angles)."""
    q = _check_demo(demo).quaternions
    return float(np.sum(quaternion_distance(q[1:], q[:-1])))


# --------------------------------------------------------------------------- validation


def check_demonstration(
    demo: Demonstration,
    *,
    min_samples: int = MIN_SAMPLES,
    min_duration: float = DEFAULT_MIN_DURATION,
    min_path_length: float = DEFAULT_MIN_PATH_LENGTH,
    min_rotation: float = DEFAULT_MIN_ROTATION,
) -> Demonstration:
    """Check that a demonstration can be learned from; return it unchanged.

    Parameters
    ----------
    demo : Demonstration
    min_samples : int
        Minimum number of samples.
    min_duration : float
        Minimum duration [s].
    min_path_length, min_rotation : float
        "No motion" when the path length [m] is below ``min_path_length`` AND the total
        rotation [rad] is below ``min_rotation``.

    Raises
    ------
    DemonstrationError
        Too short (samples or duration) or no motion.
    InvalidInputError
        ``demo`` is not a Demonstration.
    """
    demo = _check_demo(demo)
    if demo.n_samples < int(min_samples):
        raise DemonstrationError(
            f"Demonstration {demo.name!r} too short: {demo.n_samples} samples, "
            f"need >= {int(min_samples)}"
        )
    if demo.duration < float(min_duration):
        raise DemonstrationError(
            f"Demonstration {demo.name!r} too short: lasts {demo.duration:.3g} s, "
            f"need >= {float(min_duration):.3g} s"
        )
    _check_units(demo)
    x = demo.positions
    extent = float(np.max(np.linalg.norm(x - np.median(x, axis=0), axis=1)))
    length = min(demo.path_length(), 2.0 * extent)
    q = make_sign_continuous(demo.quaternions)
    q = np.where((q @ q[0] < 0.0)[:, None], -q, q)
    q_mean = q.mean(axis=0)
    q_mean /= max(float(np.linalg.norm(q_mean)), 1e-12)
    rotation = min(total_rotation(demo), 2.0 * float(np.max(quaternion_distance(q, q_mean))))
    if length < float(min_path_length) and rotation < float(min_rotation):
        raise DemonstrationError(
            f"Demonstration {demo.name!r} has no motion: path length {length:.3g} m < "
            f"{float(min_path_length):.3g} m and rotation {rotation:.3g} rad < "
            f"{float(min_rotation):.3g} rad (noise-robust: at most twice the largest distance "
            "from the median pose)"
        )
    return demo


def _check_units(demo: Demonstration) -> None:
    """Refuse positions or time stamps whose scale names another unit (module docstring)."""
    big = float(np.max(np.abs(demo.positions)))
    if big > MAX_PLAUSIBLE_POSITION_M:
        raise DemonstrationError(
            f"Demonstration {demo.name!r}: positions up to {big:.4g} m, implausible for an "
            f"end-effector (> {MAX_PLAUSIBLE_POSITION_M:g} m); are they in millimetres? "
            "Positions must be in metres"
        )
    dt = float(np.median(np.diff(demo.t)))
    if dt > MAX_PLAUSIBLE_DT_S and demo.duration > MAX_PLAUSIBLE_DURATION_S:
        raise DemonstrationError(
            f"Demonstration {demo.name!r}: median sample period {dt:.4g} s over "
            f"{demo.duration:.4g} s; are the time stamps in milliseconds? Times must be in "
            "seconds"
        )


# --------------------------------------------------------------------------- trimming


def _window_speeds(
    demo: Demonstration, window_s: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Linear [m/s] and angular [rad/s] speeds (N,) averaged over a centred window [s].

    Secants ``|x_hi - x_lo| / (t_hi - t_lo)`` and ``|rotvec(q_hi q_lo^*)| / (t_hi - t_lo)``
    with ``lo = i - h``, ``hi = i + h`` clipped to the samples (the window shrinks to one
    side at the ends), ``h >= 1`` samples: the mean velocity vector over the window, so
    white noise is averaged out rather than rectified.
    """
    n = demo.n_samples
    dt = float(np.median(np.diff(demo.t)))
    h = max(1, int(round(0.5 * window_s / dt)))
    i = np.arange(n)
    lo = np.clip(i - h, 0, n - 1)
    hi = np.clip(i + h, 0, n - 1)
    span = demo.t[hi] - demo.t[lo]
    lin = np.linalg.norm(demo.positions[hi] - demo.positions[lo], axis=1) / span
    q = demo.quaternions
    ang = (
        np.linalg.norm(rotvec_from_quaternion(quat_multiply(q[hi], quat_conjugate(q[lo]))), axis=1)
        / span
    )
    return lin, ang


def trim_still(
    demo: Demonstration,
    speed_threshold: float = DEFAULT_SPEED_THRESHOLD,
    angular_speed_threshold: float = DEFAULT_ANGULAR_SPEED_THRESHOLD,
    *,
    relative_threshold: float = DEFAULT_RELATIVE_THRESHOLD,
    filter_window_s: float = DEFAULT_FILTER_WINDOW_S,
    margin_samples: int = 1,
) -> Demonstration:
    """Drop the still samples at the start and the end of a demonstration.

    Parameters
    ----------
    demo : Demonstration
    speed_threshold : float
        [m/s] a sample moves if its filtered speed exceeds
        ``min(speed_threshold, relative_threshold * peak filtered speed)``.
    angular_speed_threshold : float
        [rad/s] likewise for the angular speed (base frame); a sample moves if either
        speed is above its threshold.
    relative_threshold : float
        Fraction of the peak speed (so slow data sets such as LASA, peak 2-7 cm/s, are
        trimmed sensibly too).
    filter_window_s : float
        [s] speeds are the mean velocity vectors over a centred window of this length
        (secant displacement / time; one-sided at the ends), which averages noise out
        instead of rectifying it.
    margin_samples : int
        Still samples kept on each side of the moving part.

    Returns
    -------
    Demonstration
        The samples from the first to the last moving one (plus margins).
        ``meta['preprocessing'][-1]`` records the kept index range.

    Raises
    ------
    DemonstrationError
        Nothing moves, or fewer than 10 samples remain.
    """
    demo = _check_demo(demo)
    v_thr = positive(speed_threshold, "speed_threshold", unit="m/s", allow_zero=True)
    w_thr = positive(
        angular_speed_threshold, "angular_speed_threshold", unit="rad/s", allow_zero=True
    )
    rel = positive(relative_threshold, "relative_threshold", unit="1", allow_zero=True)
    win = positive(filter_window_s, "filter_window_s", unit="s", allow_zero=True)
    margin = int(margin_samples)
    if margin < 0:
        raise InvalidInputError(f"Expected margin_samples >= 0, got {margin_samples}")
    speed, ang_speed = _window_speeds(demo, win)
    v_lim = min(v_thr, rel * float(np.max(speed)))
    w_lim = min(w_thr, rel * float(np.max(ang_speed)))
    # tracking noise: widen the window until its noise floor is below half the thresholds
    sig_x, sig_q = _noise_levels(demo)
    need = 0.0
    if v_lim > 0.0:
        need = max(need, _NOISE_FLOOR_FACTOR * sig_x / (0.5 * v_lim))
    if w_lim > 0.0:
        need = max(need, _NOISE_FLOOR_FACTOR * sig_q / (0.5 * w_lim))
    widened = 0  # samples the widened centred window reaches beyond the nominal one
    moving_nominal = (speed > v_lim) | (ang_speed > w_lim)
    if need > win:
        dt = float(np.median(np.diff(demo.t)))
        h0 = max(1, int(round(0.5 * win / dt)))
        win = min(need, 0.25 * demo.duration)
        widened = max(0, max(1, int(round(0.5 * win / dt))) - h0)
        speed, ang_speed = _window_speeds(demo, win)
        v_lim = min(v_thr, rel * float(np.max(speed)))
        w_lim = min(w_thr, rel * float(np.max(ang_speed)))
    moving = (speed > v_lim) | (ang_speed > w_lim)
    if widened and np.any(moving):
        # A wide centred window sees the motion up to `widened` samples before it starts and
        # after it ends. Take that back, but never past where the nominal window already
        # says "moving" (with strong noise it says so early: then nothing is taken back).
        idx = np.flatnonzero(moving)
        a, b = int(idx[0]), int(idx[-1])
        ahead = np.flatnonzero(moving_nominal[a:])
        behind = np.flatnonzero(moving_nominal[: b + 1])
        a2 = min(a + widened, a + int(ahead[0])) if ahead.size else a
        b2 = max(b - widened, int(behind[-1])) if behind.size else b
        if b2 - a2 + 1 >= MIN_SAMPLES:
            moving = np.zeros_like(moving)
            moving[a2 : b2 + 1] = True
    if not np.any(moving):
        raise DemonstrationError(
            f"Demonstration {demo.name!r} has no motion: speed never exceeds {v_lim:.3g} m/s "
            f"and angular speed never exceeds {w_lim:.3g} rad/s"
        )
    idx = np.flatnonzero(moving)
    i0 = max(0, int(idx[0]) - margin)
    i1 = min(demo.n_samples - 1, int(idx[-1]) + margin)
    if i1 - i0 + 1 < MIN_SAMPLES:
        raise DemonstrationError(
            f"Demonstration {demo.name!r} too short after trimming still parts: "
            f"{i1 - i0 + 1} samples remain (indices {i0}..{i1}), need >= {MIN_SAMPLES}"
        )
    keep = np.arange(i0, i1 + 1)
    step = {
        "step": "trim_still",
        "kept": (i0, i1),
        "n_before": demo.n_samples,
        "speed_threshold": v_lim,
        "angular_speed_threshold": w_lim,
    }
    meta = _meta_with_step(demo, step, "slice", keep)
    g = None if demo.gripper is None else demo.gripper[keep]
    return _rebuild(demo, demo.t[keep], demo.positions[keep], demo.quaternions[keep], g, meta)


def _noise_levels(demo: Demonstration) -> tuple[float, float]:
    """Per-axis white-noise standard deviations of positions [m] and orientations [rad]:
    the median absolute deviation of the second differences over sqrt(6) (the largest axis),
    which smooth motion hardly contributes to at 100 Hz."""
    if demo.n_samples < 5:
        return 0.0, 0.0
    d2 = np.diff(demo.positions, n=2, axis=0)
    mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
    sig_x = float(np.max(1.4826 * mad / np.sqrt(6.0)))
    q = demo.quaternions
    inc = rotvec_from_quaternion(quat_multiply(q[1:], quat_conjugate(q[:-1])))
    dr = np.diff(inc, axis=0)
    madq = np.median(np.abs(dr - np.median(dr, axis=0)), axis=0)
    sig_q = float(np.max(1.4826 * madq / np.sqrt(6.0)))
    return sig_x, sig_q


# --------------------------------------------------------------------------- resampling


def _slerp_sequence(
    t: NDArray[np.float64], quaternions: NDArray[np.float64], t_new: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Slerp a sign-continuous (N, 4) xyzw sequence sampled at ``t`` (N,) [s] onto ``t_new``.

    Unchecked helper: ``t`` strictly increasing, ``t_new`` inside ``[t[0], t[-1]]``.
    Returns (M, 4) unit quaternions, sign-continuous with the input.
    """
    q = quaternions
    j = np.clip(np.searchsorted(t, t_new, side="right") - 1, 0, len(t) - 2)
    s = np.clip((t_new - t[j]) / (t[j + 1] - t[j]), 0.0, 1.0)
    # slerp stays in q0's hemisphere: the output follows the (sign-continuous) input's signs
    out = slerp(q[j], q[j + 1], s)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def resample(demo: Demonstration, dt: float = DEFAULT_DT, method: str = "cubic") -> Demonstration:
    """Resample a demonstration onto a uniform time grid of period ``dt``.

    Parameters
    ----------
    demo : Demonstration
    dt : float
        Sample period [s]. The grid is ``t[-1] - dt * k``, k = n-1 .. 0, with
        ``n = floor(duration / dt) + 1``: it ends exactly at the last sample.
    method : {"cubic", "pchip", "linear"}
        Position interpolation (cubic spline, shape-preserving cubic, or linear).
        Quaternions are always slerped between the bracketing samples.

    Returns
    -------
    Demonstration
        Same start/end frames; ``np.diff(t) == dt`` up to rounding. The gripper state is
        held from the previous sample; per-sample ``meta`` arrays are dropped.

    Raises
    ------
    InvalidInputError
        ``dt`` not positive, or an unknown ``method``.
    DemonstrationError
        Fewer than 10 samples at this ``dt``.
    """
    demo = _check_demo(demo)
    dt = positive(dt, "dt", unit="s")
    if method not in ("cubic", "pchip", "linear"):
        raise InvalidInputError(f"Expected method 'cubic', 'pchip' or 'linear', got {method!r}")
    t = demo.t
    n = int(np.floor(demo.duration / dt + 1e-9)) + 1
    if n < MIN_SAMPLES:
        raise DemonstrationError(
            f"Demonstration {demo.name!r} too short to resample: {demo.duration:.3g} s "
            f"at dt = {dt:.3g} s "
            f"gives {n} samples, need >= {MIN_SAMPLES}"
        )
    t_new = t[-1] - dt * np.arange(n - 1, -1, -1, dtype=float)
    t_query = np.clip(t_new, t[0], t[-1])
    x = demo.positions
    if method == "cubic":
        x_new = CubicSpline(t, x, axis=0)(t_query)
    elif method == "pchip":
        x_new = PchipInterpolator(t, x, axis=0)(t_query)
    else:
        x_new = np.stack([np.interp(t_query, t, x[:, k]) for k in range(x.shape[1])], axis=1)
    q_new = _slerp_sequence(t, make_sign_continuous(demo.quaternions), t_query)
    g = None
    if demo.gripper is not None:
        j = np.clip(np.searchsorted(t, t_query, side="right") - 1, 0, len(t) - 1)
        g = demo.gripper[j]
    step = {"step": "resample", "dt": dt, "method": method, "n_before": demo.n_samples}
    return _rebuild(demo, t_new, x_new, q_new, g, _meta_with_step(demo, step, "drop"))


# --------------------------------------------------------------------------- smoothing


def _window_samples(window_s: float, h: float, n: int, polyorder: int) -> int:
    w = int(round(window_s / h))
    w = w + 1 if w % 2 == 0 else w
    w = max(w, polyorder + 1 + (polyorder % 2))  # odd and > polyorder
    if w > n:
        w = n if n % 2 == 1 else n - 1
    return w


def _smooth_quaternions(q: NDArray[np.float64], w: int, polyorder: int) -> NDArray[np.float64]:
    """Savitzky-Golay on rotation vectors relative to each sample (window w, odd)."""
    n = q.shape[0]
    half = w // 2
    start = np.clip(np.arange(n) - half, 0, n - w)  # window start per sample ('interp' edges)
    pos = np.arange(n) - start  # where the sample sits inside its window
    coeffs = np.stack([savgol_coeffs(w, polyorder, pos=p, use="dot") for p in range(w)])  # (w, w)
    win_idx = start[:, None] + np.arange(w)[None, :]  # (n, w)
    rel = quat_multiply(quat_conjugate(q)[:, None, :], q[win_idx])  # (n, w, 4) q_i^* q_j
    rv = rotvec_from_quaternion(rel)  # (n, w, 3), continuous because |angle| is small
    delta = np.einsum("nw,nwk->nk", coeffs[pos], rv)
    out = quat_multiply(q, quaternion_from_rotvec(delta))
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def smooth(
    demo: Demonstration,
    window_s: float = DEFAULT_SMOOTH_WINDOW_S,
    polyorder: int = DEFAULT_POLYORDER,
) -> Demonstration:
    """Savitzky-Golay smoothing of positions and orientations of a uniformly sampled demo.

    Parameters
    ----------
    demo : Demonstration
        Uniformly sampled (use :func:`resample` first).
    window_s : float
        Window length [s]; rounded to an odd number of samples > ``polyorder`` (and at
        most N).
    polyorder : int
        Polynomial order (>= 1).

    Returns
    -------
    Demonstration
        Same time stamps; positions filtered per axis (``mode='interp'`` at the ends);
        each quaternion ``q_i`` replaced by ``q_i exp(sum_j c_j log(q_i^* q_j))`` over its
        window (the same Savitzky-Golay weights, in the tangent space at ``q_i``),
        renormalised and sign-continuous.

    Raises
    ------
    InvalidInputError
        Non-uniform time stamps, bad window or order.
    """
    demo = _check_demo(demo)
    window_s = positive(window_s, "window_s", unit="s")
    polyorder = int(polyorder)
    if polyorder < 1:
        raise InvalidInputError(f"Expected polyorder >= 1, got {polyorder}")
    uniform, h = _is_uniform(demo.t)
    if not uniform:
        raise InvalidInputError(
            f"smooth() needs uniformly sampled time stamps; demonstration {demo.name!r} is not "
            "(call resample() first)"
        )
    w = _window_samples(window_s, h, demo.n_samples, polyorder)
    if w <= polyorder:
        raise InvalidInputError(f"Too few samples ({demo.n_samples}) for polyorder {polyorder}")
    x = savgol_filter(demo.positions, w, polyorder, axis=0, mode="interp")
    q = make_sign_continuous(
        _smooth_quaternions(make_sign_continuous(demo.quaternions), w, polyorder)
    )
    if np.dot(q[0], demo.quaternions[0]) < 0.0:
        q = -q
    step = {"step": "smooth", "window_samples": w, "polyorder": polyorder}
    return _rebuild(demo, demo.t, x, q, demo.gripper, _meta_with_step(demo, step, "keep"))


# --------------------------------------------------------------------------- pipeline


def preprocess(
    demo: Demonstration,
    dt: float = DEFAULT_DT,
    *,
    trim: bool = True,
    speed_threshold: float = DEFAULT_SPEED_THRESHOLD,
    angular_speed_threshold: float = DEFAULT_ANGULAR_SPEED_THRESHOLD,
    smooth_window_s: float | None = DEFAULT_SMOOTH_WINDOW_S,
    method: str = "cubic",
    min_path_length: float = DEFAULT_MIN_PATH_LENGTH,
    min_rotation: float = DEFAULT_MIN_ROTATION,
    min_duration: float = DEFAULT_MIN_DURATION,
) -> Demonstration:
    """Validate, trim still parts, resample to ``dt`` and smooth a demonstration.

    Parameters
    ----------
    demo : Demonstration
    dt : float
        Output sample period [s] (default 0.01).
    trim : bool
        Apply :func:`trim_still` with ``speed_threshold`` [m/s] and
        ``angular_speed_threshold`` [rad/s] (default True).
    smooth_window_s : float or None
        Savitzky-Golay window [s] of :func:`smooth` (default 0.2); None skips smoothing.
    method : str
        Position interpolation of :func:`resample`.
    min_path_length, min_rotation, min_duration : float
        Thresholds of :func:`check_demonstration` [m], [rad], [s], applied before and
        after processing.

    Returns
    -------
    Demonstration
        Uniform ``dt``, sign-continuous quaternions with the final (attractor) one at
        ``w >= 0``.

    Raises
    ------
    DemonstrationError
        No motion, or too short before or after processing.
    InvalidInputError
        Bad parameters.
    """
    checks: dict[str, Any] = {
        "min_path_length": min_path_length,
        "min_rotation": min_rotation,
        "min_duration": min_duration,
    }
    out = check_demonstration(demo, **checks)
    if trim:
        out = trim_still(out, speed_threshold, angular_speed_threshold)
    out = resample(out, dt, method=method)
    if smooth_window_s is not None:
        out = smooth(out, smooth_window_s)
    q = make_sign_continuous(out.quaternions)
    if q[-1, 3] < 0.0:
        q = -q
    out = Demonstration(
        t=out.t,
        positions=out.positions,
        quaternions=q,
        gripper=out.gripper,
        name=out.name,
        meta=out.meta,
    )
    return check_demonstration(out, **checks)
