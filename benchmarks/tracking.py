"""AprilTag tracking benchmark on images rendered in PyBullet (no ROS).

Run: ``python -m benchmarks.tracking [--poses 100] [--seed 0] [--supersample 2]``; prints
tables and writes ``benchmarks/results/tracking.json`` (``--out`` to change).

What it measures
----------------
* **Accuracy** (camera frame): each trial puts one tagged object of ``config/tags.yaml``
  (book, rack; and separately the demonstration gripper's cube) upright on the table at a
  random position and yaw, and a 640x480 camera (fx = fy = 615 px, a RealSense-like colour
  camera) 0.5-1.0 m away at a random azimuth and 15-55 deg elevation, aimed near it.
  Error = fused body pose vs ground truth, position [mm] and rotation angle [deg]. Trials
  in which the tracker publishes no pose (no tag visible, only oblique or too-small tags,
  ambiguous) are counted, not scored: a pose it does publish must be right.
* **Base frame** through the reference tag cube (the "pseudo-robot base") seen from the
  fixed camera of ``config/scenes/book_placing.yaml``, objects at random table poses.
* **Rate**: wall time of detection (+ fusion) per 640x480 frame of the full scene, and
  PyBullet's rendering time, reported separately.
* **Bad input**: blurred / dark / noisy versions of the accuracy images: fraction with a
  pose and the error of the poses published.

The scene helper :class:`TagScene` is reused by ``tests/test_tags.py``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from emp_core.geometry.rotations import (
    invert_transform,
    matrix_from_quaternion,
    quaternion_from_matrix,
    transform_from_pose,
)
from emp_perception.bodies import TagConfig, load_tag_config
from emp_perception.tags import CameraModel, TagDetector, TagTracker, estimate_body

__all__ = [
    "BOX_SHAPES",
    "TagScene",
    "default_camera",
    "look_at",
    "random_view",
    "pose_error",
    "accuracy_trials",
    "main",
]

# Box stand-ins for the bodies of config/tags.yaml: (full size (3,) [m], body frame in the box-centre frame).
BOX_SHAPES: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "book": ((0.16, 0.03, 0.22), (0.0, 0.0, 0.0)),
    "rack": ((0.20, 0.20, 0.19), (0.0, 0.0, -0.095)),  # rack frame: bottom of its base plate
    "demo_gripper": ((0.06, 0.06, 0.06), (0.0, 0.0, 0.0)),
    "base_ref": ((0.10, 0.10, 0.10), (0.0, 0.0, 0.0)),
}
_COLORS = {
    "book": (0.15, 0.30, 0.75, 1.0),
    "rack": (0.45, 0.30, 0.18, 1.0),
    "demo_gripper": (0.3, 0.3, 0.3, 1.0),
    "base_ref": (0.6, 0.6, 0.6, 1.0),
}


def default_camera(width: int = 640, height: int = 480, f: float = 615.0) -> CameraModel:
    """RealSense-like colour camera: square pixels, centred principal point."""
    return CameraModel(
        K=np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]]),
        width=width,
        height=height,
    )


def look_at(
    position: NDArray[np.float64],
    target: NDArray[np.float64],
    up: tuple[float, float, float] = (0.0, 0.0, 1.0),
) -> NDArray[np.float64]:
    """(4, 4) optical frame (z forward, x right, y down) at ``position`` looking at ``target``."""
    z = np.asarray(target, float) - np.asarray(position, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = position
    return T


def random_view(
    rng: np.random.Generator,
    target: NDArray[np.float64],
    *,
    distance=(0.5, 1.0),
    elevation_deg=(15.0, 55.0),
    aim_std_m: float = 0.04,
) -> tuple[NDArray[np.float64], float]:
    """A camera pose (4, 4) at a random distance/azimuth/elevation from ``target``; and the distance [m]."""
    d = rng.uniform(*distance)
    az = rng.uniform(-math.pi, math.pi)
    el = math.radians(rng.uniform(*elevation_deg))
    pos = np.asarray(target, float) + d * np.array(
        [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
    )
    return look_at(pos, np.asarray(target, float) + rng.normal(0.0, aim_std_m, 3)), d


def pose_error(est2cam: NDArray[np.float64], gt2cam: NDArray[np.float64]) -> tuple[float, float]:
    """(position error [m], rotation error [rad]) between two (4, 4) poses."""
    E = invert_transform(gt2cam) @ est2cam
    ang = math.acos(float(np.clip(0.5 * (np.trace(E[:3, :3]) - 1.0), -1.0, 1.0)))
    return float(np.linalg.norm(est2cam[:3, 3] - gt2cam[:3, 3])), ang


@dataclass
class TagScene:
    """A PyBullet DIRECT client with the tag bodies of a config as tagged boxes (no robot).

    ``set_pose(name, body2world)`` moves a body (its *tag-body* frame), ``render`` renders,
    ``body2world(name)`` is the ground truth. A body not in ``bodies`` is not created.
    """

    config: TagConfig
    bodies: tuple[str, ...] = ("book", "rack", "demo_gripper", "base_ref")
    table: bool = True
    client: int = field(default=-1, init=False)
    _ids: dict[str, int] = field(default_factory=dict, init=False)
    _center2body: dict[str, NDArray[np.float64]] = field(default_factory=dict, init=False)
    _attachments: list = field(default_factory=list, init=False)

    def __post_init__(self) -> None:
        import pybullet as pb

        from sim.tags import add_tagged_box

        self.client = pb.connect(pb.DIRECT)
        if self.table:
            vis = pb.createVisualShape(
                pb.GEOM_BOX,
                halfExtents=[0.8, 0.8, 0.02],
                rgbaColor=[0.55, 0.42, 0.3, 1],
                physicsClientId=self.client,
            )
            pb.createMultiBody(
                0.0, -1, vis, basePosition=[0.35, 0.0, -0.02], physicsClientId=self.client
            )
        for name in self.bodies:
            size, offset = BOX_SHAPES[name]
            body2center = np.eye(4)
            body2center[:3, 3] = offset
            far = np.eye(4)
            far[:3, 3] = [0.0, 0.0, -10.0]  # parked out of view until placed
            bid, att = add_tagged_box(
                self.client,
                self.config.body(name),
                [0.5 * s for s in size],
                far,
                rgba=_COLORS[name],
                collision=False,
                body2parent=body2center,
            )
            self._ids[name] = bid
            self._center2body[name] = invert_transform(body2center)
            self._attachments.append(att)

    def set_pose(self, name: str, body2world: NDArray[np.float64]) -> None:
        import pybullet as pb

        C = np.asarray(body2world, float) @ self._center2body[name]
        pb.resetBasePositionAndOrientation(
            self._ids[name],
            C[:3, 3].tolist(),
            quaternion_from_matrix(C[:3, :3]).tolist(),
            physicsClientId=self.client,
        )

    def hide(self, name: str) -> None:
        far = np.eye(4)
        far[:3, 3] = [0.0, 0.0, -10.0]
        self.set_pose(name, far)

    def body2world(self, name: str) -> NDArray[np.float64]:
        import pybullet as pb

        pos, orn = pb.getBasePositionAndOrientation(self._ids[name], physicsClientId=self.client)
        C = np.eye(4)
        C[:3, :3] = matrix_from_quaternion(np.asarray(orn))
        C[:3, 3] = pos
        return C @ invert_transform(self._center2body[name])

    def render(
        self, camera: CameraModel, camera2world: NDArray[np.float64], supersample: int = 2
    ) -> NDArray[np.uint8]:
        from sim.tags import render_camera

        return render_camera(
            self.client,
            width=camera.width,
            height=camera.height,
            K=camera.K,
            camera2world=camera2world,
            attachments=self._attachments,
            supersample=supersample,
        )

    def close(self) -> None:
        import pybullet as pb

        if self.client >= 0:
            pb.disconnect(physicsClientId=self.client)
            self.client = -1


def _table_pose(rng: np.random.Generator, name: str) -> NDArray[np.float64]:
    size, offset = BOX_SHAPES[name]
    yaw = rng.uniform(-math.pi, math.pi)
    T = np.eye(4)
    T[:3, :3] = np.array(
        [[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0, 0, 1]]
    )
    T[:3, 3] = [rng.uniform(0.3, 0.6), rng.uniform(-0.3, 0.3), 0.5 * size[2] + offset[2]]
    return T


def accuracy_trials(
    scene: TagScene,
    name: str,
    n: int,
    seed: int,
    *,
    supersample: int = 2,
    detector: TagDetector | None = None,
    degrade: dict | None = None,
) -> list[dict]:
    """``n`` random trials for one body (others hidden); one dict per trial.

    Keys: ``ok``, ``reason``, ``distance_m``, ``pos_err_m``, ``rot_err_rad``, ``n_tags``,
    ``render_s``, ``detect_s``, ``fuse_s``, ``position_std_m``.
    """
    from sim.tags import degrade_image

    rng = np.random.default_rng(seed)
    camera = default_camera()
    det = detector or TagDetector()
    for other in scene.bodies:
        scene.hide(other)
    body = scene.config.body(name)
    out = []
    for _ in range(n):
        body2world = _table_pose(rng, name)
        scene.set_pose(name, body2world)
        C, dist = random_view(rng, body2world[:3, 3] + [0.0, 0.0, 0.05 if name == "rack" else 0.0])
        t0 = time.perf_counter()
        img = scene.render(camera, C, supersample=supersample)
        t1 = time.perf_counter()
        if degrade:
            img = degrade_image(img, rng=rng, **degrade)
        dets = det.detect(img)
        t2 = time.perf_counter()
        est = estimate_body(body, dets, camera)
        t3 = time.perf_counter()
        row = {
            "ok": est.ok,
            "reason": est.reason,
            "distance_m": dist,
            "n_tags": len(est.tag_ids),
            "render_s": t1 - t0,
            "detect_s": t2 - t1,
            "fuse_s": t3 - t2,
            "position_std_m": est.position_std_m,
        }
        if est.ok and est.body2camera is not None:
            pe, re = pose_error(est.body2camera, invert_transform(C) @ scene.body2world(name))
            row.update(pos_err_m=pe, rot_err_rad=re)
        out.append(row)
    return out


def _summary(rows: list[dict]) -> dict:
    ok = [r for r in rows if r["ok"]]
    s: dict = {"trials": len(rows), "with_pose": len(ok)}
    if ok:
        pe = np.array([r["pos_err_m"] for r in ok]) * 1e3
        re = np.degrees([r["rot_err_rad"] for r in ok])
        s.update(
            pos_mean_mm=float(pe.mean()),
            pos_max_mm=float(pe.max()),
            rot_mean_deg=float(np.mean(re)),
            rot_max_deg=float(np.max(re)),
        )
    reasons: dict[str, int] = {}
    for r in rows:
        if not r["ok"]:
            key = r["reason"].split(":")[0].split("(")[0].strip()
            reasons[key] = reasons.get(key, 0) + 1
    s["no_pose_reasons"] = reasons
    return s


def base_frame_trials(config: TagConfig, n: int, seed: int, *, supersample: int = 2) -> dict:
    """Objects at random table poses seen by the fixed book_placing camera; errors in the base frame."""
    if config.base_reference is None:
        return {}
    scene = TagScene(config, bodies=("book", "rack", "base_ref"))
    try:
        camera = default_camera()
        C = look_at(np.array([1.25, 0.0, 0.65]), np.array([0.45, 0.0, 0.10]))
        scene.set_pose("base_ref", config.base_reference.body2base)
        rng = np.random.default_rng(seed)
        tracker = TagTracker(config, filter_factory=lambda: None)
        errs: dict[str, list[tuple[float, float]]] = {"book": [], "rack": []}
        missing = {"book": 0, "rack": 0}
        for k in range(n):
            book, rack = _table_pose(rng, "book"), _table_pose(rng, "rack")
            book[1, 3], rack[1, 3] = (
                abs(book[1, 3]) + 0.05,
                -abs(rack[1, 3]) - 0.05,
            )  # keep them apart
            scene.set_pose("book", book)
            scene.set_pose("rack", rack)
            res = tracker.process(
                scene.render(camera, C, supersample=supersample), camera, stamp=0.1 * (k + 1)
            )
            for name in errs:
                r = res.bodies[name]
                if r.state == "tracked" and r.pose is not None:
                    errs[name].append(
                        pose_error(transform_from_pose(r.pose), scene.body2world(name))
                    )
                else:
                    missing[name] += 1
        out = {}
        for name, e in errs.items():
            a = np.array(e) if e else np.zeros((0, 2))
            out[name] = {
                "trials": n,
                "with_pose": len(e),
                "pos_mean_mm": float(a[:, 0].mean() * 1e3) if len(a) else None,
                "pos_max_mm": float(a[:, 0].max() * 1e3) if len(a) else None,
                "rot_mean_deg": float(np.degrees(a[:, 1]).mean()) if len(a) else None,
                "rot_max_deg": float(np.degrees(a[:, 1]).max()) if len(a) else None,
            }
        ref_err = None
        if res.camera2base is not None:
            pe, re = pose_error(res.camera2base, C)
            ref_err = {"pos_mm": pe * 1e3, "rot_deg": math.degrees(re)}
        out["camera2base_error"] = ref_err
        return out
    finally:
        scene.close()


def rate_trials(config: TagConfig, n: int, seed: int) -> dict:
    """Detection (+ fusion) wall time per 640x480 frame of the full scene; rendering separately."""
    scene = TagScene(config)
    try:
        camera = default_camera()
        rng = np.random.default_rng(seed)
        scene.set_pose(
            "base_ref",
            config.base_reference.body2base if config.base_reference is not None else np.eye(4),
        )
        tracker = TagTracker(config)
        det_only = TagDetector()
        C = look_at(np.array([1.25, 0.0, 0.65]), np.array([0.45, 0.0, 0.10]))
        frames = []
        r1, r2 = [], []
        for _ in range(n):
            for name in ("book", "rack", "demo_gripper"):
                T = _table_pose(rng, name)
                if name == "demo_gripper":
                    T[2, 3] = rng.uniform(0.1, 0.3)
                scene.set_pose(name, T)
            t0 = time.perf_counter()
            scene.render(camera, C, supersample=1)
            t1 = time.perf_counter()
            img = scene.render(camera, C, supersample=2)
            t2 = time.perf_counter()
            r1.append(t1 - t0)
            r2.append(t2 - t1)
            frames.append(img)
        td, tt, cd, ct = [], [], [], []
        load = os.getloadavg()[0]
        for rep in range(3):
            for k, img in enumerate(frames):
                t0, c0 = time.perf_counter(), time.process_time()
                det_only.detect(img)
                t1, c1 = time.perf_counter(), time.process_time()
                tracker.process(img, camera, stamp=0.033 * (k + 1) + 100.0 * rep)
                t2, c2 = time.perf_counter(), time.process_time()
                td.append(t1 - t0)
                tt.append(t2 - t1)
                cd.append(c1 - c0)
                ct.append(c2 - c1)
        return {
            "frames": 3 * n,
            "detect_ms_mean": 1e3 * float(np.mean(td)),
            "detect_ms_max": 1e3 * float(np.max(td)),
            "detect_hz": 1.0 / float(np.mean(td)),
            "tracker_ms_mean": 1e3 * float(np.mean(tt)),
            "tracker_ms_max": 1e3 * float(np.max(tt)),
            "tracker_hz": 1.0 / float(np.mean(tt)),
            "detect_cpu_ms_mean": 1e3 * float(np.mean(cd)),
            "tracker_cpu_ms_mean": 1e3 * float(np.mean(ct)),
            "load_average_1min": load,
            "cpu_count": os.cpu_count(),
            "render_ms_ss1": 1e3 * float(np.mean(r1)),
            "render_ms_ss2": 1e3 * float(np.mean(r2)),
            "note": "scene of tagged boxes + table (no robot); the sim's robot adds rendering time. "
            "Wall times include waiting for the CPU when the machine is loaded; cpu_ms is "
            "this process's CPU time (all threads).",
        }
    finally:
        scene.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--poses", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--supersample", type=int, default=2)
    ap.add_argument("--config", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/tracking.json"))
    ap.add_argument(
        "--parts",
        default="accuracy,bad,base,rate",
        help="comma-separated subset of accuracy, bad, base, rate",
    )
    args = ap.parse_args(argv)
    parts = set(args.parts.split(","))
    from emp_perception.bodies import default_tag_config_path

    config = load_tag_config(args.config or default_tag_config_path())
    results: dict = {
        "poses": args.poses,
        "seed": args.seed,
        "supersample": args.supersample,
        "camera": "640x480, fx = fy = 615 px",
        "distance_m": [0.5, 1.0],
    }
    scene = TagScene(config, bodies=("book", "rack", "demo_gripper"))
    try:
        if "accuracy" in parts:
            acc = {}
            for name in ("book", "rack", "demo_gripper"):
                for ss in sorted({args.supersample, 1}):
                    rows = accuracy_trials(scene, name, args.poses, args.seed, supersample=ss)
                    acc[f"{name} (supersample {ss})"] = _summary(rows)
            results["accuracy_camera_frame"] = acc
        if "bad" in parts:
            bad = {}
            for label, deg in (
                ("motion blur 6 px", {"blur_px": 6.0, "blur_angle_deg": 30.0}),
                ("motion blur 12 px", {"blur_px": 12.0, "blur_angle_deg": 30.0}),
                ("dark (gain 0.15) + noise 3", {"gain": 0.15, "noise_std": 3.0}),
                ("dark (gain 0.08) + noise 4", {"gain": 0.08, "noise_std": 4.0}),
            ):
                rows = []
                for name in ("book", "rack"):
                    rows += accuracy_trials(
                        scene,
                        name,
                        max(10, args.poses // 4),
                        args.seed + 1,
                        supersample=args.supersample,
                        degrade=deg,
                    )
                bad[label] = _summary(rows)
            results["bad_input"] = bad
    finally:
        scene.close()
    if "base" in parts:
        results["base_frame_via_reference"] = base_frame_trials(
            config, max(10, args.poses // 4), args.seed, supersample=args.supersample
        )
    if "rate" in parts:
        results["rate"] = rate_trials(config, 30, args.seed)

    print(f"Accuracy, camera frame, {args.poses} random poses at 0.5-1.0 m (640x480, f = 615 px)")
    print(
        f"{'body':34s} {'posed':>7s} {'mean mm':>8s} {'max mm':>8s} {'mean deg':>9s} {'max deg':>8s}  no pose"
    )
    for k, v in {
        **results.get("accuracy_camera_frame", {}),
        **results.get("bad_input", {}),
    }.items():
        if "pos_mean_mm" in v:
            print(
                f"{k:34s} {v['with_pose']:3d}/{v['trials']:<3d} {v['pos_mean_mm']:8.2f} {v['pos_max_mm']:8.2f} "
                f"{v['rot_mean_deg']:9.2f} {v['rot_max_deg']:8.2f}  {v['no_pose_reasons']}"
            )
        else:
            print(
                f"{k:34s} {v['with_pose']:3d}/{v['trials']:<3d} {'-':>8s} {'-':>8s} {'-':>9s} {'-':>8s}  "
                f"{v['no_pose_reasons']}"
            )
    if "base_frame_via_reference" in results:
        print(
            "Base frame via the reference cube (book_placing camera):",
            json.dumps(results["base_frame_via_reference"]),
        )
    if "rate" in results:
        r = results["rate"]
        print(
            f"Rate (load average {r['load_average_1min']:.1f} on {r['cpu_count']} cores): detection "
            f"{r['detect_ms_mean']:.1f} ms wall / {r['detect_cpu_ms_mean']:.1f} ms CPU ({r['detect_hz']:.0f} Hz); "
            f"full tracker {r['tracker_ms_mean']:.1f} ms wall / {r['tracker_cpu_ms_mean']:.1f} ms CPU "
            f"({r['tracker_hz']:.0f} Hz, max {r['tracker_ms_max']:.1f} ms); rendering {r['render_ms_ss1']:.0f} ms "
            f"(supersample 1), {r['render_ms_ss2']:.0f} ms (supersample 2)"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
