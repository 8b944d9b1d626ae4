"""AprilTag 36h11 tracking: detection, per-tag pose, rigid multi-tag fusion, base frame, filtering.

Pipeline of one camera frame (:meth:`TagTracker.process`):

1. :class:`TagDetector` finds tag36h11 tags with OpenCV's ``cv2.aruco.ArucoDetector``
   (corner refinement ``CORNER_REFINE_APRILTAG``). OpenCV's AprilTag refinement reports
   corners with pixel centres at half-integers (the AprilTag library's convention); the
   detector subtracts 0.5 px so corners follow OpenCV's convention (pixel centres at
   integers), the one of the camera matrix. Tags seen twice in a frame and tags whose
   shortest side is below ``min_side_px`` are dropped (and counted).
2. :func:`tag_pose_candidates` solves each tag's pose with ``solvePnP(SOLVEPNP_IPPE_SQUARE)``,
   keeping both IPPE solutions (a planar square is ambiguous when seen small or face-on).
3. :func:`estimate_body` fuses the visible tags of one rigid :class:`~emp_perception.bodies.TagBody`:
   every candidate pose (each tag x each IPPE solution, mapped to the body frame through
   ``tag2body``) seeds a joint Levenberg-Marquardt PnP over *all* corners of the tags that
   agree with it; tags whose corners still reproject worse than ``max_tag_rms_px`` are
   outliers (a wrong size or offset in the configuration, a mis-read id) and are dropped.
   The consensus with the most tags (then the lowest residual) wins. With two or more tags
   visible, a pose is only returned when a strict majority of them agree; a body whose
   residual exceeds ``max_body_rms_px``, or whose best pose has a rival (another rotation
   more than ``ambiguity_rad`` away fitting almost as well) that no prior pose resolves,
   is rejected with a reason.
4. :class:`TagTracker` expresses body poses in the base frame, through the base reference
   body (``camera2base = ref2base @ inv(ref2camera)``, smoothed when the camera is static)
   or a fixed camera extrinsic, or leaves them in the camera frame; then each body's pose
   passes its own :class:`~emp_perception.filters.PoseFilter` (jitter filter and jump gate).

Frames: ``camera`` is the OpenCV optical frame of the image (z forward, x right, y down).
Transforms are (4, 4) named ``a2b``; poses (7,) = (x, y, z, qx, qy, qz, qw); pixels (u, v).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import invert_transform, pose_from_transform, transform_from_pose

from .bodies import TagBody, TagConfig
from .filters import PoseFilter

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

BASE_SOURCES = ("auto", "reference", "extrinsic", "camera")
# OpenCV's AprilTag corner refinement puts pixel centres at (0.5, 0.5); measured on synthetic
# tags placed at integer pixels (tests/test_tags.py checks it).
APRILTAG_CORNER_OFFSET_PX = 0.5

_REFINEMENTS = ("apriltag", "subpix", "contour", "none")


def _readonly(a: npt.ArrayLike) -> NDArray[np.float64]:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class CameraModel:
    """Pinhole camera with OpenCV distortion.

    Attributes
    ----------
    K : (3, 3)
        Intrinsic matrix [px]: ``u = fx X / Z + cx``, pixel centres at integer coordinates.
    dist : (n,)
        OpenCV distortion coefficients (k1, k2, p1, p2[, k3, ...]); n in {0, 4, 5, 8, 12, 14}.
    width, height : int
        Image size [px].
    """

    K: NDArray[np.float64]
    dist: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    width: int = 640
    height: int = 480

    def __post_init__(self) -> None:
        K = np.array(self.K, dtype=float)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise InvalidInputError(f"K: expected a finite (3, 3) matrix, got shape {K.shape}")
        if (
            K[0, 0] <= 0
            or K[1, 1] <= 0
            or abs(K[2, 2] - 1.0) > 1e-9
            or np.any(K[[1, 2, 2], [0, 0, 1]] != 0)
        ):
            raise InvalidInputError(
                f"K: expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0, got {K.tolist()}"
            )
        d = np.array(self.dist, dtype=float).ravel()
        if d.size not in (0, 4, 5, 8, 12, 14) or not np.all(np.isfinite(d)):
            raise InvalidInputError(
                f"dist: expected 0, 4, 5, 8, 12 or 14 finite coefficients, got {d.size}"
            )
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
                raise InvalidInputError(f"{name}: expected a positive integer [px], got {v!r}")
            object.__setattr__(self, name, int(v))
        object.__setattr__(self, "K", _readonly(K))
        object.__setattr__(self, "dist", _readonly(d))

    @classmethod
    def from_fov(cls, width: int, height: int, fov_y_deg: float) -> CameraModel:
        """Square-pixel camera with vertical field of view ``fov_y_deg`` and a centred principal point."""
        if not 0.0 < fov_y_deg < 179.0:
            raise InvalidInputError(f"fov_y_deg: expected 0 < fov < 179, got {fov_y_deg!r}")
        f = 0.5 * height / math.tan(math.radians(fov_y_deg) / 2.0)
        return cls(
            K=np.array(
                [[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]]
            ),
            width=width,
            height=height,
        )

    def project(self, points_camera: npt.ArrayLike) -> NDArray[np.float64]:
        """Pixels (n, 2) of points (n, 3) in the optical frame [m] (with distortion)."""
        import cv2

        P = np.asarray(points_camera, dtype=float).reshape(-1, 3)
        uv, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), self.K, self.dist)
        return uv.reshape(-1, 2)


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
        Image quality measured by the edge refinement (see :class:`EdgeRefinement`); nan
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
        object.__setattr__(self, "corners", _readonly(c))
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


@dataclass(frozen=True)
class EdgeRefinement:
    """Result of :func:`refine_corners_edges`.

    Attributes
    ----------
    corners : (4, 2)
        Refined corners [px].
    edge_width_px : float
        Median width of the dark-to-bright transition across the edges, contrast / largest
        gradient [px]: ~1 for a sharp image, about the blur length for a blurred one.
    line_rms_px : float
        RMS distance of the edge points from their fitted lines [px] (noise, aliasing).
    """

    corners: NDArray[np.float64]
    edge_width_px: float
    line_rms_px: float


def refine_corners_edges(
    gray: NDArray[np.float32],
    corners: npt.ArrayLike,
    *,
    step_px: float = 0.25,
    min_contrast: float = 10.0,
    max_shift_px: float = 1.5,
) -> EdgeRefinement | None:
    """Sub-pixel corners of one tag from its four outer edges (None if the refinement fails).

    Along each edge of the quadrilateral ``corners`` (4, 2), intensity profiles across the
    edge (bilinear samples every ``step_px``, reaching at most 3/4 of a cell into the black
    border) give the sub-pixel 50 % crossing between the dark and the bright level; a
    contrast-weighted total-least-squares line (one 3-sigma trim) is fitted per edge and
    adjacent lines are intersected. Fails (None) on too few usable profiles, parallel lines,
    or corners moving more than ``max_shift_px``.

    Parameters
    ----------
    gray : (h, w) float32
        Grey image.
    corners : (4, 2)
        Initial corners [px] (OpenCV convention), cyclic order.
    """
    import cv2

    c = np.asarray(corners, dtype=float).reshape(4, 2)
    a = c
    b = np.roll(c, -1, axis=0)
    L = np.linalg.norm(b - a, axis=1)
    if np.min(L) < 6.0:
        return None
    t = (b - a) / L[:, None]
    n = np.column_stack([-t[:, 1], t[:, 0]])
    r = float(np.clip(0.75 * np.min(L) / 8.0, 1.0, 3.0))  # stay within the one-cell black border
    n_off = int(np.ceil(r / step_px))
    offs = np.arange(-n_off, n_off + 1) * step_px  # (no,)
    ns = int(np.clip(np.round(np.max(L)), 8, 48))
    s_along = np.linspace(0.12, 0.88, ns)[None, :] * L[:, None]  # (4, ns)
    base = a[:, None, :] + s_along[:, :, None] * t[:, None, :]  # (4, ns, 2)
    P = base[:, :, None, :] + offs[None, None, :, None] * n[:, None, None, :]  # (4, ns, no, 2)
    mx = P[..., 0].reshape(4 * ns, -1).astype(np.float32)
    my = P[..., 1].reshape(4 * ns, -1).astype(np.float32)
    prof = cv2.remap(gray, mx, my, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    prof = prof.astype(float)  # (4 ns, no)
    k = max(1, int(round(0.5 / step_px)))
    lo = prof[:, :k].mean(axis=1)
    hi = prof[:, -k:].mean(axis=1)
    contrast = hi - lo
    d = (prof - 0.5 * (lo + hi)[:, None]) * np.sign(contrast)[:, None]
    cross = (d[:, :-1] < 0) & (d[:, 1:] >= 0)
    ok = (cross.sum(axis=1) == 1) & (np.abs(contrast) >= min_contrast)
    q = np.argmax(cross, axis=1)
    rows = np.arange(4 * ns)
    d0, d1 = d[rows, q], d[rows, q + 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        off = offs[q] + (-d0 / (d1 - d0)) * step_px
    ok &= np.isfinite(off)
    grad = np.max(np.abs(np.diff(prof, axis=1)), axis=1) / step_px
    width = np.abs(contrast) / np.maximum(grad, 1e-9)
    pts = base.reshape(-1, 2) + off[:, None] * np.repeat(n, ns, axis=0)  # (4 ns, 2)
    pts = pts.reshape(4, ns, 2)
    w = np.where(ok, np.abs(contrast), 0.0).reshape(4, ns)
    if np.min(np.count_nonzero(w > 0, axis=1)) < 4:
        return None
    pts = np.where(w[..., None] > 0, pts, 0.0)
    normals = np.empty((4, 2))
    offsets = np.empty(4)
    res_all = []
    for it in range(2):
        sw = w.sum(axis=1)  # (4,)
        m = np.einsum("es,esk->ek", w, pts) / sw[:, None]
        dev = pts - m[:, None, :]
        cxx = np.einsum("es,es->e", w, dev[..., 0] ** 2) / sw
        cyy = np.einsum("es,es->e", w, dev[..., 1] ** 2) / sw
        cxy = np.einsum("es,es->e", w, dev[..., 0] * dev[..., 1]) / sw
        theta = 0.5 * np.arctan2(2.0 * cxy, cxx - cyy)  # direction of the line
        normals = np.column_stack([-np.sin(theta), np.cos(theta)])
        offsets = np.einsum("ek,ek->e", normals, m)
        res = np.einsum("esk,ek->es", dev, normals)
        sig = np.sqrt(np.einsum("es,es->e", w, res**2) / sw)
        keep = (np.abs(res) <= 3.0 * sig[:, None] + 0.05) & (w > 0)
        res_all = res[keep]
        if it == 1 or np.all(keep == (w > 0)):
            break
        w = np.where(keep, w, 0.0)
        if np.min(np.count_nonzero(w > 0, axis=1)) < 4:
            return None
    out = np.empty((4, 2))
    for i in range(4):
        A = np.array([normals[(i - 1) % 4], normals[i]])
        if abs(np.linalg.det(A)) < 1e-3:
            return None
        out[i] = np.linalg.solve(A, [offsets[(i - 1) % 4], offsets[i]])
    if not np.all(np.isfinite(out)) or np.max(np.linalg.norm(out - c, axis=1)) > max_shift_px:
        return None
    return EdgeRefinement(
        corners=_readonly(out),
        edge_width_px=float(np.median(width[ok])),
        line_rms_px=float(np.sqrt(np.mean(res_all**2))),
    )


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


def _T_from_rt(rvec: NDArray[np.float64], tvec: NDArray[np.float64]) -> NDArray[np.float64]:
    import cv2

    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3))[0]
    T[:3, 3] = np.asarray(tvec, dtype=float).reshape(3)
    return T


def _rt_from_T(T: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    import cv2

    return cv2.Rodrigues(T[:3, :3])[0].reshape(3, 1), T[:3, 3].reshape(3, 1).copy()


def tag_pose_candidates(
    corners: npt.ArrayLike, size: float, camera: CameraModel
) -> tuple[tuple[NDArray[np.float64], float], ...]:
    """Both IPPE solutions for one square tag, best first.

    Parameters
    ----------
    corners : (4, 2)
        Detected corner pixels (TL, TR, BR, BL; OpenCV convention).
    size : float
        Tag edge [m].
    camera : CameraModel

    Returns
    -------
    tuple of (tag2camera (4, 4), rms_px float)
        Sorted by reprojection RMS [px]; solutions with the tag behind the camera are left out.
    """
    import cv2

    c = np.asarray(corners, dtype=float).reshape(4, 2)
    if not (math.isfinite(size) and size > 0):
        raise InvalidInputError(f"size: expected a positive tag edge [m], got {size!r}")
    h = 0.5 * float(size)
    obj = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    try:
        n, rvecs, tvecs, errs = cv2.solvePnPGeneric(
            obj, c, camera.K, camera.dist, flags=cv2.SOLVEPNP_IPPE_SQUARE
        )
    except cv2.error:
        return ()
    out = []
    for k in range(int(n)):
        T = _T_from_rt(rvecs[k], tvecs[k])
        if T[2, 3] <= 0 or not np.all(np.isfinite(T)):
            continue
        out.append((T, float(np.ravel(errs)[k]) if errs is not None else float("nan")))
    out.sort(key=lambda x: x[1])
    return tuple(out)


@dataclass(frozen=True)
class FusionSettings:
    """Thresholds of :func:`estimate_body`.

    Attributes
    ----------
    seed_px : float
        A tag agrees with a candidate pose (and joins its joint refinement) when its corners
        reproject within this RMS [px] under the candidate.
    max_tag_rms_px : float
        After the joint refinement, a tag reprojecting worse than this RMS [px] is an outlier.
    max_body_rms_px : float
        A fused pose whose RMS over all used corners exceeds this [px] is rejected.
    ambiguity_rad : float
        Two fitted poses whose rotations differ by more than this [rad] are distinct
        interpretations (the IPPE mirror ambiguity).
    ambiguity_ratio : float
        The best pose is ambiguous when a distinct rival's RMS is below ``ratio x`` the best RMS
        (plus ``ambiguity_floor_px``).
    ambiguity_floor_px : float
        Corner noise level [px] added to the ambiguity test so that two near-perfect fits
        count as ambiguous.
    corner_noise_px : float
        Standard deviation of a corner coordinate [px] of a sharp tag seen face-on. Each tag's
        corner noise is ``sqrt(corner_noise_px^2 + edge_rms^2) * max(1, edge_width /
        sharp_edge_width_px) / max(cos(view angle), 0.2)`` (blur, noise and obliquity make
        corners worse); the pose covariance is ``(J^T W J)^-1`` of the joint PnP (J: Jacobian
        of the projected corners, W: inverse corner variances), scaled up by
        ``max(1, rms / corner_noise_px)`` when the fit residual exceeds the assumed noise.
    sharp_edge_width_px : float
        Edge width [px] up to which a tag counts as sharp.
    max_edge_width_px : float
        Tags with blurrier edges than this [px] are left out (motion blur, defocus).
    max_position_std_m : float
        A pose whose predicted position standard deviation (largest axis) exceeds this [m]
        is rejected as too uncertain (e.g. one small, distant tag).
    max_rotation_std_rad : float
        Same for the rotation [rad].
    max_view_angle_rad : float
        Tags seen more obliquely than this (angle between the tag's normal and the line of
        sight) [rad] are left out of the final fit: their corners are biased.
    """

    seed_px: float = 6.0
    max_tag_rms_px: float = 1.5
    max_body_rms_px: float = 1.0
    ambiguity_rad: float = math.radians(10.0)
    ambiguity_ratio: float = 1.5
    ambiguity_floor_px: float = 0.3
    corner_noise_px: float = 0.25
    sharp_edge_width_px: float = 1.5
    max_edge_width_px: float = 4.0
    max_position_std_m: float = 0.004
    max_rotation_std_rad: float = math.radians(2.0)
    max_view_angle_rad: float = math.radians(75.0)

    def __post_init__(self) -> None:
        for name in (
            "seed_px",
            "max_tag_rms_px",
            "max_body_rms_px",
            "ambiguity_rad",
            "ambiguity_ratio",
            "corner_noise_px",
            "max_position_std_m",
            "max_rotation_std_rad",
            "max_view_angle_rad",
            "sharp_edge_width_px",
            "max_edge_width_px",
        ):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InvalidInputError(f"{name}: expected a positive number, got {v!r}")
        if not (math.isfinite(self.ambiguity_floor_px) and self.ambiguity_floor_px >= 0):
            raise InvalidInputError(
                f"ambiguity_floor_px: expected a non-negative number, got {self.ambiguity_floor_px!r}"
            )


@dataclass(frozen=True)
class BodyEstimate:
    """Outcome of :func:`estimate_body` for one body in one frame.

    Attributes
    ----------
    name : str
    ok : bool
        A pose was estimated.
    reason : str
        Empty when ``ok``; else ``"not visible"`` or why the body was rejected.
    body2camera : (4, 4) or None
    tag_ids : tuple of int
        Tags used in the fused pose (consistent ones seen more obliquely than
        ``max_view_angle_rad`` or blurrier than ``max_edge_width_px`` are not used, and are
        not outliers).
    outlier_ids : tuple of int
        Visible tags inconsistent with the fused pose (check their size / offset / id).
    visible_ids : tuple of int
        Tags of the body detected in the frame.
    rms_px : float
        Reprojection RMS over the used corners [px] (nan when not ok).
    ambiguous : bool
        A distinct rival pose fits almost as well (resolved by the prior, if any).
    position_std_m, rotation_std_rad : float
        Predicted standard deviations (largest axis) of the position [m] and rotation [rad]
        for the assumed corner noise (nan when not computed).
    """

    name: str
    ok: bool
    reason: str = ""
    body2camera: NDArray[np.float64] | None = None
    tag_ids: tuple[int, ...] = ()
    outlier_ids: tuple[int, ...] = ()
    visible_ids: tuple[int, ...] = ()
    rms_px: float = float("nan")
    ambiguous: bool = False
    position_std_m: float = float("nan")
    rotation_std_rad: float = float("nan")


def project_body_corners(
    body: TagBody,
    body2camera: npt.ArrayLike,
    camera: CameraModel,
    tag_ids: Sequence[int] | None = None,
) -> dict[int, NDArray[np.float64]]:
    """Pixels (4, 2) of each tag's corners for a body pose; by tag id (all tags by default)."""
    T = np.asarray(body2camera, dtype=float)
    ids = body.tag_ids if tag_ids is None else tuple(tag_ids)
    pts = np.concatenate([body.tag(i).corners_body for i in ids], axis=0)
    cam = pts @ T[:3, :3].T + T[:3, 3]
    uv = camera.project(cam)
    return {i: uv[4 * k : 4 * k + 4] for k, i in enumerate(ids)}


