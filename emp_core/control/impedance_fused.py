"""The passive DS impedance controller's whole tick as one compiled call.

:class:`FusedTick` is the part of :class:`emp_core.control.impedance.PassiveDsImpedance` that
runs the arm's rigid-body terms and the law in one call of
:mod:`emp_core.control.tick_kernel` -- from state arrays (:meth:`FusedTick.step_fused`) or
straight from a JointState's message bytes into the command's (:meth:`FusedTick.
step_fused_bytes`) -- and keeps the damping matrix D of a desired velocity while the same
twist comes again (the controller ticks faster than the policy sends twists).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from emp_core.control import tick_kernel as _tick
from emp_core.control.damping import ds_damping_lists

__all__ = ["FusedTick"]


class FusedTick:
    """Mixed into :class:`~emp_core.control.impedance.PassiveDsImpedance` (its state: gains,
    damping basis, last command, the kernels' packed constants)."""

    compiled: bool
    _gains: Any
    _D: NDArray[np.float64]
    _damp_key: Any
    _basis_cols: Any
    _last_cmd: NDArray[np.float64]
    _no_hold: NDArray[np.float64]
    _hold_gains: NDArray[np.float64]
    _law7: NDArray[np.float64]
    _law_s: NDArray[np.float64]

    @property
    def fused(self) -> bool:
        """Whether :meth:`step_fused` is available (numba compiled the whole tick)."""
        return self.compiled and _tick.AVAILABLE

    def step_fused(self, q, dq, chain, tcp, twist_des, hold_pose, latch: bool = False):
        """The arm's terms and :meth:`step_unchecked` in one compiled call (:attr:`fused`).

        q, dq (7,) finite; ``chain``, ``tcp``: the arm (``ChainParameters.packed``);
        ``hold_pose`` (7,) or None (tracking); ``latch``: hold this tick's pose, written into
        ``hold_pose`` first. None when the tick did not go through (nothing changed: run the
        terms and :meth:`step_unchecked`), else ``(out, n_rate, n_sat, n_vel, ratio)``:
        ``out`` (138,) new (:data:`emp_core.control.tick_kernel.OUT_SIZE`).
        """
        basis, hold, hold_pose = self._fused_damping(twist_des, hold_pose, latch)
        out = np.empty(_tick.OUT_SIZE)  # new each tick: the caller keeps views of it
        status, n_rate, n_sat, n_vel, ratio = _tick.control_tick(
            q, dq, chain, tcp, twist_des, self._D, hold, hold_pose, self._hold_gains,
            self._law7, self._law_s, self._last_cmd, out,
        )  # fmt: skip
        if status != 1:
            return None
        self._basis_cols = basis
        self._last_cmd = out[131:138]
        return out, n_rate, n_sat, n_vel, ratio

    def step_fused_bytes(
        self, raw, ip, iv, cmd, icmd, chain, tcp, twist_des, hold_pose, latch: bool = False
    ):
        """:meth:`step_fused` on a joint state read from its message bytes, the torque written
        into the command message's bytes (:func:`emp_core.control.tick_kernel.
        control_tick_bytes`): ``raw`` (bytes) holds the 7 positions [rad] and 7 velocities
        [rad/s] as little-endian doubles from byte ``ip`` and ``iv`` on; ``cmd`` (bytearray)
        gets the 7 torques [N m] from byte ``icmd`` on. None when the tick did not go through
        -- a non-finite state included (nothing changed: decode the state and run
        :meth:`step_fused` or the separate calls) --, else as :meth:`step_fused`.
        """
        if not _tick.BYTES_AVAILABLE:
            return None
        basis, hold, hold_pose = self._fused_damping(twist_des, hold_pose, latch)
        out = np.empty(_tick.OUT_SIZE)  # new each tick: the caller keeps views of it
        try:
            status, n_rate, n_sat, n_vel, ratio = _tick.control_tick_bytes(
                raw, ip, iv, chain, tcp, twist_des, self._D, hold, hold_pose, self._hold_gains,
                self._law7, self._law_s, self._last_cmd, out, cmd, icmd,
            )  # fmt: skip
        except TypeError:  # arguments of types it was not compiled for (never compiles here)
            return None
        if status != 1:
            return None
        self._basis_cols = basis
        self._last_cmd = out[131:138]
        return out, n_rate, n_sat, n_vel, ratio

    def _fused_damping(self, twist_des, hold_pose, latch: bool):
        """D of this tick into ``self._D``; (basis to commit, hold flag, hold pose array)."""
        gn = self._gains
        D = self._D
        if hold_pose is None:
            f = twist_des[:3].tolist()
            key = self._damp_key
            if key is not None and key[1] is self._basis_cols and key[0] == f:
                # the desired velocity of the tick that set D and this basis: D is its
                # damping already (recomputing it would only re-orthogonalise the basis)
                return key[1], 0, self._no_hold
            prev = self._basis_cols
            Dl, basis = ds_damping_lists(f, gn._lam_t, prev, gn.speed_threshold)
            D[0, 0], D[0, 1], D[0, 2] = Dl[0]
            D[1, 0], D[1, 1], D[1, 2] = Dl[1]
            D[2, 0], D[2, 1], D[2, 2] = Dl[2]
            # valid once this tick commits ``basis``; not from no basis at all (a slow first
            # twist blends towards l1 I, the next one towards the kept basis)
            self._damp_key = None if prev is None else (f, basis)
            return basis, 0, self._no_hold
        self._damp_key = None
        Dl = gn._hold_D
        D[0, 0], D[0, 1], D[0, 2] = Dl[0]
        D[1, 0], D[1, 1], D[1, 2] = Dl[1]
        D[2, 0], D[2, 1], D[2, 2] = Dl[2]
        return self._basis_cols, (2 if latch else 1), hold_pose
