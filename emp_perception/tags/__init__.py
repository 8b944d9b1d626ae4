"""AprilTag 36h11 tracking: detection, per-tag pose, rigid multi-tag fusion, base frame, filtering.

Pipeline of one camera frame (:meth:`TagTracker.process`), one module per stage:

1. :mod:`~.detection` -- :class:`TagDetector` finds tag36h11 tags with OpenCV's
   ``cv2.aruco.ArucoDetector``, corners in OpenCV's pixel convention (pixel centres at
   integers), edge-refined by :mod:`~.edges` (:func:`refine_corners_edges`).
2. :mod:`~.pnp` -- :func:`tag_pose_candidates` solves each tag's pose with
   ``solvePnP(SOLVEPNP_IPPE_SQUARE)``, keeping both IPPE solutions (a planar square is
   ambiguous when seen small or face-on).
3. :mod:`~.fusion` -- :func:`estimate_body` fuses the visible tags of one rigid
   :class:`~emp_perception.bodies.TagBody` by a joint PnP over all corners of the tags that
   agree, drops outlier tags, and rejects inconsistent, ambiguous or too uncertain poses with a
   reason.
4. :mod:`~.tracker` -- :class:`TagTracker` expresses body poses in the base frame (through the
   base reference body, a fixed camera extrinsic, or not at all), then each body's pose passes
   its own :class:`~emp_perception.filters.PoseFilter` (jitter filter and jump gate).

:mod:`~.camera` holds the pinhole :class:`CameraModel` all stages project with.

Frames: ``camera`` is the OpenCV optical frame of the image (z forward, x right, y down).
Transforms are (4, 4) named ``a2b``; poses (7,) = (x, y, z, qx, qy, qz, qw); pixels (u, v).
"""

from .camera import CameraModel
from .detection import APRILTAG_CORNER_OFFSET_PX, TagDetection, TagDetector
from .edges import EdgeRefinement, refine_corners_edges
from .fusion import BodyEstimate, FusionSettings, estimate_body, project_body_corners
from .pnp import tag_pose_candidates
from .tracker import BASE_SOURCES, BodyResult, FrameResult, TagTracker

__all__ = [
    "CameraModel",
    "TagDetection",
    "TagDetector",
    "FusionSettings",
    "BodyEstimate",
    "BodyResult",
    "FrameResult",
    "TagTracker",
    "tag_pose_candidates",
    "estimate_body",
    "project_body_corners",
    "refine_corners_edges",
    "EdgeRefinement",
    "BASE_SOURCES",
    "APRILTAG_CORNER_OFFSET_PX",
]
