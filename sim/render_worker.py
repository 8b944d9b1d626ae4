"""Camera rendering off the physics loop: a child process with a mirror of the scene.

PyBullet's TinyRenderer holds the GIL for the whole frame (25-80 ms), so rendering in the
simulator's process would stall its physics loop. :class:`RenderWorker` starts a child
process (``spawn``; no ROS in it) that builds its own :class:`~sim.robot.FrankaSim` from
the same scene and URDF (never stepped), and for each request teleports the robot and the
objects to the snapshot it is sent and renders one RGB frame. At most one request is in
flight; the caller skips frames while the worker is busy.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .scene import Scene

__all__ = ["RenderWorker", "RenderResult"]


class RenderResult:
    """One rendered frame: ``stamp_ns`` of the snapshot, ``rgb`` bytes (h * w * 3), ``render_s``."""

    __slots__ = ("stamp_ns", "rgb", "render_s")

    def __init__(self, stamp_ns: int, rgb: bytes, render_s: float) -> None:
        self.stamp_ns = stamp_ns
        self.rgb = rgb
        self.render_s = render_s


def _worker_main(conn, scene: Scene, urdf_path: str) -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when we stop
    from .robot import FrankaSim

    sim = FrankaSim(scene, urdf_path=urdf_path)
    conn.send(("ready", None))
    try:
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                return
            if msg is None:
                return
            stamp_ns, dofs, poses, gripper = msg
            sim.set_visual_state(dofs, poses, gripper)
            t0 = time.perf_counter()
            rgb = sim.render_camera()
            conn.send((stamp_ns, time.perf_counter() - t0))
            conn.send_bytes(rgb.tobytes())
    finally:
        sim.close()


class RenderWorker:
    """A child process that renders the scene camera on request.

    Parameters
    ----------
    scene : Scene
        Must have a camera.
    urdf_path : path
        The same URDF as the simulator's.
    start_timeout_s : float
        How long to wait for the child to load the scene [s].
    """

    def __init__(self, scene: Scene, urdf_path: str | Path, start_timeout_s: float = 30.0) -> None:
        if scene.camera is None:
            raise ValueError("RenderWorker needs a scene with a camera")
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe(duplex=True)
        self._proc = ctx.Process(
            target=_worker_main, args=(child, scene, str(urdf_path)), name="sim-render", daemon=True
        )
        self._proc.start()
        child.close()
        self.busy = False
        if not self._conn.poll(start_timeout_s):
            self.close()
            raise RuntimeError(f"render worker did not start within {start_timeout_s} s")
        tag, _ = self._conn.recv()
        if tag != "ready":
            self.close()
            raise RuntimeError("render worker failed to start")

    def request(
        self,
        stamp_ns: int,
        dof_positions: NDArray[np.float64],
        object_poses: NDArray[np.float64],
        demo_gripper: tuple[NDArray[np.float64], float] | None = None,
    ) -> bool:
        """Ask for a frame of the given snapshot; False (nothing sent) if one is in flight.

        ``demo_gripper``: ``(tcp_pose (7,), width [m])`` of the scene's demonstration gripper.
        """
        if self.busy:
            return False
        self._conn.send((stamp_ns, dof_positions, object_poses, demo_gripper))
        self.busy = True
        return True

    def poll(self, timeout_s: float = 0.0) -> RenderResult | None:
        """The finished frame, if any (waits up to ``timeout_s``)."""
        if not self.busy or not self._conn.poll(timeout_s):
            return None
        stamp_ns, render_s = self._conn.recv()
        rgb = self._conn.recv_bytes()
        self.busy = False
        return RenderResult(stamp_ns, rgb, render_s)

    @property
    def alive(self) -> bool:
        return self._proc is not None and self._proc.is_alive()

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the child (idempotent)."""
        if self._proc is None:
            return
        try:
            self._conn.send(None)
        except (OSError, BrokenPipeError):
            pass
        self._proc.join(timeout_s)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(1.0)
        self._conn.close()
        self._proc = None
