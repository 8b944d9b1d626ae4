"""Figures of demonstrations and learned policies (matplotlib, Agg-safe).

Every function returns a ``matplotlib.figure.Figure`` and never shows or saves it;
callers decide (``fig.savefig(path)``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from emp_core.data.demonstration import Demonstration
from emp_core.ds.mixture import GaussianMixture
from emp_core.geometry.rotations import matrix_from_quaternion, quaternion_distance

__all__ = [
    "plot_demo_and_rollouts",
    "plot_lyapunov_levels",
    "plot_orientation_errors",
    "draw_gaussians_3d",
    "draw_frame_3d",
]


def _figure(**kw):
    from matplotlib.figure import Figure

    return Figure(**kw)


def draw_gaussians_3d(
    ax,
    mixture: GaussianMixture,
    *,
    n_sigma: float = 1.0,
    color: str = "tab:orange",
    alpha: float = 0.25,
    n_mesh: int = 12,
    label: str | None = "Gaussians",
) -> None:
    """Draw each Gaussian of a 3D mixture as its ``n_sigma`` ellipsoid, and number them."""
    u = np.linspace(0, 2 * np.pi, n_mesh)
    v = np.linspace(0, np.pi, n_mesh)
    sphere = np.stack(
        [
            np.outer(np.cos(u), np.sin(v)),
            np.outer(np.sin(u), np.sin(v)),
            np.outer(np.ones_like(u), np.cos(v)),
        ],
        axis=-1,
    )
    for k in range(mixture.n_components):
        w, V = np.linalg.eigh(mixture.covariances[k])
        M = V * (n_sigma * np.sqrt(np.maximum(w, 0.0)))
        pts = sphere @ M.T + mixture.means[k]
        ax.plot_surface(
            pts[..., 0], pts[..., 1], pts[..., 2], color=color, alpha=alpha, linewidth=0
        )
        ax.text(*mixture.means[k], str(k), fontsize=7)
    if label:
        ax.plot([], [], color=color, label=label)


def draw_frame_3d(
    ax, pose: NDArray[np.float64], *, length: float = 0.05, label: str | None = None
) -> None:
    """Draw a pose (7,) as RGB axes of ``length`` [m]."""
    R = matrix_from_quaternion(pose[3:])
    for i, c in enumerate(("r", "g", "b")):
        ax.plot(*np.stack([pose[:3], pose[:3] + length * R[:, i]]).T, color=c, linewidth=1.5)
    if label:
        ax.text(*pose[:3], label, fontsize=8)


def plot_demo_and_rollouts(
    demo: Demonstration, policy, rollouts: Sequence[NDArray[np.float64]], title: str = ""
) -> object:
    """3D view: demonstration, Gaussians, attractor, and rollout paths (each (M, 7))."""
    fig = _figure(figsize=(7, 6))
    ax = fig.add_subplot(111, projection="3d")
    x = np.asarray(demo.positions)
    ax.plot(*x.T, color="k", linewidth=2.5, label="demonstration")
    draw_gaussians_3d(ax, policy.position.mixture)
    for i, r in enumerate(rollouts):
        ax.plot(
            *r[:, :3].T,
            color="tab:blue",
            linewidth=1,
            alpha=0.8,
            label="rollouts" if i == 0 else None,
        )
        ax.scatter(*r[0, :3], color="tab:blue", s=8)
    draw_frame_3d(ax, policy.attractor_pose, label="target")
    draw_frame_3d(ax, np.asarray(demo.poses[0]), label="start")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(title or "demonstration, Gaussians and rollouts")
    ax.legend(loc="upper left", fontsize=8)
    _equal_aspect(ax, np.vstack([x] + [r[:, :3] for r in rollouts]))
    return fig


def plot_lyapunov_levels(demo: Demonstration, policy, *, n_grid: int = 60) -> object:
    """Level sets of V(x) = (x - x*)^T P (x - x*) and DS streamlines in the plane through x*
    spanned by the demonstration's two principal directions."""
    x = np.asarray(demo.positions)
    x_att = np.asarray(policy.position.attractor)
    c = x_att
    _, _, Vt = np.linalg.svd(x - x.mean(axis=0))
    e1, e2 = Vt[0], Vt[1]
    a = (x - c) @ e1
    b = (x - c) @ e2
    pad = 0.25 * max(np.ptp(a), np.ptp(b), 1e-2)
    ga = np.linspace(a.min() - pad, a.max() + pad, n_grid)
    gb = np.linspace(b.min() - pad, b.max() + pad, n_grid)
    A, B = np.meshgrid(ga, gb)
    pts = c + A.reshape(-1, 1) * e1 + B.reshape(-1, 1) * e2
    E = pts - x_att
    V = np.einsum("ni,ij,nj->n", E, policy.position.P, E).reshape(A.shape)
    F = policy.position.velocities(pts)
    U = (F @ e1).reshape(A.shape)
    W = (F @ e2).reshape(A.shape)
    fig = _figure(figsize=(7, 6))
    ax = fig.add_subplot(111)
    cs = ax.contour(A, B, V, levels=12, cmap="viridis", linewidths=0.8)
    ax.clabel(cs, fontsize=6)
    ax.streamplot(ga, gb, U, W, color="0.6", density=1.2, linewidth=0.6)
    ax.plot(a, b, "k", linewidth=2, label="demonstration")
    ax.plot(0.0, 0.0, "r*", markersize=12, label="attractor")
    ax.set_xlabel("first principal direction of the demo, from x* [m]")
    ax.set_ylabel("second principal direction, from x* [m]")
    ax.set_title("Lyapunov level sets V(x) and DS streamlines (plane through x*)")
    ax.set_aspect("equal")
    ax.legend(fontsize=8)
    return fig


def plot_orientation_errors(
    demo: Demonstration, policy, rollouts: Sequence[NDArray[np.float64]], dt: float
) -> object:
    """Angle to the attractor orientation [deg] over time: demonstration and rollouts."""
    fig = _figure(figsize=(7, 4))
    ax = fig.add_subplot(111)
    q_att = np.asarray(policy.orientation.attractor)
    ax.plot(
        demo.t - demo.t[0],
        np.rad2deg(quaternion_distance(demo.quaternions, q_att)),
        "k",
        lw=2,
        label="demonstration",
    )
    for i, r in enumerate(rollouts):
        ax.plot(
            np.arange(len(r)) * dt,
            np.rad2deg(quaternion_distance(r[:, 3:], q_att)),
            color="tab:blue",
            lw=0.8,
            alpha=0.8,
            label="rollouts" if i == 0 else None,
        )
    ax.set_xlabel("t [s]")
    ax.set_ylabel("angle to target orientation [deg]")
    ax.legend(fontsize=8)
    return fig


def _equal_aspect(ax, pts: NDArray[np.float64]) -> None:
    c = 0.5 * (pts.max(axis=0) + pts.min(axis=0))
    r = 0.5 * np.max(pts.max(axis=0) - pts.min(axis=0)) + 1e-3
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
