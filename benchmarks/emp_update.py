"""Latency of one full elastic update (``ElasticMotionPolicy.adapt``) and a morph figure.

Run: ``python -m benchmarks.emp_update [--datasets DIR] [--poses 200] [--reference-poses 20]
[--passes 3]``

For K in {4, 8, 12, 20}: a policy is fitted with K Gaussians to the book-placing
demonstration (``se3_demos/book_placing.h5``, ``demo_001``; the generated book-placing demo
when the data sets are absent), then ``adapt`` runs on ``--poses`` random new start/end
object poses (translation up to 0.3 m, rotation up to 90 deg about the vertical and 30 deg
about a horizontal axis). One update = pose validation + position and orientation
Laplacian editing + P (GMM-informed convex P-QLF) + A_k re-learning for both DS + the
certificate. Reported: p50 / p99 / max [ms] of the wall-clock latency, the p50 / p99 of
the CPU time of the update's thread (``time.thread_time``: what the update costs, without
the time it waited for the CPU on a loaded machine), and the per-stage medians. The
reference is
the same update "the plain way" (``solver="cvxpy"``: the P-QLF and both LMI problems built
and solved through cvxpy + Clarabel on each call, no warm start), timed on the first
``--reference-poses`` poses in the same run. Beside it, every update is also run with the
numpy implementations (:func:`emp_core.ds.ipm_kernels.numpy_only`: every compiled kernel
off -- the interior points', the posteriors' and the certificate's
(:mod:`emp_core.ds.mixture_kernels`), the chain edit's and the moves'
(:mod:`emp_core.adapt.edit_kernels`) -- i.e. the update as it was before them), on its own
adapter and interleaved pose by pose, so that both see the same load: its CPU p50 / p99,
their ratio to the default path's and the largest differences between the two results
(A_k relative, P absolute, the certificate's LMI eigenvalues and sampled Vdot relative).

The poses are run ``--passes`` times (default 3; the wall-clock columns, stages and
differences are the first pass's). An update is a function of its poses alone (no warm
start): every pass gives the first one's A_k bit for bit (the ``det.`` column). The CPU time
of the same update varies little from pass to pass on a quiet moment, while this VM's speed
drifts by 30 % and more within a minute, which sets a single pass's p99. The **best** columns
take, per pose, the least CPU time of the passes (the code's cost, as ``timeit`` takes the
least of its repeats); the goal (p99 <= 3 ms for K <= 12) is judged on the best p99, with the
p99 over every pass (``cpu p99``) beside it.

``OPENBLAS_NUM_THREADS`` is set to 1 unless already set (the solvers do many small dense
operations; multi-threaded BLAS on 2 loaded cores made one LMI solve up to 100x slower).
The machine's load average (at the start and the end) is recorded with the results: on a
2-core machine running other work, the p99 is set by the scheduler (an update preempted
once waits a time slice, ~4-5 ms, measured as wall minus CPU time), so compare runs by the
CPU columns or run at a higher priority (``nice -n -5 python -m benchmarks.emp_update``).

Writes ``benchmarks/results/emp_update.json``
(``{"<K>": {"p50_ms", "p99_ms", "max_ms", "reference_p50_ms", ...}}``) and
``benchmarks/results/emp_morph.png`` (nominal and three adapted paths with their Gaussians
and the object frames).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from emp_core.adapt import elastic as elastic_module  # noqa: E402
from emp_core.adapt.elastic import STAGES, ElasticMotionPolicy  # noqa: E402
from emp_core.data.datasets import find_datasets_dir, load_demo  # noqa: E402
from emp_core.data.preprocess import preprocess  # noqa: E402
from emp_core.data.synthetic import generate_demo  # noqa: E402
from emp_core.ds import ipm_kernels  # noqa: E402
from emp_core.ds.policy import Se3Policy  # noqa: E402
from emp_core.geometry.rotations import quat_multiply, quaternion_from_rotvec  # noqa: E402
from emp_core.tasks.task import task_from_demo  # noqa: E402

KS = (4, 8, 12, 20)
#: times the pose list is run (``--passes``; the ``best`` columns: per pose the least CPU time)
PASSES = 3
#: the goal of issue 19 [ms]: p99 of one update's CPU time for K <= 12
GOAL_P99_MS = 3.0


def random_poses(rng: np.random.Generator, nominal: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Every object moved by a random translation (<= 0.3 m), yaw (<= 90) and tilt (<= 30 deg)."""
    out = {}
    for name, pose in nominal.items():
        d = rng.normal(size=3)
        t = d / np.linalg.norm(d) * rng.uniform(0.0, 0.3)
        yaw = quaternion_from_rotvec([0.0, 0.0, np.deg2rad(rng.uniform(-90.0, 90.0))])
        a = rng.uniform(0.0, 2.0 * np.pi)
        tilt = quaternion_from_rotvec(
            np.deg2rad(rng.uniform(0.0, 30.0)) * np.array([np.cos(a), np.sin(a), 0.0])
        )
        q = quat_multiply(quat_multiply(tilt, yaw), pose[3:])
        out[name] = np.concatenate([pose[:3] + t, q / np.linalg.norm(q)])
    return out


