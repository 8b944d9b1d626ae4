"""Sub-pixel tag corners from the tag's four outer edges (line fits to the dark-to-bright edge).

:func:`refine_corners_edges` refines a detector's corner quadrilateral and measures the image
quality of the tag (edge width: blur; line residual: noise), which the fusion uses to weight
the tag's corners.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core._validate import readonly

__all__ = ["EdgeRefinement", "refine_corners_edges"]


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
        corners=readonly(out, float),
        edge_width_px=float(np.median(width[ok])),
        line_rms_px=float(np.sqrt(np.mean(res_all**2))),
    )
