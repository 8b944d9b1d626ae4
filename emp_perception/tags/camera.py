"""Pinhole camera model with OpenCV distortion: the intrinsics every tag pose is solved with.

Pixels (u, v) follow OpenCV's convention (pixel centres at integer coordinates); points are
in the camera's optical frame (z forward, x right, y down) [m].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core._validate import readonly
from emp_core.exceptions import InvalidInputError

__all__ = ["CameraModel"]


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
        object.__setattr__(self, "K", readonly(K, float))
        object.__setattr__(self, "dist", readonly(d, float))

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
