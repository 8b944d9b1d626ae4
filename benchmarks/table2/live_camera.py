"""The live trials' camera: the scene camera rendered by the harness at 30 Hz of simulated time.

Why not the simulator node's camera: on this 2-core machine shared by several jobs one
640x480 TinyRenderer frame of the arm with its visual meshes costs 0.2-0.7 s, i.e. a
real-time factor near 0.02 at 30 Hz. Two things make it ~5-10x cheaper without changing what
the tracker has to solve:

* **a render mirror with the arm's collision meshes** (:func:`lowpoly_urdf`: the same URDF,
  each link's visual mesh replaced by its collision mesh, a few hundred triangles instead
  of ~10^5): the arm's silhouette, hence every occlusion of a tag by the arm, is that of
  the collision model the physics uses (a slightly fuller hull than the visual mesh);
* **windows**: only square windows around the tags of the task's objects (each tag's printed
  plate -- 1.5 x the tag -- plus :data:`WINDOW_MARGIN_M`, at the tag's ground-truth position;
  two windows merged where that renders no more pixels) are rendered, each with its own off-centre pinhole projection
  (same intrinsics, principal point shifted), and pasted into the full-size frame; the rest of
  the frame is flat grey. TinyRenderer's cost is per rasterised pixel (~3 ms per call, then
  ~0.7 us per pixel here), so a frame costs what its tags' pixels cost. Whatever lies in front
  of a tag (the arm, the held object) is drawn in its window, so occlusions are those of the
  full frame; the base reference cube is not needed (the tracker uses the camera's fixed
  extrinsic). Scenes without a tag config fall back to a window of radius
  :data:`ROI_RADIUS_M` around each object's frame.

The frame is the full scene camera (640x480, K of the live scene), stamped with the simulated
time of the state it shows, published as ``sensor_msgs/Image`` (rgb8) + ``CameraInfo`` on
``/camera/color/image_raw`` / ``/camera/color/camera_info`` (reliable, depth 2), as the
simulator node would.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tempfile
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

__all__ = ["ROI_RADIUS_M", "LiveCamera", "lowpoly_urdf"]

#: [m] radius of the sphere around each object's frame that its window covers.
ROI_RADIUS_M = {"book": 0.16, "rack": 0.20, "stand": 0.10, "cup": 0.10, "pot": 0.18,
                "cube_a": 0.07, "cube_b": 0.07, "box": 0.17}
BACKGROUND = 110  # grey level outside the windows
WINDOW_MARGIN_M = 0.005  # [m] around each tag's plate


def lowpoly_urdf(urdf_path: Path, out_dir: Path) -> Path:
    """A copy of ``urdf_path`` in ``out_dir`` whose visual meshes are its collision meshes
    (``meshes/visual/<x>.dae`` -> ``meshes/collision/<x>.stl``), with absolute mesh paths."""
    text = Path(urdf_path).read_text()
    root = Path(urdf_path).resolve().parent.parent  # .../panda_description

    def visual(m: re.Match) -> str:
        return re.sub(r"meshes/visual/(\w+)\.dae", r"meshes/collision/\1.stl", m.group(0))

    text = re.sub(r"<visual>.*?</visual>", visual, text, flags=re.S)
    text = re.sub(r"package://[^\"']*?/" + re.escape(root.name) + "/", str(root) + "/", text)
    out = Path(out_dir) / "lowpoly.urdf"
    out.write_text(text)
    return out


def _area(r: tuple[int, int, int, int]) -> int:
    return (r[2] - r[0]) * (r[3] - r[1])


class LiveCamera:
    """Renders the scene camera of ``scene`` from the state of ``physics`` (a FrankaSim).

    Parameters
    ----------
    scene : sim.scene.Scene with a camera (and tags)
    physics : sim.robot.FrankaSim (the simulated world; read only)
    objects : names whose windows are rendered
    windows : False renders the full frame (the reference the windows are checked against)
    """

    def __init__(self, scene, physics, objects, *, windows: bool = True) -> None:
        from sim.camera import opengl_view_matrix
        from sim.robot import FrankaSim

        if scene.camera is None:
            raise ValueError(f"scene {scene.name!r} has no camera")
        self.cam = scene.camera
        self._tmp = tempfile.TemporaryDirectory(prefix="live_camera_")
        self.mirror = FrankaSim(scene, urdf_path=lowpoly_urdf(physics.urdf_path,
                                                              Path(self._tmp.name)))
        self.physics = physics
        self.objects = tuple(objects)
        self.windows = bool(windows)
        self._view = opengl_view_matrix(np.asarray(self.cam.pose, dtype=float))
        self._tags: dict[str, list[tuple[np.ndarray, float]]] = {}
        if scene.tags is not None:
            from emp_perception.bodies import load_tag_config

            config = load_tag_config(scene.tags)
            for n in self.objects:
                if n in config.body_names:
                    self._tags[n] = [(np.asarray(t.tag2body, dtype=float)[:3, 3], float(t.size))
                                     for t in config.body(n).tags]
        self.render_s = 0.0
        self.frames = 0

    def _window_rects(self) -> list[tuple[int, int, int, int]]:
        """(u0, v0, u1, v1) pixel rectangles (end exclusive), two merged where their bounding
        rectangle is no larger than the two together."""
        from emp_core.geometry.rotations import transform_from_pose

        cam = self.cam
        base2cam = np.linalg.inv(transform_from_pose(np.asarray(cam.pose, dtype=float)))
        rects = []
        for n in self.objects:
            obj2base = transform_from_pose(self.physics.object_pose(n))
            spheres = [(obj2base[:3, 3], ROI_RADIUS_M.get(n, 0.15))]
            if n in self._tags:
                spheres = [(obj2base[:3, :3] @ c + obj2base[:3, 3],
                            0.75 * math.sqrt(2.0) * size + WINDOW_MARGIN_M)
                           for c, size in self._tags[n]]
            for centre, radius in spheres:
                p = base2cam @ np.append(centre, 1.0)
                if p[2] <= 0.05:
                    continue
                u, v = cam.fx * p[0] / p[2] + cam.cx, cam.fy * p[1] / p[2] + cam.cy
                r = cam.fx * radius / p[2]
                u0, v0 = max(0, int(u - r)), max(0, int(v - r))
                u1, v1 = min(cam.width, int(u + r) + 2), min(cam.height, int(v + r) + 2)
                if u1 - u0 >= 8 and v1 - v0 >= 8:
                    rects.append((u0, v0, u1, v1))
        merged = True
        while merged:
            merged = False
            for i in range(len(rects)):
                for j in range(i + 1, len(rects)):
                    a, b = rects[i], rects[j]
                    u = (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))
                    if _area(u) <= _area(a) + _area(b):  # merging costs no extra pixels
                        rects[i] = u
                        del rects[j]
                        merged = True
                        break
                if merged:
                    break
        return rects

    def render(self) -> NDArray[np.uint8]:
        """(height, width, 3) uint8 frame of the current physics state."""
        import time

        import pybullet as pb

        from sim.camera import opengl_projection_matrix

        t0 = time.perf_counter()
        ph, m = self.physics, self.mirror
        m.set_visual_state(ph.dof_positions(), ph.object_poses(), None)
        for att in m.tag_attachments.values():
            att.sync()
        cam = self.cam
        if not self.windows:
            img = m.render_camera()
        else:
            img = np.full((cam.height, cam.width, 3), BACKGROUND, dtype=np.uint8)
            for u0, v0, u1, v1 in self._window_rects():
                sub = dataclasses.replace(cam, width=u1 - u0, height=v1 - v0,
                                          cx=cam.cx - u0, cy=cam.cy - v0)
                _, _, rgba, _, _ = pb.getCameraImage(
                    u1 - u0, v1 - v0, self._view, opengl_projection_matrix(sub),
                    renderer=pb.ER_TINY_RENDERER, flags=pb.ER_NO_SEGMENTATION_MASK,
                    physicsClientId=m.client)
                img[v0:v1, u0:u1] = np.asarray(rgba, dtype=np.uint8).reshape(
                    v1 - v0, u1 - u0, 4)[:, :, :3]
        self.render_s += time.perf_counter() - t0
        self.frames += 1
        return img

    def close(self) -> None:
        self.mirror.close()
        self._tmp.cleanup()