class _BodyProblem:
    """Corner correspondences of the visible tags of one body (internal)."""

    def __init__(
        self, body: TagBody, detections: Mapping[int, TagDetection], camera: CameraModel
    ) -> None:
        self.body = body
        self.camera = camera
        self.tags = [t for t in body.tags if t.id in detections]
        self.ids = [t.id for t in self.tags]
        self.obj = {t.id: t.corners_body for t in self.tags}
        self.img = {t.id: np.asarray(detections[t.id].corners, dtype=float) for t in self.tags}
        self.quality = {
            t.id: (detections[t.id].edge_width_px, detections[t.id].edge_rms_px) for t in self.tags
        }

    def corner_sigma(self, tag_id: int, view_angle: float, s: FusionSettings) -> float:
        """Corner noise [px] of one tag (see :class:`FusionSettings`)."""
        width, rms = self.quality[tag_id]
        sigma = math.hypot(s.corner_noise_px, rms if math.isfinite(rms) else 0.0)
        if math.isfinite(width):
            sigma *= max(1.0, width / s.sharp_edge_width_px)
        return sigma / max(math.cos(view_angle), 0.2)

    def residuals(self, body2camera: NDArray[np.float64], ids: Sequence[int]) -> dict[int, float]:
        """Per-tag reprojection RMS [px] under ``body2camera``."""
        import cv2

        if body2camera[2, 3] <= 0:
            return {i: float("inf") for i in ids}
        rvec, tvec = _rt_from_T(body2camera)
        pts = np.concatenate([self.obj[i] for i in ids], axis=0)
        uv, _ = cv2.projectPoints(pts, rvec, tvec, self.camera.K, self.camera.dist)
        uv = uv.reshape(-1, 2)
        out = {}
        for k, i in enumerate(ids):
            # Points behind the camera project to garbage: count them as infinitely bad.
            cam = self.obj[i] @ body2camera[:3, :3].T + body2camera[:3, 3]
            if np.any(cam[:, 2] <= 1e-6):
                out[i] = float("inf")
                continue
            d = uv[4 * k : 4 * k + 4] - self.img[i]
            out[i] = float(np.sqrt(np.mean(np.sum(d * d, axis=1))))
        return out

    def refine(self, body2camera: NDArray[np.float64], ids: Sequence[int]) -> NDArray[np.float64]:
        """Joint Levenberg-Marquardt PnP over all corners of ``ids`` from ``body2camera``."""
        import cv2

        obj = np.concatenate([self.obj[i] for i in ids], axis=0)
        img = np.concatenate([self.img[i] for i in ids], axis=0)
        rvec, tvec = _rt_from_T(body2camera)
        try:
            rvec, tvec = cv2.solvePnPRefineLM(obj, img, self.camera.K, self.camera.dist, rvec, tvec)
        except cv2.error:
            return body2camera
        T = _T_from_rt(rvec, tvec)
        return T if np.all(np.isfinite(T)) else body2camera

    def view_angles(self, body2camera: NDArray[np.float64], ids: Sequence[int]) -> dict[int, float]:
        """Angle [rad] between each tag's normal and its line of sight."""
        out = {}
        for t in self.tags:
            if t.id in ids:
                T = body2camera @ t.tag2body
                ray = T[:3, 3] / max(np.linalg.norm(T[:3, 3]), 1e-12)
                out[t.id] = float(np.arccos(np.clip(-T[:3, 2] @ ray, -1.0, 1.0)))
        return out

    def pose_std(
        self, body2camera: NDArray[np.float64], ids: Sequence[int], sigma_px: Mapping[int, float]
    ) -> tuple[float, float]:
        """Largest position [m] and rotation [rad] standard deviations of the PnP fit.

        ``sigma_px`` maps each tag id to its corner noise [px].
        """
        import cv2

        obj = np.concatenate([self.obj[i] for i in ids], axis=0)
        rvec, tvec = _rt_from_T(body2camera)
        _, J = cv2.projectPoints(obj, rvec, tvec, self.camera.K, self.camera.dist)
        J = np.asarray(J, dtype=float)[:, :6]
        w = np.repeat([1.0 / sigma_px[i] ** 2 for i in ids], 8)  # 4 corners x (u, v) per tag
        try:
            cov = np.linalg.inv(J.T @ (w[:, None] * J))
        except np.linalg.LinAlgError:
            return float("inf"), float("inf")
        rot = float(np.sqrt(max(np.max(np.linalg.eigvalsh(cov[:3, :3])), 0.0)))
        pos = float(np.sqrt(max(np.max(np.linalg.eigvalsh(cov[3:, 3:])), 0.0)))
        return pos, rot


