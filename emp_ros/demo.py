"""The main demo (``make demo``): learn from ONE demonstration, certify, roll out, plot.

Usage::

    python -m emp_ros.demo [--demo PATH] [--out DIR] [--n-components K]

The demonstration is, in order of preference: ``--demo PATH`` (any file
:func:`emp_core.datasets.load_demo` reads), the first book-placing demo of the shared
data sets when they are present (``$EMP_DATASETS`` or ``../shared/datasets``), or the
built-in generated demonstration (so a fresh clone needs nothing else).

Writes to ``--out`` (default ``demo_output/``): ``policy.npz``, ``summary.json`` and
PNG figures (demo + Gaussians + rollouts, Lyapunov level sets, orientation errors).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["main"]


def _load_demonstration(path: str | None):
    from emp_core.datasets import find_datasets_dir, load_demo
    from emp_core.preprocess import preprocess
    from emp_core.synthetic import generate_demo

    if path:
        return preprocess(load_demo(path)), f"file {path}"
    ds = find_datasets_dir()
    if ds is not None and (ds / "se3_demos" / "book_placing.h5").is_file():
        from emp_core.datasets import load_franka_h5

        return preprocess(load_franka_h5(ds / "se3_demos" / "book_placing.h5")), "book_placing.h5 demo_001 (real)"
    return generate_demo(kind="book_placing", seed=0), "built-in generated book-placing demo"


def _random_starts(start_pose: np.ndarray, n: int, rng: np.random.Generator,
                   radius: float = 0.1, angle_deg: float = 30.0) -> list[np.ndarray]:
    from emp_core.rotations import quat_multiply, quaternion_from_rotvec

    out = []
    for _ in range(n):
        d = rng.normal(size=3)
        d *= radius * rng.uniform(0.3, 1.0) / np.linalg.norm(d)
        ax = rng.normal(size=3)
        ax *= np.deg2rad(angle_deg) * rng.uniform(0.3, 1.0) / np.linalg.norm(ax)
        q = quat_multiply(quaternion_from_rotvec(ax), start_pose[3:])
        out.append(np.concatenate([start_pose[:3] + d, q]))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="emp-demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--demo", help="demonstration file (.h5/.npy/.npz); default: shared data or built-in")
    parser.add_argument("--out", default="demo_output", help="output folder (default: demo_output)")
    parser.add_argument("--n-components", type=int, default=None, help="number of Gaussians (default: auto)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    from emp_core.plotting import plot_demo_and_rollouts, plot_lyapunov_levels, plot_orientation_errors
    from emp_core.policy import Se3Policy

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    demo, source = _load_demonstration(args.demo)
    print(f"[demo] demonstration: {source}: {demo.n_samples} samples, {demo.duration:.2f} s")
    t0 = time.perf_counter()
    policy = Se3Policy.fit(demo, n_components=args.n_components, seed=args.seed)
    t_fit = time.perf_counter() - t0
    report = policy.certify()
    print(f"[demo] learned K={policy.n_components} Gaussians in {t_fit * 1e3:.0f} ms; {report.summary()}")
    policy_path = policy.save(out / "policy.npz")

    dt = 0.01
    rng = np.random.default_rng(args.seed)
    starts = [np.asarray(demo.poses[0])] + _random_starts(np.asarray(demo.poses[0]), 8, rng)
    rollouts = [policy.rollout(s, dt=dt, max_steps=4000) for s in starts]
    nominal = rollouts[0]
    dist = np.min(np.linalg.norm(nominal.poses[:, None, :3] - np.asarray(demo.positions)[None], axis=2), axis=1)
    print(f"[demo] rollout from the demo start: {nominal.status}, final error "
          f"{nominal.position_error * 1e3:.2f} mm / {np.rad2deg(nominal.orientation_error):.2f} deg; "
          f"distance to demo path mean {dist.mean() * 1e3:.1f} mm, max {dist.max() * 1e3:.1f} mm")
    n_conv = sum(r.converged for r in rollouts)
    print(f"[demo] {n_conv}/{len(rollouts)} rollouts converged")

    figs = {
        "policy_3d.png": plot_demo_and_rollouts(demo, policy, [r.poses for r in rollouts],
                                                title=f"{source}: K={policy.n_components}"),
        "lyapunov_levels.png": plot_lyapunov_levels(demo, policy),
        "orientation_errors.png": plot_orientation_errors(demo, policy, [r.poses for r in rollouts], dt),
    }
    for name, fig in figs.items():
        fig.savefig(out / name, dpi=110, bbox_inches="tight")
    summary = {
        "source": source,
        "n_components": policy.n_components,
        "fit_time_s": t_fit,
        "certificate": {"ok": report.ok, "summary": report.summary()},
        "nominal_rollout": {"status": nominal.status, "position_error_m": nominal.position_error,
                            "orientation_error_rad": nominal.orientation_error,
                            "mean_distance_to_demo_m": float(dist.mean()),
                            "max_distance_to_demo_m": float(dist.max())},
        "rollouts_converged": f"{n_conv}/{len(rollouts)}",
        "policy_file": str(policy_path),
        "figures": sorted(figs),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"[demo] wrote {out}/: policy.npz, summary.json, " + ", ".join(sorted(figs)))
    return 0 if report.ok and nominal.converged else 1


if __name__ == "__main__":
    sys.exit(main())
