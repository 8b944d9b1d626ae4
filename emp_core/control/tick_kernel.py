"""A whole controller tick as one compiled call (optional: numba): rigid-body terms, hold
spring, passive DS law, guards and limits.

The controller node's tick was a chain of Python calls (the model's terms, the law, the
torque checks), each converting its result to numpy; in a process woken 500-1000 times a
second on a shared 2-core machine the interpreter's work, with cold caches, costs more than
the arithmetic. :func:`control_tick` runs, in one call,

1. :func:`emp_core.robot.dynamics_kernel.arm_terms` (TCP pose, Jacobian, n, g, M^-1),
2. the hold spring ``[K_x clip(x_hold - x); K_w clip(rotvec(q_hold q^-1))]`` when holding
   (:func:`emp_core.control.impedance.pose_error_wrench`), latching the pose first if asked,
3. :func:`emp_core.control.impedance_kernel.impedance_tick` (the law, guards, rate and
   magnitude limits),
4. ``J dq`` (the ``ee_twist``) and the largest ``|tau_i| / limit_i``,

and says whether everything is finite (the caller commits the new rate-limit reference,
``u``, only then). The damping matrix
D (3, 3) is the caller's (the DS basis blending keeps Python state,
:mod:`emp_core.control.damping`). Its caller is
:meth:`emp_core.control.impedance.PassiveDsImpedance.step_fused`;
``tests/test_tick_kernel.py`` keeps it equal to the separate calls (pinocchio's terms and the
numpy law).

numba caches a function's machine code keyed on its own file only, and this one compiles
the two kernels it calls into itself: :func:`_compile` clears this function's disk cache
whenever the source of those two modules changed since it was written (a stamp next to the
cache), so an edit there never runs stale code here.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from types import ModuleType

import numpy as np

from emp_core.control import impedance_kernel as _law
from emp_core.ds.kernel_support import import_numba
from emp_core.robot import dynamics_kernel as _dyn

__all__ = ["AVAILABLE", "OUT_SIZE", "control_tick", "control_tick_bytes", "warm_up"]

#: Length of ``out``: torque 7 | pose 7 | g 7 | J dq 6 | J 42 | n 7 | M^-1 49 | wrench 6 | u 7.
OUT_SIZE = 138


def _clip_norm3(v, limit):
    """v (3,) scaled down in place to norm ``limit`` if longer."""
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if n > limit:
        s = limit / n
        v[0] *= s
        v[1] *= s
        v[2] *= s


def hold_wrench(pose, hold_pose, hold_gains, extra):
    """The hold spring (6,) [N, N m] into ``extra``: pose, hold_pose (7,) (x, y, z, qx, qy,
    qz, qw); hold_gains (4,) = (K_x [N/m], K_w [N m/rad], max error [m], max angle [rad])."""
    e = np.empty(3)
    for i in range(3):
        e[i] = hold_pose[i] - pose[i]
    _clip_norm3(e, hold_gains[2])
    # rotvec(q_hold q^-1), shortest rotation (impedance._quat_rotvec_error)
    x1, y1, z1, w1 = hold_pose[3], hold_pose[4], hold_pose[5], hold_pose[6]
    x2, y2, z2, w2 = -pose[3], -pose[4], -pose[5], pose[6]
    ex = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
    ey = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
    ez = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
    ew = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    if ew < 0.0:
        ex, ey, ez, ew = -ex, -ey, -ez, -ew
    s = math.sqrt(ex * ex + ey * ey + ez * ez)
    k = 2.0 if s < 1e-9 else 2.0 * math.atan2(s, min(ew, 1.0)) / s
    r = np.empty(3)
    r[0], r[1], r[2] = k * ex, k * ey, k * ez
    _clip_norm3(r, hold_gains[3])
    for i in range(3):
        extra[i] = hold_gains[0] * e[i]
        extra[3 + i] = hold_gains[1] * r[i]


def control_tick(q, dq, chain, tcp, twist, D, hold, hold_pose, hold_gains, law7, law_s,
                 last, out):  # fmt: skip
    """One tick into ``out`` (:data:`OUT_SIZE`,); returns (status, n_rate, n_sat, n_vel, ratio).

    Parameters
    ----------
    q, dq : (7,) [rad], [rad/s]
        Finite joint state.
    chain, tcp : (7, 29), (16,)
        The arm (:meth:`emp_core.robot.dynamics_kernel.ChainParameters.packed`).
    twist : (6,)
        Desired (f [m/s], w_d [rad/s]), base frame (zeros while holding).
    D : (3, 3) [N s/m]
        Linear damping (the DS one, or the hold brake).
    hold : int
        0 tracking; 1 holding ``hold_pose`` (7,); 2 holding this tick's pose, written into
        ``hold_pose`` first (the latch). ``hold_gains`` (4,): see :func:`hold_wrench`.
    law7 : (5, 7)
        Rows: null-space posture [rad], joint-limit band's inner bounds low / high [rad],
        velocity guard's dq_max - margin [rad/s] (any < 0: off), torque limits [N m].
    law_s : (10,)
        Angular damping, null-space stiffness and damping, dynamic projector (1.0 / 0.0), its
        regularisation, joint-limit stiffness, velocity-guard margin and brake, rate-limit
        step per command [N m], gravity compensation (1.0 / 0.0).
    last : (7,) [N m]
        The torque above gravity sent last tick (read only; this tick's is ``out[131:138]``).

    Returns
    -------
    status : int
        1 done; 0 the law's null-space system was not positive definite, -1 M was not: the
        caller runs its reference path; 2 the torque or u is not finite.
    n_rate, n_sat, n_vel : int
        As :func:`emp_core.control.impedance_kernel.impedance_tick`.
    ratio : float
        max |torque_i| / limit_i.
    """
    pose = out[7:14]
    g = out[14:21]
    J = out[27:69].reshape((6, 7))
    nle = out[69:76]
    Minv = out[76:125].reshape((7, 7))
    if not _dyn.arm_terms(q, dq, chain, tcp, pose, J, nle, g, Minv):
        return -1, 0, 0, 0, 0.0
    for i in range(6):
        s = 0.0
        for j in range(7):
            s += J[i, j] * dq[j]
        out[21 + i] = s
    extra = np.zeros(6)
    if hold != 0:
        if hold == 2:
            for i in range(7):
                hold_pose[i] = pose[i]
        hold_wrench(pose, hold_pose, hold_gains, extra)
    torque = out[0:7]
    wrench = out[125:131]
    u = out[131:138]
    n_rate, n_sat, n_vel, ok = _law.impedance_tick(
        q, dq, J, Minv, nle, g, twist, D, law_s[0], extra, law7[0], law_s[1], law_s[2],
        law_s[3] != 0.0, law_s[4], law_s[5], law7[1], law7[2], law7[3], law_s[6], law_s[7],
        last, law_s[8], law_s[9] != 0.0, law7[4], torque, wrench, u,
    )  # fmt: skip
    if not ok:
        return 0, 0, 0, 0, 0.0
    ratio = 0.0
    uu = 0.0
    for j in range(7):
        r = abs(torque[j]) / law7[4, j]
        if not r <= ratio:  # NaN propagates
            ratio = r
        uu += u[j] * u[j]
    if not (math.isfinite(ratio) and math.isfinite(uu)):
        return 2, n_rate, n_sat, n_vel, ratio
    return 1, n_rate, n_sat, n_vel, ratio


def _read_doubles(raw, off, dst):
    """dst (n,) <- n little-endian doubles of the bytes ``raw`` from byte ``off`` on (any
    alignment: copied byte by byte through an aligned 8-byte buffer)."""
    t = np.empty(8, np.uint8)
    v = t.view(np.float64)
    for j in range(dst.shape[0]):
        b = off + 8 * j
        for k in range(8):
            t[k] = raw[b + k]
        dst[j] = v[0]


def _write_doubles(src, buf, off):
    """The doubles of src (n,) into the bytearray ``buf`` from byte ``off`` on (any alignment)."""
    t = np.empty(1, np.float64)
    b = t.view(np.uint8)
    for j in range(src.shape[0]):
        t[0] = src[j]
        at = off + 8 * j
        for k in range(8):
            buf[at + k] = b[k]


def control_tick_bytes(raw, ip, iv, chain, tcp, twist, D, hold, hold_pose, hold_gains, law7,
                       law_s, last, out, cmd, icmd):  # fmt: skip
    """:func:`control_tick` on a joint state read from its message bytes, its torque written
    into the command's bytes.

    ``raw``: the serialised JointState (bytes); ``ip``, ``iv``: byte offsets of its 7 positions
    [rad] and 7 velocities [rad/s] (little-endian doubles). ``cmd`` (bytearray): the command
    message, whose 7 doubles from byte ``icmd`` on get the torque when the status is 1 (left
    as they were otherwise). Returns :func:`control_tick`'s tuple, with status 3 when the
    state is not finite (a sum over it is not: NaN or inf anywhere, or above ~1e308) -- then
    nothing was computed. The other arguments: :func:`control_tick`.
    """
    q = np.empty(7)
    dq = np.empty(7)
    _read_doubles(raw, ip, q)
    _read_doubles(raw, iv, dq)
    s = 0.0
    for j in range(7):
        s += q[j] + dq[j]
    if not math.isfinite(s):
        return 3, 0, 0, 0, 0.0
    res = control_tick(q, dq, chain, tcp, twist, D, hold, hold_pose, hold_gains, law7, law_s,
                       last, out)  # fmt: skip
    if res[0] == 1:
        _write_doubles(out[0:7], cmd, icmd)
    return res


def _deps_stamp() -> str:
    """Hash of the sources compiled into :func:`control_tick` besides this file."""
    h = hashlib.sha256()
    for module in (_dyn, _law):
        h.update(Path(module.__file__ or "").read_bytes())
    return h.hexdigest()[:24]


def _compile(numba: ModuleType):
    """The compiled :func:`control_tick` and :func:`control_tick_bytes`, their disk caches
    cleared when the kernels they call changed (numba checks this file only); uncached if the
    caches cannot be checked."""
    global _clip_norm3, hold_wrench, _read_doubles, _write_doubles
    _clip_norm3 = numba.njit(cache=True, inline="always")(_clip_norm3)
    hold_wrench = numba.njit(cache=True)(hold_wrench)
    _read_doubles = numba.njit(cache=True, inline="always")(_read_doubles)
    _write_doubles = numba.njit(cache=True, inline="always")(_write_doubles)
    fns = (control_tick, control_tick_bytes)
    try:
        dispatchers = tuple(numba.njit(cache=True)(fn) for fn in fns)
        stamp_file = Path(dispatchers[0]._cache._cache_path) / "tick_kernel.deps"
        stamp = _deps_stamp()
        if not stamp_file.is_file() or stamp_file.read_text() != stamp:
            for dispatcher in dispatchers:
                dispatcher._cache.flush()
            stamp_file.write_text(stamp)
        return dispatchers
    except Exception:  # noqa: BLE001 - numba's cache internals moved: never run stale code
        return tuple(numba.njit(cache=False)(fn) for fn in fns)


NUMBA = import_numba()
AVAILABLE = False
#: :func:`control_tick_bytes` compiled (known after :func:`warm_up`)
BYTES_AVAILABLE = False
if NUMBA is not None and _dyn.AVAILABLE and _law.AVAILABLE:
    try:
        control_tick, control_tick_bytes = _compile(NUMBA)
        AVAILABLE = True
    except Exception as exc:  # noqa: BLE001 - any numba failure: the separate calls, say so
        import warnings

        warnings.warn(
            f"numba {getattr(NUMBA, '__version__', '?')}: the fused controller tick is not "
            f"available ({type(exc).__name__}: {exc}); the controller calls its parts",
            RuntimeWarning,
            stacklevel=2,
        )


_warm = False


def warm_up() -> None:
    """Compile (or load from the disk cache) :func:`control_tick` and
    :func:`control_tick_bytes` now, once per process."""
    global _warm, BYTES_AVAILABLE
    if _warm or not AVAILABLE:
        return
    chain = np.zeros((7, 29))
    chain[:, [0, 4, 8, 19, 23, 27]] = 1.0  # identity placements and inertias
    chain[:, 14] = chain[:, 15] = 1.0  # z axes, unit masses
    tcp = np.zeros(16)
    tcp[[2, 3, 7, 11, 15]] = -9.81, 1.0, 1.0, 1.0, 6.0
    law7 = np.zeros((5, 7))
    law7[1:] = np.array([[-1.0], [1.0], [1.0], [1.0]])
    law_s = np.array([1.0, 1.0, 1.0, 1.0, 1e-6, 1.0, 0.5, 1.0, 1.0, 1.0])
    z7 = np.zeros(7)
    for hold in (0, 2):
        control_tick(z7, z7, chain, tcp, np.zeros(6), np.eye(3), hold, np.zeros(7),
                     np.ones(4), law7, law_s, np.zeros(7), np.empty(OUT_SIZE))  # fmt: skip
    try:
        for hold in (0, 2):
            control_tick_bytes(bytes(128), 4, 68, chain, tcp, np.zeros(6), np.eye(3), hold,
                               np.zeros(7), np.ones(4), law7, law_s, np.zeros(7),
                               np.empty(OUT_SIZE), bytearray(64), 4)  # fmt: skip
        BYTES_AVAILABLE = True
    except Exception as exc:  # noqa: BLE001 - the tick on decoded arrays still works
        import warnings

        warnings.warn(
            f"the controller tick from message bytes is not available ({type(exc).__name__}: "
            f"{exc}); states are decoded first",
            RuntimeWarning,
            stacklevel=2,
        )
    # its argument types are fixed (bytes, ints, float arrays, a bytearray): a call of other
    # types raises TypeError instead of compiling for ~40 s inside a control loop
    control_tick_bytes.disable_compile()  # type: ignore[attr-defined]
    _warm = True
