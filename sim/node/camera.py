"""The simulator node's camera stream (ROS-free): which frames go out, and who renders them.

Frames come at the camera rate of simulated time (:class:`~sim.node.timing.FrameSchedule`)
and are stamped with the simulated time of the snapshot they show. Rendering (TinyRenderer,
tens of ms per frame) runs by default in a child process (:class:`sim.render_worker.RenderWorker`)
so the physics loop is not blocked; a frame due while the previous one is still rendering is
skipped (counted). Inline rendering is deterministic but stalls the loop for the render time.
"""

from __future__ import annotations

import time

from ..scene_model import Scene
from .status import NodeCounters
from .timing import FrameSchedule

__all__ = ["CameraStream"]


class CameraStream:
    """The frames of the scene camera: (stamp [ns], RGB bytes) to publish.

    Parameters
    ----------
    sim : FrankaSim
        The simulator (its camera, state and time).
    scene : Scene
        Its scene (the worker builds its own copy of it).
    rate_hz : float
        Frame rate [Hz] of simulated time (at most one frame per physics step).
    worker : bool
        Render in a child process (True) or inline.
    counters : NodeCounters
        Where frames, skipped frames and render time are counted.
    """

    def __init__(
        self, sim, scene: Scene, rate_hz: float, worker: bool, counters: NodeCounters
    ) -> None:
        self._sim = sim
        self._counts = counters
        self._schedule = FrameSchedule(max(sim.step_ns, int(round(1e9 / rate_hz))))
        self._worker = None
        if worker:
            from ..render_worker import RenderWorker

            self._worker = RenderWorker(scene, sim.urdf_path)
        self.timing = f"{rate_hz:g} Hz sim time, {'worker process' if self._worker else 'inline'}"

    def poll(self) -> tuple[int, bytes] | None:
        """A frame the worker finished, if any."""
        if self._worker is None:
            return None
        res = self._worker.poll()
        if res is None:
            return None
        self._counts.render_time_s += res.render_s
        self._counts.camera_frames += 1
        return res.stamp_ns, res.rgb

    def tick(self) -> list[tuple[int, bytes]]:
        """After physics steps: the frames to publish now (a finished one, an inline one)."""
        sim = self._sim
        t_ns = sim.time_ns
        frames = []
        if self._worker is not None and (done := self.poll()) is not None:
            frames.append(done)
        if not self._schedule.due(t_ns):
            return frames
        if self._worker is not None:
            if not self._worker.request(
                t_ns, sim.dof_positions(), sim.object_poses(), sim.demo_gripper_state()
            ):
                self._counts.camera_frames_skipped += 1
        else:
            t0 = time.perf_counter()
            rgb = sim.render_camera()
            self._counts.render_time_s += time.perf_counter() - t0
            self._counts.camera_frames += 1
            frames.append((t_ns, rgb.tobytes()))
        return frames

    def close(self) -> None:
        """Stop the worker (idempotent)."""
        if self._worker is not None:
            self._worker.close()
            self._worker = None