def load_book_placing(datasets: str | None):
    d = find_datasets_dir(datasets)
    path = None if d is None else Path(d) / "se3_demos" / "book_placing.h5"
    if path is not None and path.is_file():
        return preprocess(load_demo(path, demo="demo_001")), f"{path} demo_001"
    return preprocess(
        generate_demo("book_placing", seed=0)
    ), "generated book_placing (emp_core.data.synthetic)"


def make_task(demo, policy):
    poses = {
        "start_object": np.asarray(demo.poses[0]),
        "end_object": np.asarray(policy.attractor_pose),
    }
    return task_from_demo(
        demo,
        poses,
        end_object="end_object",
        start_object="start_object",
        end_pose=policy.attractor_pose,
    )


def _pct(a, q):
    return float(np.percentile(np.asarray(a) * 1e3, q))


def bench_k(
    demo, K: int, n_poses: int, n_ref: int, seed: int, passes: int = PASSES
) -> tuple[dict, tuple]:
    policy = Se3Policy.fit(demo, n_components=K)
    task = make_task(demo, policy)
    emp = ElasticMotionPolicy(policy, demo, task)
    rng = np.random.default_rng(seed)
    poses = [random_poses(rng, dict(task.nominal_object_poses)) for _ in range(n_poses)]
    # the same updates with the solvers' numpy implementations (compiled kernels off), on
    # its own adapter (its own warm starts), interleaved pose by pose with the default path
    # (made through the module, not this module's name ElasticMotionPolicy, which
    # tools/behaviour_snapshot.py replaces to record the default path's adaptations)
    emp_np = elastic_module.ElasticMotionPolicy(policy, demo, task)
    for p in poses[:5]:  # warm-up (imports, caches)
        emp.adapt(p)
        with ipm_kernels.numpy_only():
            emp_np.adapt(p)
    lat, stages, ok = [], {s: [] for s in STAGES}, 0
    np_lat, diff = [], {"A": 0.0, "P": 0.0, "lmi": 0.0, "vdot": 0.0}
    cpu, np_cpu = np.full((passes, n_poses), np.nan), np.full((passes, n_poses), np.nan)
    shape, oshape, disp = [], [], []
    first_A: list = []  # pass 0's A_k per pose (None: failed), for the later passes
    deterministic = True
    for rep in range(passes):
        for i, p in enumerate(poses):
            c0 = time.thread_time()
            t0 = time.perf_counter()
            res = emp.adapt(p)
            dt = time.perf_counter() - t0
            cpu[rep, i] = time.thread_time() - c0
            with ipm_kernels.numpy_only():
                c0 = time.thread_time()
                t0 = time.perf_counter()
                res_np = emp_np.adapt(p)
                dt_np = time.perf_counter() - t0
                np_cpu[rep, i] = time.thread_time() - c0
            A = res.policy.to_arrays()["pos_A"] if res.report.ok else None
            if rep > 0:  # the same update again: the same result, bit for bit
                deterministic &= (A is None) == (first_A[i] is None) and (
                    A is None or np.array_equal(A, first_A[i])
                )
                continue
            first_A.append(A)
            lat.append(dt)
            np_lat.append(dt_np)
            if res.report.ok and res_np.report.ok:
                _update_differences(diff, res, res_np)
            if res.report.ok:
                ok += 1
                for s in STAGES:
                    stages[s].append(res.report.stage_latency_s[s])
                shape.append(res.report.shape_error)
                oshape.append(res.report.orientation_shape_error)
                disp.append(float(np.max(res.report.elastic_displacement)))
    best, np_best = np.min(cpu, axis=0), np.min(np_cpu, axis=0)
    ref = ElasticMotionPolicy(policy, demo, task, solver="cvxpy", warm_start=False)
    ref_lat, ref_ok = [], 0
    for p in poses[:n_ref]:
        t0 = time.perf_counter()
        r = ref.adapt(p)
        ref_lat.append(time.perf_counter() - t0)
        ref_ok += int(r.report.ok)
    row = {
        "solver_backend": "numba" if ipm_kernels.AVAILABLE else "numpy",
        "p50_ms": _pct(lat, 50),
        "p99_ms": _pct(lat, 99),
        "max_ms": float(np.max(lat) * 1e3),
        "cpu_p50_ms": _pct(cpu, 50),
        "cpu_p99_ms": _pct(cpu, 99),
        "cpu_best_p50_ms": _pct(best, 50),
        "cpu_best_p99_ms": _pct(best, 99),
        "numpy_p50_ms": _pct(np_lat, 50),
        "numpy_p99_ms": _pct(np_lat, 99),
        "numpy_cpu_p50_ms": _pct(np_cpu, 50),
        "numpy_cpu_p99_ms": _pct(np_cpu, 99),
        "numpy_cpu_best_p50_ms": _pct(np_best, 50),
        "numpy_cpu_best_p99_ms": _pct(np_best, 99),
        "numpy_over_default_cpu_p50": _pct(np_cpu, 50) / _pct(cpu, 50),
        "numpy_over_default_cpu_p99": _pct(np_cpu, 99) / _pct(cpu, 99),
        "passes": passes,
        "deterministic_passes": bool(deterministic),
        "max_rel_diff_vs_numpy": diff,
        "reference_p50_ms": _pct(ref_lat, 50),
        "speedup_p50": _pct(ref_lat, 50) / _pct(lat, 50),
        "n_poses": n_poses,
        "n_ok": ok,
        "n_reference": n_ref,
        "n_reference_ok": ref_ok,
        "stage_p50_ms": {s: _pct(v, 50) for s, v in stages.items() if v},
        "shape_error_p50": float(np.median(shape)) if shape else float("nan"),
        "shape_error_max": float(np.max(shape)) if shape else float("nan"),
        "orientation_shape_error_p50": float(np.median(oshape)) if oshape else float("nan"),
        "elastic_displacement_max_m": float(np.max(disp)) if disp else float("nan"),
    }
    return row, (policy, task, emp, poses)


