"""AprilTag 36h11 detection: tag ids and corner pixels of one image.

:class:`TagDetector` finds tag36h11 tags with OpenCV's ``cv2.aruco.ArucoDetector`` (corner
refinement ``CORNER_REFINE_APRILTAG`` by default). OpenCV's AprilTag refinement reports corners
with pixel centres at half-integers (the AprilTag library's convention); the detector
subtracts :data:`APRILTAG_CORNER_OFFSET_PX` so corners follow OpenCV's convention (pixel
centres at integers), the one of the camera matrix. Tags seen twice in a frame and tags whose
shortest side is below ``min_side_px`` are dropped (and counted); the corners of the others
are edge-refined (:func:`~emp_perception.tags.edges.refine_corners_edges`) where that works.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core._validate import readonly
from emp_core.exceptions import InvalidInputError

from .edges import refine_corners_edges

__all__ = ["APRILTAG_CORNER_OFFSET_PX", "TagDetection", "TagDetector"]

# OpenCV's AprilTag corner refinement puts pixel centres at (0.5, 0.5) (tests/test_tags.py checks
# it on synthetic tags placed at integer pixels).
APRILTAG_CORNER_OFFSET_PX = 0.5

_REFINEMENTS = ("apriltag", "subpix", "contour", "none")


@dataclass(frozen=True)
class TagDetection:
    """One detected tag.

    Attributes
    ----------
    id : int
    corners : (4, 2)
        Pixels (u, v) of the corners, order top-left, top-right, bottom-right, bottom-left of
        the upright tag (matching :attr:`~emp_perception.bodies.TagSpec.corners_tag`),
        OpenCV pixel convention.
    edge_width_px, edge_rms_px : float
        Image quality measured by the edge refinement (see :class:`~.edges.EdgeRefinement`); nan
        when the corners were not edge-refined.
    """

    id: int
    corners: NDArray[np.float64]
    edge_width_px: float = float("nan")
    edge_rms_px: float = float("nan")

    def __post_init__(self) -> None:
        c = np.array(self.corners, dtype=float)
        if c.shape != (4, 2) or not np.all(np.isfinite(c)):
            raise InvalidInputError(f"corners: expected finite (4, 2) pixels, got shape {c.shape}")
        object.__setattr__(self, "corners", readonly(c, float))
        object.__setattr__(self, "id", int(self.id))

    @property
    def min_side_px(self) -> float:
        """Shortest side of the corner quadrilateral [px]."""
        return float(
            np.min(np.linalg.norm(self.corners - np.roll(self.corners, -1, axis=0), axis=1))
        )


def _gray(image: npt.ArrayLike) -> NDArray[np.uint8]:
    import cv2

    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise InvalidInputError(f"image: expected dtype uint8, got {img.dtype}")
    if img.ndim == 2:
        return img
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_RGBA2GRAY)
    if img.ndim == 3 and img.shape[2] == 1:
        return img[:, :, 0]
    raise InvalidInputError(f"image: expected (h, w) grey or (h, w, 3) RGB, got shape {img.shape}")


class TagDetector:
    """tag36h11 detector (``cv2.aruco.ArucoDetector``).

    Parameters
    ----------
    refinement : {"apriltag", "subpix", "contour", "none"}
        Corner refinement. ``"apriltag"`` (default) was the most accurate on rendered and
        real-looking tags; its half-pixel convention offset is removed.
    min_side_px : float
        Detections whose shortest side is below this [px] are dropped (too small for a pose).
    error_correction_rate : float
        Fraction of the family's correctable bits the decoder may correct (OpenCV's
        ``errorCorrectionRate``); lower values reject more mis-reads.
    edge_refinement : bool
        Refine the detector's corners with :func:`refine_corners_edges` (sub-pixel edge
        fits; helps on smooth, camera-like images, keeps the detector's corners where it fails).
    """

    def __init__(
        self,
        *,
        refinement: str = "apriltag",
        min_side_px: float = 8.0,
        error_correction_rate: float = 0.6,
        edge_refinement: bool = True,
    ) -> None:
        import cv2

        if refinement not in _REFINEMENTS:
            raise InvalidInputError(
                f"refinement: expected one of {_REFINEMENTS}, got {refinement!r}"
            )
        if not (math.isfinite(min_side_px) and min_side_px >= 0):
            raise InvalidInputError(
                f"min_side_px: expected a non-negative number, got {min_side_px!r}"
            )
        if not 0.0 <= error_correction_rate <= 1.0:
            raise InvalidInputError(
                f"error_correction_rate: expected a number in [0, 1], got {error_correction_rate!r}"
            )
        self.refinement = refinement
        self.min_side_px = float(min_side_px)
        self.edge_refinement = bool(edge_refinement)
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = {
            "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
            "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
            "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
            "none": cv2.aruco.CORNER_REFINE_NONE,
        }[refinement]
        params.errorCorrectionRate = float(error_correction_rate)
        dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
        self._detector = cv2.aruco.ArucoDetector(dictionary, params)
        self._offset = APRILTAG_CORNER_OFFSET_PX if refinement == "apriltag" else 0.0
        self.last_dropped: dict[str, int] = {}
        self.last_edge_refined = 0

    def detect(self, image: npt.ArrayLike) -> tuple[TagDetection, ...]:
        """Detect tags in a uint8 image, (h, w) grey or (h, w, 3) RGB; sorted by id.

        ``last_dropped`` then counts detections dropped in this image (``"duplicate"``,
        ``"small"``) and ``last_edge_refined`` the detections whose corners were edge-refined.
        """
        gray = _gray(image)
        corners, ids, _ = self._detector.detectMarkers(gray)
        self.last_dropped = {"duplicate": 0, "small": 0}
        self.last_edge_refined = 0
        if ids is None or len(ids) == 0:
            return ()
        flat = [int(i) for i in np.asarray(ids).ravel()]
        out = []
        gray_f: NDArray[np.float32] | None = None
        for k, tag_id in enumerate(flat):
            if flat.count(tag_id) > 1:
                self.last_dropped["duplicate"] += 1
                continue
            det = TagDetection(
                tag_id, np.asarray(corners[k], dtype=float).reshape(4, 2) - self._offset
            )
            if det.min_side_px < self.min_side_px:
                self.last_dropped["small"] += 1
                continue
            if self.edge_refinement:
                if gray_f is None:
                    gray_f = gray.astype(np.float32)
                refined = refine_corners_edges(gray_f, det.corners)
                if refined is not None:
                    det = TagDetection(
                        tag_id, refined.corners, refined.edge_width_px, refined.line_rms_px
                    )
                    self.last_edge_refined += 1
            out.append(det)
        return tuple(sorted(out, key=lambda d: d.id))