def _rms_of(res: Mapping[int, float], ids: Sequence[int]) -> float:
    return float(np.sqrt(np.mean([res[i] ** 2 for i in ids]))) if ids else float("inf")


def _rotation_angle(A: NDArray[np.float64], B: NDArray[np.float64]) -> float:
    c = 0.5 * (np.trace(A[:3, :3].T @ B[:3, :3]) - 1.0)
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def estimate_body(
    body: TagBody,
    detections: Mapping[int, TagDetection] | Sequence[TagDetection],
    camera: CameraModel,
    settings: FusionSettings | None = None,
    *,
    prior_body2camera: npt.ArrayLike | None = None,
) -> BodyEstimate:
    """Fuse the visible tags of a rigid body into one pose (see the module docstring).

    Parameters
    ----------
    body : TagBody
    detections : mapping id -> TagDetection, or a sequence of TagDetection
        Detections of the frame (tags of other bodies are ignored).
    camera : CameraModel
    settings : FusionSettings, optional
    prior_body2camera : (4, 4), optional
        A recent pose of the body in the camera frame, used only to pick between ambiguous
        interpretations (the one whose rotation is closest wins).

    Returns
    -------
    BodyEstimate
        ``ok`` False with a reason when no tag is visible, the tags disagree, the residual is
        too high, or the pose is ambiguous without a prior.
    """
    s = settings or FusionSettings()
    dets = detections if isinstance(detections, Mapping) else {d.id: d for d in detections}
    prob = _BodyProblem(body, dets, camera)
    visible = tuple(prob.ids)
    if not visible:
        return BodyEstimate(body.name, False, "not visible")
    prior = None if prior_body2camera is None else np.asarray(prior_body2camera, dtype=float)

    fits: list[tuple[int, float, NDArray[np.float64], tuple[int, ...]]] = []
    for tag in prob.tags:
        body2tag = invert_transform(tag.tag2body)
        for tag2camera, _ in tag_pose_candidates(prob.img[tag.id], tag.size, camera):
            T = tag2camera @ body2tag
            if any(
                np.linalg.norm(T[:3, 3] - f[2][:3, 3]) < 0.01 and _rotation_angle(T, f[2]) < 0.05
                for f in fits
            ):
                continue  # converges to a fit we already have
            res = prob.residuals(T, visible)
            used = tuple(i for i in visible if res[i] <= s.seed_px)
            if tag.id not in used:
                used = used + (tag.id,)
            for _ in range(4):
                T = prob.refine(T, used)
                res = prob.residuals(T, visible)
                inl = tuple(i for i in visible if res[i] <= s.max_tag_rms_px)
                if inl == used or not inl:
                    break
                used = inl
            inl = tuple(i for i in visible if res[i] <= s.max_tag_rms_px)
            if inl:
                fits.append((len(inl), _rms_of(res, inl), T, inl))
    if not fits:
        return BodyEstimate(
            body.name,
            False,
            "no tag fits its own corners (tag size or camera model wrong?)",
            visible_ids=visible,
            outlier_ids=visible,
        )
    fits.sort(key=lambda f: (-f[0], f[1]))
    n_best, rms_best, T_best, used_best = fits[0]
    outliers = tuple(i for i in visible if i not in used_best)
    if len(visible) >= 2 and 2 * n_best <= len(visible):
        return BodyEstimate(
            body.name,
            False,
            f"inconsistent tags: at most {n_best} of {len(visible)} visible tags agree "
            f"(check sizes and tag2body of tags {list(visible)})",
            visible_ids=visible,
            outlier_ids=visible,
        )
    rivals = [
        f
        for f in fits[1:]
        if f[0] == n_best
        and _rotation_angle(f[2], T_best) > s.ambiguity_rad
        and f[1] < s.ambiguity_ratio * rms_best + s.ambiguity_floor_px
    ]
    ambiguous = bool(rivals)
    if ambiguous:
        if prior is None:
            return BodyEstimate(
                body.name,
                False,
                f"ambiguous pose (tags {list(used_best)}: two interpretations "
                f"{math.degrees(_rotation_angle(rivals[0][2], T_best)):.0f} deg apart fit equally)",
                visible_ids=visible,
                tag_ids=used_best,
                outlier_ids=outliers,
                ambiguous=True,
            )
        cands = [fits[0]] + rivals
        n_best, rms_best, T_best, used_best = min(cands, key=lambda f: _rotation_angle(f[2], prior))
        outliers = tuple(i for i in visible if i not in used_best)
    angles = prob.view_angles(T_best, used_best)
    grazing = tuple(i for i in used_best if angles[i] > s.max_view_angle_rad)
    blurred = tuple(i for i in used_best if prob.quality[i][0] > s.max_edge_width_px)
    if grazing or blurred:
        kept = tuple(i for i in used_best if i not in grazing and i not in blurred)
        if not kept:
            why = [
                f"{i}: seen at {math.degrees(angles[i]):.0f} deg > {math.degrees(s.max_view_angle_rad):.0f}"
                for i in grazing
            ]
            why += [
                f"{i}: edges {prob.quality[i][0]:.1f} px wide > {s.max_edge_width_px:.1f} (blur)"
                for i in blurred
                if i not in grazing
            ]
            return BodyEstimate(
                body.name,
                False,
                f"only unusable tags visible ({'; '.join(why)})",
                visible_ids=visible,
                tag_ids=used_best,
                outlier_ids=outliers,
            )
        T_best = prob.refine(T_best, kept)
        used_best = kept
        rms_best = _rms_of(prob.residuals(T_best, kept), kept)
    if rms_best > s.max_body_rms_px:
        return BodyEstimate(
            body.name,
            False,
            f"residual {rms_best:.2f} px > {s.max_body_rms_px:.2f} px "
            "(blur, noise or a wrong tag size?)",
            visible_ids=visible,
            tag_ids=used_best,
            outlier_ids=outliers,
            rms_px=rms_best,
        )
    angles = prob.view_angles(T_best, used_best)
    # A fit worse than the assumed corner noise says the noise is larger: scale up.
    excess = max(1.0, rms_best / s.corner_noise_px)
    sigmas = {i: excess * prob.corner_sigma(i, angles[i], s) for i in used_best}
    pos_std, rot_std = prob.pose_std(T_best, used_best, sigmas)
    if pos_std > s.max_position_std_m or rot_std > s.max_rotation_std_rad:
        return BodyEstimate(
            body.name,
            False,
            f"too uncertain: predicted std {pos_std * 1e3:.1f} mm / {math.degrees(rot_std):.2f} deg "
            f"(limits {s.max_position_std_m * 1e3:.1f} mm / "
            f"{math.degrees(s.max_rotation_std_rad):.2f} deg;"
            f" tags {list(used_best)} too small or too far)",
            visible_ids=visible,
            tag_ids=used_best,
            outlier_ids=outliers,
            rms_px=rms_best,
            position_std_m=pos_std,
            rotation_std_rad=rot_std,
        )
    return BodyEstimate(
        body.name,
        True,
        "",
        body2camera=_readonly(T_best),
        tag_ids=used_best,
        outlier_ids=outliers,
        visible_ids=visible,
        rms_px=rms_best,
        ambiguous=ambiguous,
        position_std_m=pos_std,
        rotation_std_rad=rot_std,
    )


# ---------------------------------------------------------------------------- tracker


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
        self.camera2base_fixed = None if extr is None else _readonly(extr)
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
            camera2base=None if camera2base is None else _readonly(camera2base),
            base_state=base_state,
            reference=ref,
            detect_s=t1 - t0,
            fuse_s=t2 - t1,
        )
