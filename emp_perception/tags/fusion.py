"""Rigid multi-tag fusion: one pose of a tag body from all its visible tags.

:func:`estimate_body` fuses the visible tags of one rigid :class:`~emp_perception.bodies.TagBody`:
every candidate pose (each tag x each IPPE solution of
:func:`~emp_perception.tags.pnp.tag_pose_candidates`, mapped to the body frame through
``tag2body``) seeds a joint Levenberg-Marquardt PnP over *all* corners of the tags that agree
with it; tags whose corners still reproject worse than ``max_tag_rms_px`` are outliers (a wrong
size or offset in the configuration, a mis-read id) and are dropped. The consensus with the
most tags (then the lowest residual) wins. With two or more tags visible, a pose is only
returned when a strict majority of them agree; a body whose residual exceeds
``max_body_rms_px``, or whose best pose has a rival (another rotation more than
``ambiguity_rad`` away fitting almost as well) that no prior pose resolves, is rejected with a
reason. The predicted pose uncertainty comes from the joint PnP's Jacobian and each tag's
corner noise (:class:`FusionSettings`).

Frames: ``camera`` is the OpenCV optical frame; transforms are (4, 4) named ``a2b``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core._validate import readonly
from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import invert_transform

from ..bodies import TagBody
from .camera import CameraModel
from .detection import TagDetection
from .pnp import rvec_tvec_from_transform, tag_pose_candidates, transform_from_rvec_tvec

__all__ = ["BodyEstimate", "FusionSettings", "estimate_body", "project_body_corners"]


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
        rvec, tvec = rvec_tvec_from_transform(body2camera)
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
        rvec, tvec = rvec_tvec_from_transform(body2camera)
        try:
            rvec, tvec = cv2.solvePnPRefineLM(obj, img, self.camera.K, self.camera.dist, rvec, tvec)
        except cv2.error:
            return body2camera
        T = transform_from_rvec_tvec(rvec, tvec)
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
        rvec, tvec = rvec_tvec_from_transform(body2camera)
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
        body2camera=readonly(T_best, float),
        tag_ids=used_best,
        outlier_ids=outliers,
        visible_ids=visible,
        rms_px=rms_best,
        ambiguous=ambiguous,
        position_std_m=pos_std,
        rotation_std_rad=rot_std,
    )