def _update_differences(diff: dict, a, b) -> None:
    """Largest differences so far between two results of the same update: A_k of both DS
    (relative to the largest entry), P of both (absolute; trace 1 / the carried chart P),
    the certificate's LMI eigenvalues and sampled Vdot maxima (relative)."""
    pa, pb = a.policy, b.policy
    for part in ("position", "orientation"):
        Aa, Ab = np.asarray(getattr(pa, part).A), np.asarray(getattr(pb, part).A)
        diff["A"] = max(diff["A"], float(np.abs(Aa - Ab).max() / np.abs(Ab).max()))
        Pa, Pb = np.asarray(getattr(pa, part).P), np.asarray(getattr(pb, part).P)
        diff["P"] = max(diff["P"], float(np.abs(Pa - Pb).max()))
    ca, cb = a.report.certificate, b.report.certificate
    for key, xa, xb in (
        ("lmi", ca.position_lmi, cb.position_lmi),
        ("lmi", ca.orientation_lmi, cb.orientation_lmi),
        ("vdot", ca.position_vdot_max, cb.position_vdot_max),
        ("vdot", ca.orientation_vdot_max, cb.orientation_vdot_max),
    ):
        xa, xb = np.asarray(xa, dtype=float), np.asarray(xb, dtype=float)
        diff[key] = max(diff[key], float(np.abs(xa - xb).max() / np.abs(xb).max()))


