"""Frames in, body poses out: detection, fusion, the base frame and filtering of every frame.

:meth:`TagTracker.process` detects the tags of one image (:class:`~.detection.TagDetector`),
fuses each configured body (:func:`~.fusion.estimate_body`), expresses the body poses in the
base frame -- through the base reference body (``camera2base = ref2base @ inv(ref2camera)``,
smoothed when the camera is static), a fixed camera extrinsic, or not at all (the camera
frame) -- and passes each body's pose through its own
:class:`~emp_perception.filters.PoseFilter` (jitter filter and jump gate).

Poses are (7,) = (x, y, z, qx, qy, qz, qw) [m]; transforms (4, 4) named ``a2b``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core._validate import readonly
from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import invert_transform, pose_from_transform, transform_from_pose

from ..bodies import TagConfig
from ..filters import PoseFilter
from .camera import CameraModel
from .detection import TagDetection, TagDetector
from .fusion import BodyEstimate, FusionSettings, estimate_body

__all__ = ["BASE_SOURCES", "BodyResult", "FrameResult", "TagTracker"]

BASE_SOURCES = ("auto", "reference", "extrinsic", "camera")


@dataclass(frozen=True)
class BodyResult:
    """One body in one processed frame.

    Attributes
    ----------
    name, role : str
    state : str
        ``"tracked"`` (``pose`` is valid and should be published), ``"not_visible"``,
        ``"rejected"`` (fusion refused it; see ``reason``), ``"gated"`` (the pose filter
        rejected a jump) or ``"no_base"`` (pose known in the camera frame only).
    reason : str
    pose : (7,) or None
        Filtered pose in the output frame (:attr:`FrameResult.frame_id`).
    raw_pose : (7,) or None
        Unfiltered fused pose in the output frame.
    estimate : BodyEstimate
    """

    name: str
    role: str
    state: str
    reason: str = ""
    pose: NDArray[np.float64] | None = None
    raw_pose: NDArray[np.float64] | None = None
    estimate: BodyEstimate | None = None


@dataclass(frozen=True)
class FrameResult:
    """Everything :meth:`TagTracker.process` learned from one frame.

    Attributes
    ----------
    stamp : float
        Image time [s].
    frame_id : str
        Frame of the body poses: the base frame, or ``"camera"`` (the image's optical frame)
        when the base is unknown / not used.
    detections : tuple of TagDetection
    unknown_ids : tuple of int
        Detected ids that belong to no configured body.
    dropped : dict
        Detections dropped by the detector (``"duplicate"``, ``"small"``).
    bodies : dict name -> BodyResult
        Every configured body except the base reference.
    camera2base : (4, 4) or None
        Camera optical frame in the base frame used for this frame.
    base_state : str
        ``"reference"``, ``"reference (held)"``, ``"extrinsic"``, ``"camera"`` or
        ``"unknown: <why>"``.
    reference : BodyEstimate or None
        Fusion result of the base reference body.
    detect_s, fuse_s : float
        Wall time of detection and of fusion + filtering [s].
    """

    stamp: float
    frame_id: str
    detections: tuple[TagDetection, ...]
    unknown_ids: tuple[int, ...]
    dropped: dict[str, int]
    bodies: dict[str, BodyResult]
    camera2base: NDArray[np.float64] | None
    base_state: str
    reference: BodyEstimate | None
    detect_s: float
    fuse_s: float


def _default_filter() -> PoseFilter:
    return PoseFilter()


def _default_reference_filter() -> PoseFilter:
    # A static camera: heavy averaging; a bumped camera is re-acquired after 10 agreeing frames.
    return PoseFilter(
        min_cutoff_hz=0.3,
        beta_pos=0.0,
        beta_rot=0.0,
        max_jump_m=0.02,
        max_jump_rad=math.radians(3.0),
        confirm_after=10,
        reset_after_s=1e9,
    )


class TagTracker:
    """Frames in, body poses out (see the module docstring).

    Parameters
    ----------
    config : TagConfig
    base_source : {"auto", "reference", "extrinsic", "camera"}
        How poses reach the base frame. ``"auto"``: the reference body if the config has one,
        else the config's ``camera2base``, else the camera frame.
    camera2base : (4, 4), optional
        Fixed extrinsic, overriding the config's (``base_source="extrinsic"``).
    static_camera : bool
        With a reference body: the camera does not move, so ``camera2base`` is smoothed over
        frames and held while the reference is hidden.
    detector : TagDetector, optional
    fusion : FusionSettings, optional
    filter_factory : callable, optional
        Makes one :class:`PoseFilter` per body (default :class:`PoseFilter()`); pass
        ``lambda: None`` to publish unfiltered poses.
    reference_filter_factory : callable, optional
        Filter of ``camera2base`` for a static camera.
    prior_timeout_s : float
        A body's last pose serves as prior for ambiguous fits for this long [s].
    """

    def __init__(
        self,
        config: TagConfig,
        *,
        base_source: str = "auto",
        camera2base: npt.ArrayLike | None = None,
        static_camera: bool = True,
        detector: TagDetector | None = None,
        fusion: FusionSettings | None = None,
        filter_factory: Callable[[], PoseFilter | None] | None = None,
        reference_filter_factory: Callable[[], PoseFilter | None] | None = None,
        prior_timeout_s: float = 1.0,
    ) -> None:
        if not isinstance(config, TagConfig):
            raise InvalidInputError(f"config: expected a TagConfig, got {type(config).__name__}")
        if base_source not in BASE_SOURCES:
            raise InvalidInputError(
                f"base_source: expected one of {BASE_SOURCES}, got {base_source!r}"
            )
        self.config = config
        extr = config.camera2base if camera2base is None else np.asarray(camera2base, dtype=float)
        if base_source == "auto":
            base_source = (
                "reference"
                if config.base_reference is not None
                else "extrinsic"
                if extr is not None
                else "camera"
            )
        if base_source == "reference" and config.base_reference is None:
            raise InvalidInputError(
                "base_source 'reference' needs a base_reference in the tag config"
            )
        if base_source == "extrinsic":
            if extr is None:
                raise InvalidInputError(
                    "base_source 'extrinsic' needs camera2base (argument or tag config)"
                )
            extr = transform_from_pose(pose_from_transform(extr))
        self.base_source = base_source
        self.camera2base_fixed = None if extr is None else readonly(extr, float)
        self.static_camera = bool(static_camera)
        self.detector = detector or TagDetector()
        self.fusion = fusion or FusionSettings()
        self._filter_factory = filter_factory or _default_filter
        self._ref_filter_factory = reference_filter_factory or _default_reference_filter
        self.prior_timeout_s = float(prior_timeout_s)
        ref_name = config.base_reference.body if config.base_reference is not None else None
        self.reference_body = config.body(ref_name) if ref_name is not None else None
        self.tracked_bodies = tuple(b for b in config.bodies if b.name != ref_name)
        self._filters: dict[str, PoseFilter | None] = {
            b.name: self._filter_factory() for b in self.tracked_bodies
        }
        self._ref_filter = self._ref_filter_factory() if self.static_camera else None
        self._priors: dict[str, tuple[float, NDArray[np.float64]]] = {}
        self._camera2base_held: tuple[float, NDArray[np.float64]] | None = None
        self._known_ids = set(config.owner_of())

    def reset(self) -> None:
        """Forget filters, priors and the held camera pose."""
        self._filters = {b.name: self._filter_factory() for b in self.tracked_bodies}
        self._ref_filter = self._ref_filter_factory() if self.static_camera else None
        self._priors.clear()
        self._camera2base_held = None

    @property
    def frame_id(self) -> str:
        """Output frame: the config's base frame, or ``"camera"``."""
        return "camera" if self.base_source == "camera" else self.config.base_frame

    def _prior(self, name: str, stamp: float) -> NDArray[np.float64] | None:
        p = self._priors.get(name)
        if p is None or not (0.0 <= stamp - p[0] <= self.prior_timeout_s):
            return None
        return p[1]

    def _camera2base(
        self, ref: BodyEstimate | None, stamp: float
    ) -> tuple[NDArray[np.float64] | None, str]:
        if self.base_source == "camera":
            return np.eye(4), "camera"
        if self.base_source == "extrinsic":
            return self.camera2base_fixed, "extrinsic"
        ref_cfg = self.config.base_reference
        if ref is not None and ref.ok and ref_cfg is not None and ref.body2camera is not None:
            meas = ref_cfg.body2base @ invert_transform(ref.body2camera)
            if self._ref_filter is None:
                return meas, "reference"
            d = self._ref_filter.update(pose_from_transform(meas), stamp)
            if d.accepted and d.pose is not None:
                C = transform_from_pose(d.pose)
                self._camera2base_held = (stamp, C)
                return C, "reference"
            if self._camera2base_held is not None:
                return self._camera2base_held[1], f"reference (held; measurement gated: {d.reason})"
            return None, f"unknown: reference gated ({d.reason})"
        why = ref.reason if ref is not None else "no reference body"
        if self.static_camera and self._camera2base_held is not None:
            return self._camera2base_held[1], f"reference (held; {why})"
        return None, f"unknown: base reference {why}"

    def process(self, image: npt.ArrayLike, camera: CameraModel, stamp: float) -> FrameResult:
        """Detect, fuse, express in the base frame and filter one frame.

        Parameters
        ----------
        image : (h, w) uint8 grey or (h, w, 3) uint8 RGB
        camera : CameraModel
            Intrinsics of this image.
        stamp : float
            Image time [s] (increasing; drives the filters).
        """
        if not isinstance(camera, CameraModel):
            raise InvalidInputError(f"camera: expected a CameraModel, got {type(camera).__name__}")
        t0 = time.perf_counter()
        dets = self.detector.detect(image)
        t1 = time.perf_counter()
        by_id = {d.id: d for d in dets}
        unknown = tuple(d.id for d in dets if d.id not in self._known_ids)
        ref = None
        if self.reference_body is not None:
            ref = estimate_body(
                self.reference_body,
                by_id,
                camera,
                self.fusion,
                prior_body2camera=self._prior(self.reference_body.name, stamp),
            )
            if ref.ok and ref.body2camera is not None:
                self._priors[self.reference_body.name] = (stamp, ref.body2camera)
        camera2base, base_state = self._camera2base(ref, stamp)
        results: dict[str, BodyResult] = {}
        for body in self.tracked_bodies:
            est = estimate_body(
                body, by_id, camera, self.fusion, prior_body2camera=self._prior(body.name, stamp)
            )
            if not est.ok or est.body2camera is None:
                state = "not_visible" if est.reason == "not visible" else "rejected"
                results[body.name] = BodyResult(
                    body.name, body.role, state, est.reason, estimate=est
                )
                continue
            self._priors[body.name] = (stamp, est.body2camera)
            if camera2base is None:
                results[body.name] = BodyResult(
                    body.name, body.role, "no_base", base_state, estimate=est
                )
                continue
            raw = pose_from_transform(camera2base @ est.body2camera)
            filt = self._filters.get(body.name)
            if filt is None:
                results[body.name] = BodyResult(body.name, body.role, "tracked", "", raw, raw, est)
                continue
            d = filt.update(raw, stamp)
            if d.accepted and d.pose is not None:
                results[body.name] = BodyResult(
                    body.name, body.role, "tracked", d.reason, d.pose, raw, est
                )
            else:
                results[body.name] = BodyResult(
                    body.name, body.role, "gated", d.reason, None, raw, est
                )
        t2 = time.perf_counter()
        return FrameResult(
            stamp=float(stamp),
            frame_id=self.frame_id,
            detections=dets,
            unknown_ids=unknown,
            dropped=dict(self.detector.last_dropped),
            bodies=results,
            camera2base=None if camera2base is None else readonly(camera2base, float),
            base_state=base_state,
            reference=ref,
            detect_s=t1 - t0,
            fuse_s=t2 - t1,
        )
