"""The main demo (``make demo``): learn from ONE demonstration, then run it on the simulated
FR3 while the target object moves.

Usage::

    python -m emp_ros.demo [--demo PATH] [--out DIR] [--n-components K] [--no-closed-loop]

1. Learn a certified SE(3) policy from one demonstration; plot the demonstration, Gaussians,
   Lyapunov level sets and rollouts.
2. Closed loop (:mod:`emp_ros.demo_closed_loop`): simulator + impedance controller + EMP
   policy nodes over DDS (shared memory); the target object's pose is streamed at 30 Hz,
   first where it was in the demonstration, then moved and turned during execution; the
   policy re-morphs and the robot converges to the new keypose. Plots of the demonstration
   vs the executed path, object poses, errors and adaptation rate.

The demonstration is, in order of preference: ``--demo PATH`` (any file
:func:`emp_core.data.datasets.load_demo` reads), the first real book-placing demo
(``se3_demos/book_placing.h5``, ``demo_001``) of the data sets that
:func:`emp_core.data.datasets.find_datasets_dir` finds (``$EMP_DATASETS``, else the repository's
``data/``: a clone has it), or the built-in generated demonstration (an installed package
without the data sets).

Writes to ``--out`` (default ``demo_output/``): ``policy.npz``, ``summary.json`` and
PNG figures (demo + Gaussians + rollouts, Lyapunov level sets, orientation errors, and the
closed-loop path and timeline), ``task.npz`` and ``closed_loop.log`` (the nodes' output).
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
    from emp_core.data.datasets import find_datasets_dir, load_demo
    from emp_core.data.preprocess import preprocess
    from emp_core.data.synthetic import generate_demo

    if path:
        raw = load_demo(path)
        q0 = raw.meta.get("q")
        return preprocess(raw), f"file {path}", None if q0 is None else np.asarray(q0[0])
    ds = find_datasets_dir()
    if ds is not None and (ds / "se3_demos" / "book_placing.h5").is_file():
        from emp_core.data.datasets import load_franka_h5

        raw = load_franka_h5(ds / "se3_demos" / "book_placing.h5")
        # the recorded joint angles of the first sample: the sim starts where the human did
        return preprocess(raw), "book_placing.h5 demo_001 (real)", np.asarray(raw.meta["q"][0])
    return (
        preprocess(generate_demo(kind="book_placing", seed=0)),
        "built-in generated book-placing demo",
        None,
    )


def _random_starts(
    start_pose: np.ndarray,
    n: int,
    rng: np.random.Generator,
    radius: float = 0.1,
    angle_deg: float = 30.0,
) -> list[np.ndarray]:
    from emp_core.geometry.rotations import quat_multiply, quaternion_from_rotvec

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
    parser.add_argument(
        "--demo",
        help="demonstration file (.h5/.npy/.npz); default: data/se3_demos/book_placing.h5, "
        "else built-in",
    )
    parser.add_argument("--out", default="demo_output", help="output folder (default: demo_output)")
    parser.add_argument(
        "--n-components", type=int, default=None, help="number of Gaussians (default: auto)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--no-closed-loop", action="store_true", help="learn and plot only (no ROS nodes)"
    )
    args = parser.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    from emp_core.plotting import (
        plot_demo_and_rollouts,
        plot_lyapunov_levels,
        plot_orientation_errors,
    )
    from emp_core.tasks.learning import learn_task
    from emp_core.tasks.taskfile import save_task_file

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    demo, source, q_init = _load_demonstration(args.demo)
    print(f"[demo] demonstration: {source}: {demo.n_samples} samples, {demo.duration:.2f} s")
    t0 = time.perf_counter()
    segment = learn_task(demo, end_object="target", n_components=args.n_components, seed=args.seed)
    policy = segment.policy
    t_fit = time.perf_counter() - t0
    report = policy.certify()
    print(
        f"[demo] learned K={policy.n_components} Gaussians in {t_fit * 1e3:.0f} ms; {report.summary()}"
    )
    policy_path = policy.save(out / "policy.npz")
    task_path = save_task_file(out / "task.npz", segment, name=demo.name)

    dt = 0.01
    rng = np.random.default_rng(args.seed)
    starts = [np.asarray(demo.poses[0])] + _random_starts(np.asarray(demo.poses[0]), 8, rng)
    rollouts = [policy.rollout(s, dt=dt, max_steps=4000) for s in starts]
    nominal = rollouts[0]
    dist = np.min(
        np.linalg.norm(nominal.poses[:, None, :3] - np.asarray(demo.positions)[None], axis=2),
        axis=1,
    )
    print(
        f"[demo] rollout from the demo start: {nominal.status}, final error "
        f"{nominal.position_error * 1e3:.2f} mm / {np.rad2deg(nominal.orientation_error):.2f} deg; "
        f"distance to demo path mean {dist.mean() * 1e3:.1f} mm, max {dist.max() * 1e3:.1f} mm"
    )
    n_conv = sum(r.converged for r in rollouts)
    print(f"[demo] {n_conv}/{len(rollouts)} rollouts converged")

    figs = {
        "policy_3d.png": plot_demo_and_rollouts(
            demo, policy, [r.poses for r in rollouts], title=f"{source}: K={policy.n_components}"
        ),
        "lyapunov_levels.png": plot_lyapunov_levels(demo, policy),
        "orientation_errors.png": plot_orientation_errors(
            demo, policy, [r.poses for r in rollouts], dt
        ),
    }
    for name, fig in figs.items():
        fig.savefig(out / name, dpi=110, bbox_inches="tight")
    summary = {
        "source": source,
        "n_components": policy.n_components,
        "fit_time_s": t_fit,
        "certificate": {"ok": report.ok, "summary": report.summary()},
        "nominal_rollout": {
            "status": nominal.status,
            "position_error_m": nominal.position_error,
            "orientation_error_rad": nominal.orientation_error,
            "mean_distance_to_demo_m": float(dist.mean()),
            "max_distance_to_demo_m": float(dist.max()),
        },
        "rollouts_converged": f"{n_conv}/{len(rollouts)}",
        "policy_file": str(policy_path),
        "figures": sorted(figs),
    }
    ok = report.ok and nominal.converged
    if not args.no_closed_loop:
        ok = _closed_loop(segment, task_path, q_init, out, summary, figs) and ok
        summary["figures"] = sorted(figs)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"[demo] wrote {out}/: policy.npz, task.npz, summary.json, " + ", ".join(sorted(figs)))
    return 0 if ok else 1


def _closed_loop(segment, task_path: Path, q_init, out: Path, summary: dict, figs: dict) -> bool:
    from .demo_closed_loop import plot_closed_loop, run_closed_loop

    nominal = np.array(segment.task.nominal_object_poses["target"])
    keypose = np.asarray(segment.task.end.keypose)
    print(
        "[demo] closed loop: sim + controller + policy (lockstep, paced at 1x); the target moves mid-run ..."
    )
    t0 = time.perf_counter()
    res = run_closed_loop(
        task_path, nominal, keypose, q_init=q_init, log_path=out / "closed_loop.log"
    )
    wall = time.perf_counter() - t0
    for name in plot_closed_loop(res, np.asarray(segment.demo.positions), out):
        figs[name] = None
    rates = [float(s.get("adaptation_rate_hz", 0.0)) for s in res.status]
    last = res.status[-1] if res.status else {}
    summary["closed_loop"] = {
        "wall_time_s": wall,
        "reached": [
            {"t_s": t, "position_error_m": e, "orientation_error_rad": a} for t, e, a in res.reached
        ],
        "goals": len(res.goals),
        "adaptations": int(last.get("adaptations", 0)),
        "adaptation_failures": int(last.get("adaptation_failures", 0)),
        "max_adaptation_rate_hz": max(rates) if rates else 0.0,
        "last_adaptation_latency_ms": float(last.get("adaptation_latency_ms", "nan"))
        if last
        else None,
        "launcher_exit_code": res.exit_code,
    }
    for i, (t, e, a) in enumerate(res.reached):
        print(
            f"[demo] keypose {i + 1} reached at t={t:.1f} s: {e * 1e3:.2f} mm / {np.rad2deg(a):.2f} deg"
        )
    if res.settled is not None:
        summary["closed_loop"]["settled_error"] = {
            "position_m": res.settled[0],
            "orientation_rad": res.settled[1],
        }
        print(
            f"[demo] settled at the moved keypose: {res.settled[0] * 1e3:.2f} mm / "
            f"{np.rad2deg(res.settled[1]):.2f} deg"
        )
    print(
        f"[demo] adaptations: {summary['closed_loop']['adaptations']} "
        f"(failures {summary['closed_loop']['adaptation_failures']}), peak rate "
        f"{summary['closed_loop']['max_adaptation_rate_hz']:.1f}/s on a 30 Hz pose stream"
    )
    ok = len(res.reached) == 2 and res.exit_code == 0
    if not ok:
        print(
            f"[demo] closed loop did not complete (reached {len(res.reached)}/2 keyposes, launcher exit "
            f"{res.exit_code}); see {out / 'closed_loop.log'}"
        )
    return ok


if __name__ == "__main__":
    sys.exit(main())