#: Object moves of the morph figure: (object, translation [m], yaw [deg], tilt about x [deg]).
PLOT_CASES = (
    ("end object moved +15 cm in y, yawed 45 deg", (("end_object", (0.0, 0.15, 0.05), 45.0, 0.0),)),
    ("start object moved and yawed -30 deg", (("start_object", (-0.1, -0.12, 0.08), -30.0, 0.0),)),
    (
        "both moved; end yawed -60, tilted 20 deg",
        (
            ("end_object", (0.1, -0.1, 0.0), -60.0, 20.0),
            ("start_object", (0.05, 0.15, -0.05), 30.0, 0.0),
        ),
    ),
)


def _moved(pose: np.ndarray, t, yaw_deg: float, tilt_deg: float) -> np.ndarray:
    dq = quat_multiply(
        quaternion_from_rotvec([np.deg2rad(tilt_deg), 0.0, 0.0]),
        quaternion_from_rotvec([0.0, 0.0, np.deg2rad(yaw_deg)]),
    )
    q = quat_multiply(dq, pose[3:])
    return np.concatenate([pose[:3] + np.asarray(t, dtype=float), q / np.linalg.norm(q)])


def plot_morph(demo, policy, task, emp, path: Path) -> None:
    """Nominal and three adapted rollouts with their Gaussians (1.5 sigma) and object frames."""
    from matplotlib.figure import Figure

    from emp_core.plotting import draw_frame_3d, draw_gaussians_3d

    nominal = {k: np.asarray(v) for k, v in task.nominal_object_poses.items()}
    cases = [("nominal", nominal)]
    for title, moves in PLOT_CASES:
        obj = dict(nominal)
        for name, t, yaw, tilt in moves:
            obj[name] = _moved(nominal[name], t, yaw, tilt)
        cases.append((title, obj))
    runs = []
    for title, obj in cases:
        res = emp.adapt(obj)
        pol = res.policy if res.report.ok else policy
        start = res.report.start_pose if res.report.ok else np.asarray(demo.poses[0])
        runs.append((title, obj, res, pol, pol.rollout(start, dt=0.01, max_steps=4000)))
    allp = np.vstack([r[4].poses[:, :3] for r in runs] + [np.asarray(demo.positions)])
    c, rad = allp.mean(axis=0), 0.55 * np.max(np.ptp(allp, axis=0))
    fig = Figure(figsize=(13, 11))
    for i, (title, obj, res, pol, roll) in enumerate(runs):
        ax = fig.add_subplot(2, 2, i + 1, projection="3d")
        ax.plot(*np.asarray(demo.positions).T, color="0.55", lw=1.2, ls="--", label="demonstration")
        ax.plot(*roll.poses[:, :3].T, color="tab:blue", lw=2.2, label="rollout of the policy")
        draw_gaussians_3d(
            ax,
            pol.position.mixture,
            n_sigma=1.5,
            color="tab:orange",
            alpha=0.3,
            label="Gaussians (1.5 sigma)",
        )
        for name, pose in obj.items():
            draw_frame_3d(ax, pose, length=0.07, label=name.replace("_object", ""))
        sub = (
            ""
            if i == 0
            else (
                f"\nshape error {res.report.shape_error:.2f}, "
                f"adapt {res.report.latency_s * 1e3:.1f} ms"
            )
        )
        ax.set_title(title + sub, fontsize=10)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.set_xlim(c[0] - rad, c[0] + rad)
        ax.set_ylim(c[1] - rad, c[1] + rad)
        ax.set_zlim(c[2] - rad, c[2] + rad)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=28, azim=-60)
        if i == 0:
            ax.legend(fontsize=8, loc="upper left")
    fig.suptitle(
        f"Elastic Motion Policy (K={policy.n_components}): the Gaussians and the path morph with "
        "the start and end object frames (RGB axes)",
        fontsize=11,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--datasets",
        default=None,
        help="data-set folder holding se3_demos/ (default: $EMP_DATASETS, else the repository's data/)",
    )
    ap.add_argument("--poses", type=int, default=200)
    ap.add_argument("--reference-poses", type=int, default=20)
    ap.add_argument("--ks", type=int, nargs="*", default=list(KS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--passes", type=int, default=PASSES,
                    help="times the poses are run (best: per pose the least CPU time)")
    ap.add_argument("--out", default="benchmarks/results")
    args = ap.parse_args(argv)
    if args.passes < 1:
        ap.error("--passes must be at least 1")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    demo, source = load_book_placing(args.datasets)
    print(f"demonstration: {source} ({demo.n_samples} samples)")
    results, keep = {}, None
    load0 = os.getloadavg()
    print(f"load average (1, 5, 15 min): {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}")
    print(f"solvers: {'compiled kernels (numba)' if ipm_kernels.AVAILABLE else 'numpy'}")
    print(f"{args.passes} passes over the poses; best = per pose the least CPU time of the "
          f"passes; goal: best CPU p99 <= {GOAL_P99_MS:g} ms for K <= 12")
    print(
        f"{'K':>3} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8} {'cpu p50':>8} {'cpu p99':>8}"
        f" {'best p50':>8} {'best p99':>8} {'np cpu50':>8} {'np cpu99':>8} {'np best50':>9}"
        f" {'np best99':>9} {'x np99':>6} {'ref p50':>9} {'x':>6} {'det.':>4} {'goal':>4}"
        f"  stage p50 [ms]"
    )
    for K in args.ks:
        row, ctx = bench_k(demo, K, args.poses, args.reference_poses, args.seed + K, args.passes)
        if K <= 12:
            row["goal_met_cpu_best_p99"] = bool(row["cpu_best_p99_ms"] <= GOAL_P99_MS)
            row["goal_met_cpu_p99"] = bool(row["cpu_p99_ms"] <= GOAL_P99_MS)
        results[str(K)] = row
        goal = "-" if K > 12 else ("ok" if row["goal_met_cpu_best_p99"] else "over")
        st = " ".join(f"{k}={v:.2f}" for k, v in row["stage_p50_ms"].items())
        print(
            f"{K:>3} {row['p50_ms']:8.2f} {row['p99_ms']:8.2f} {row['max_ms']:8.2f} "
            f"{row['cpu_p50_ms']:8.2f} {row['cpu_p99_ms']:8.2f} "
            f"{row['cpu_best_p50_ms']:8.2f} {row['cpu_best_p99_ms']:8.2f} "
            f"{row['numpy_cpu_p50_ms']:8.2f} {row['numpy_cpu_p99_ms']:8.2f} "
            f"{row['numpy_cpu_best_p50_ms']:9.2f} {row['numpy_cpu_best_p99_ms']:9.2f} "
            f"{row['numpy_over_default_cpu_p99']:6.2f} "
            f"{row['reference_p50_ms']:9.1f} "
            f"{row['speedup_p50']:6.0f} {'yes' if row['deterministic_passes'] else 'NO':>4} "
            f"{goal:>4}  {st}  "
            f"(ok {row['n_ok']}/{row['n_poses']}, "
            f"ref ok {row['n_reference_ok']}/{row['n_reference']})"
        )
        d = row["max_rel_diff_vs_numpy"]
        print(
            f"    vs numpy: max rel |dA| {d['A']:.2g}, max |dP| {d['P']:.2g}, "
            f"certificate LMI {d['lmi']:.2g}, Vdot {d['vdot']:.2g}"
        )
        if keep is None or K == 8:
            keep = ctx
    load = os.getloadavg()
    print(f"load average (1, 5, 15 min): {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    for row in results.values():
        row["load_average_1_5_15_start"] = [round(v, 2) for v in load0]
        row["load_average_1_5_15"] = [round(v, 2) for v in load]
        row["openblas_threads"] = os.environ.get("OPENBLAS_NUM_THREADS")
    (out / "emp_update.json").write_text(json.dumps(results, indent=2))
    policy, task, emp, _ = keep
    plot_morph(demo, policy, task, emp, out / "emp_morph.png")
    print(f"wrote {out / 'emp_update.json'} and {out / 'emp_morph.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
