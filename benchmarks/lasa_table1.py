"""Table I of the Elastic Motion Policy paper on the 30 LASA motions: P-QLF time and violations.

Run: ``python -m benchmarks.lasa_table1 [--quick] [--datasets DIR] [--repeat 3] [--out PATH]``

Protocols (LASA handwriting set, 30 motions x 7 trajectories x 1000 samples, positions
[m] and velocities [m/s] from :func:`emp_core.data.datasets.load_lasa`):

* ``single``: 10 random single trajectories per motion (``numpy.random.default_rng(seed)``
  draws 10 of the 7 indices with replacement, seed 0), 300 runs;
* ``all``: the 7 trajectories of a motion stacked, 30 runs.

Per run, the attractor is the mean of the last samples (the origin) and the data are the
run's samples relative to it. Methods (:mod:`emp_core.ds.lyapunov`):

* (a) ``baseline``: the non-convex P-QLF (:func:`fit_p_baseline`, SLSQP);
* (b) ``convex``: :func:`fit_p_convex` with its defaults (normalized hinge, margin 0.05,
  one reweighting, trace P = 1, P >= 0.01 I);
* (c) ``gmm``: :func:`fit_p_gmm` (normalized hinge, margin 0.1) on the means of the
  Gaussians of :func:`emp_core.ds.gmm.fit_damm` (clustering not timed) and the mean velocity
  of the samples each Gaussian owns.

Time = the P optimisation alone (wall clock, best of ``--repeat`` calls per run to
suppress scheduler noise on a shared machine), reported as the median over runs.
Violation = share of the run's samples with ``2 xdot^T P (x - x*) >= 0`` (samples with
zero velocity or at the attractor excluded, see :func:`violation_rate`), averaged over the
runs. The same run times the plain cvxpy (Clarabel) formulation of (b) and (c) -- the same
problems, stated in cvxpy -- as the in-run reference, and also the published convex
formulation (uniform weights, no margin, no reweighting; true eigenvalue bound) with both
solvers.

Also: the per-call time of :func:`emp_core.ds.lmi.fit_lpv_matrices` for K = 4, 8, 12, 20 on
the book-placing SE(3) demonstration (200 samples, d = 3, position P and P = I) and the
learning time of that demonstration split by stage (clustering, P, position A_k,
orientation DS).

``OPENBLAS_NUM_THREADS`` is set to 1 unless already set: the solvers do many small dense
operations, for which a multi-threaded BLAS is slower on a busy 2-core machine.

Writes ``--out`` (default ``benchmarks/results/lasa_table1.json``): ``{"single": {method:
{"time_s", "violation_pct"}}, "all": {...}, "reference_cvxpy": {"single": {...}, "all":
{...}}, "published_formulation": {...}, "paper": {...}, "lmi_fit_times_ms": {...},
"se3_stage_times_s": {...}, "meta": {...}}``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from emp_core.data.datasets import (  # noqa: E402
    find_datasets_dir,
    lasa_motion_names,
    load_lasa,
    require_datasets_dir,
)
from emp_core.ds.lyapunov import (  # noqa: E402
    fit_p_baseline,
    fit_p_convex,
    fit_p_convex_cvxpy,
    fit_p_gmm,
    fit_p_gmm_cvxpy,
    violation_rate,
)
from emp_core.exceptions import PolicyFileError  # noqa: E402

METHODS = ("baseline", "convex", "gmm")
#: Table I of the EMP paper: (median time [s], violation [%]).
PAPER = {
    "single": {"baseline": (0.332, 14.0), "convex": (0.038, 11.1), "gmm": (0.007, 15.1)},
    "all": {"baseline": (2.62, 14.9), "convex": (0.24, 12.3), "gmm": (0.09, 15.4)},
}
PLAIN = {"weighting": "uniform", "margin": 0.0, "reweight_iterations": 0}
N_SINGLE = 10


def timed(fn, repeat: int, *args, **kwargs):
    """(best wall time [s] over ``repeat`` calls of ``fn(*args, **kwargs)``, last result)."""
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        best = min(best, time.perf_counter() - t0)
    return best, out


def gmm_inputs(X_abs, V, tids, x_att):
    from emp_core.ds.gmm import fit_damm

    cl = fit_damm(X_abs, V, trajectory_ids=tids)
    lab = np.asarray(cl.labels)
    K = cl.n_components
    mean_v = np.stack([V[lab == k].mean(axis=0) for k in range(K)])
    return np.asarray(cl.mixture.means) - x_att, mean_v


def runs(names, datasets, protocol: str, seed: int):
    """Yield (motion, X_rel, V, X_abs, trajectory ids, attractor) for one protocol."""
    rng = np.random.default_rng(seed)
    for name in names:
        demos = load_lasa(name, datasets)
        if protocol == "single":
            groups = [[demos[int(j)]] for j in rng.integers(0, len(demos), N_SINGLE)]
        else:
            groups = [demos]
        for grp in groups:
            X = np.vstack([d.positions for d in grp])
            V = np.vstack([d.meta["velocities"] for d in grp])
            tids = np.concatenate([np.full(d.n_samples, i) for i, d in enumerate(grp)])
            x_att = np.mean([d.positions[-1] for d in grp], axis=0)
            yield name, X - x_att, V, X, tids, x_att, tuple(int(d.meta["index"]) for d in grp)


def bench_protocol(names, datasets, protocol: str, repeat: int, seed: int, log) -> dict:
    rec: dict[str, dict[str, list]] = {}

    def add(key, t, P, Xr, V):
        r = rec.setdefault(key, {"time_s": [], "violation": []})
        r["time_s"].append(t)
        r["violation"].append(violation_rate(P, Xr, V))

    cache: dict = {}
    n = 0
    for name, Xr, V, X, tids, x_att, key in runs(names, datasets, protocol, seed):
        t, P = timed(fit_p_baseline, repeat, Xr, V)
        add("baseline", t, P, Xr, V)
        t, P = timed(fit_p_convex, repeat, Xr, V)
        add("convex", t, P, Xr, V)
        t, P = timed(fit_p_convex_cvxpy, repeat, Xr, V)
        add("convex_cvxpy", t, P, Xr, V)
        t, P = timed(fit_p_convex, repeat, Xr, V, **PLAIN)
        add("convex_plain", t, P, Xr, V)
        t, P = timed(fit_p_convex_cvxpy, repeat, Xr, V, **PLAIN)
        add("convex_plain_cvxpy", t, P, Xr, V)
        ck = (name, key)
        if ck not in cache:
            cache[ck] = gmm_inputs(X, V, tids, x_att)
        mu, mv = cache[ck]
        t, P = timed(fit_p_gmm, repeat, mu, mv)
        add("gmm", t, P, Xr, V)
        t, P = timed(fit_p_gmm_cvxpy, repeat, mu, mv)
        add("gmm_cvxpy", t, P, Xr, V)
        t, P = timed(fit_p_gmm, repeat, mu, mv, **PLAIN)
        add("gmm_plain", t, P, Xr, V)
        n += 1
        if n % 30 == 0:
            log(f"  {protocol}: {n} runs")
    return {
        k: {
            "time_s": float(np.median(v["time_s"])),
            "time_s_p90": float(np.percentile(v["time_s"], 90)),
            "violation_pct": 100.0 * float(np.mean(v["violation"])),
            "n_runs": len(v["time_s"]),
        }
        for k, v in rec.items()
    }


def lmi_timing(datasets, Ks=(4, 8, 12, 20), n_calls: int = 40, n_samples: int = 200) -> dict:
    """Per-call time of fit_lpv_matrices on the book-placing demo (position P and P = I)."""
    from emp_core.data.datasets import load_demo
    from emp_core.data.preprocess import preprocess
    from emp_core.ds.gmm import fit_damm
    from emp_core.ds.lmi import fit_lpv_matrices

    d = find_datasets_dir(datasets)
    path = None if d is None else Path(d) / "se3_demos" / "book_placing.h5"
    if path is not None and path.is_file():
        demo, src = preprocess(load_demo(path, demo="demo_001")), f"{path.name} demo_001"
    else:
        from emp_core.data.synthetic import generate_demo

        demo, src = preprocess(generate_demo("book_placing", seed=0)), "generated book_placing"
    X = np.asarray(demo.positions)
    V = demo.velocities()
    out = {"source": src}
    idx = np.unique(np.round(np.linspace(0, X.shape[0] - 1, n_samples)).astype(int))
    for K in Ks:
        cl = fit_damm(X, V, n_components=K)
        x_att = X[-1]
        lab = np.asarray(cl.labels)
        mean_v = np.stack([V[lab == k].mean(axis=0) for k in range(K)])
        P = fit_p_gmm(np.asarray(cl.mixture.means) - x_att, mean_v)
        Xs, Vs = X[idx] - x_att, V[idx]
        G = cl.mixture.posterior(X[idx])
        row = {}
        rng = np.random.default_rng(K)
        for nm, PP in (("position_P", P), ("P_identity", np.eye(3))):
            A_prev = fit_lpv_matrices(Xs, Vs, G, PP)  # warm-up, and the warm start below
            wall, cpu, warm = [], [], []
            for _ in range(n_calls):
                t0, c0 = time.perf_counter(), time.process_time()
                fit_lpv_matrices(Xs, Vs, G, PP)
                wall.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
                # the elastic loop: a slightly different problem, warm-started
                Vp = Vs * (1.0 + 0.05 * rng.normal(size=Vs.shape))
                t0 = time.perf_counter()
                fit_lpv_matrices(Xs, Vp, G, PP, A0=A_prev)
                warm.append(time.perf_counter() - t0)
            wall, cpu, warm = (np.asarray(a) * 1e3 for a in (wall, cpu, warm))
            row[nm] = {
                "p50_ms": float(np.median(wall)),
                "p99_ms": float(np.percentile(wall, 99)),
                "min_ms": float(wall.min()),
                "cpu_p50_ms": float(np.median(cpu)),
                "warm_p50_ms": float(np.median(warm)),
                "warm_p99_ms": float(np.percentile(warm, 99)),
            }
        out[str(K)] = row
    return out


def se3_stage_times(datasets, repeat: int = 5) -> dict:
    """Learning time of the book-placing demo split by stage (best of ``repeat``)."""
    from emp_core.data.datasets import load_demo
    from emp_core.data.preprocess import preprocess
    from emp_core.ds.gmm import fit_damm
    from emp_core.ds.lmi import fit_lpv_matrices
    from emp_core.ds.quaternion_ds import fit_quaternion_ds

    d = find_datasets_dir(datasets)
    path = None if d is None else Path(d) / "se3_demos" / "book_placing.h5"
    if path is None or not path.is_file():
        return {}
    demo = preprocess(load_demo(path, demo="demo_001"))
    X = np.asarray(demo.positions)
    V = demo.velocities()
    x_att = X[-1]
    t_cl, cl = timed(fit_damm, repeat, X, V)
    lab = np.asarray(cl.labels)
    K = cl.n_components
    mean_v = np.stack([V[lab == k].mean(axis=0) for k in range(K)])
    t_p, P = timed(fit_p_gmm, repeat, np.asarray(cl.mixture.means) - x_att, mean_v)
    t_g, G = timed(cl.mixture.posterior, repeat, X)
    t_a, _ = timed(fit_lpv_matrices, repeat, X - x_att, V, G, P)
    t_o, _ = timed(fit_quaternion_ds, repeat, np.asarray(demo.quaternions), np.asarray(demo.t), lab)
    return {
        "demo": f"{path.name} demo_001",
        "n_samples": int(X.shape[0]),
        "K": int(K),
        "clustering": t_cl,
        "P_gmm": t_p,
        "posterior": t_g,
        "A_position": t_a,
        "orientation_ds": t_o,
        "total": t_cl + t_p + t_g + t_a + t_o,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="3 motions only")
    ap.add_argument(
        "--datasets",
        default=None,
        help="data-set folder holding lasa/ (default: $EMP_DATASETS, else the repository's data/)",
    )
    ap.add_argument("--repeat", type=int, default=3, help="calls per run; the best time is kept")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="benchmarks/results/lasa_table1.json")
    args = ap.parse_args(argv)

    try:
        root = require_datasets_dir(args.datasets)
    except PolicyFileError as exc:
        print(exc)
        return 2
    names = lasa_motion_names(root)
    if args.quick:
        names = names[:3]
    t_start = time.perf_counter()
    log = print
    res = {}
    for protocol in ("single", "all"):
        log(f"{protocol}: {len(names)} motions")
        res[protocol] = bench_protocol(names, root, protocol, args.repeat, args.seed, log)

    out = {
        "single": {
            m: {k: res["single"][m][k] for k in ("time_s", "violation_pct")} for m in METHODS
        },
        "all": {m: {k: res["all"][m][k] for k in ("time_s", "violation_pct")} for m in METHODS},
        "reference_cvxpy": {
            p: {
                m: {k: res[p][f"{m}_cvxpy"][k] for k in ("time_s", "violation_pct")}
                for m in ("convex", "gmm")
            }
            for p in ("single", "all")
        },
        "published_formulation": {
            p: {
                k: {q: res[p][k][q] for q in ("time_s", "violation_pct")}
                for k in ("convex_plain", "convex_plain_cvxpy", "gmm_plain")
            }
            for p in ("single", "all")
        },
        "details": res,
        "paper": {
            p: {m: {"time_s": v[0], "violation_pct": v[1]} for m, v in r.items()}
            for p, r in PAPER.items()
        },
    }

    print()
    print("Table I (LASA, P-QLF): median time of the P optimisation and violations")
    print(
        f"{'':10s}{'method':10s}{'ours time':>12s}{'viol %':>9s}  |"
        f"{'paper time':>11s}{'viol %':>8s}  |{'cvxpy time':>11s}{'viol %':>8s}{'ours/cvxpy':>11s}"
    )
    for p in ("single", "all"):
        for m in METHODS:
            r = res[p][m]
            pt, pv = PAPER[p][m]
            line = f"{p:10s}{m:10s}{r['time_s']:12.4f}{r['violation_pct']:9.2f}  |"
            line += f"{pt:11.3f}{pv:8.1f}  |"
            if m != "baseline":
                c = res[p][f"{m}_cvxpy"]
                line += (
                    f"{c['time_s']:11.4f}{c['violation_pct']:8.2f}{r['time_s'] / c['time_s']:11.3f}"
                )
            print(line)
    print("published convex formulation (uniform, no margin, no reweighting; true eigen bound):")
    for p in ("single", "all"):
        a, c, g = res[p]["convex_plain"], res[p]["convex_plain_cvxpy"], res[p]["gmm_plain"]
        print(
            f"  {p:7s} convex ours {a['time_s']:.4f} s / {a['violation_pct']:.2f} %,"
            f" cvxpy {c['time_s']:.4f} s / {c['violation_pct']:.2f} %;"
            f" gmm ours {g['time_s']:.5f} s / {g['violation_pct']:.2f} %"
        )

    se3 = se3_stage_times(root)
    out["se3_stage_times_s"] = se3
    if se3:
        print(
            f"\nSE(3) learning time by stage ({se3['demo']}, N={se3['n_samples']}, K={se3['K']}):"
        )
        for k in ("clustering", "P_gmm", "posterior", "A_position", "orientation_ds", "total"):
            print(f"  {k:15s}{se3[k] * 1e3:9.2f} ms")
    lt = lmi_timing(root)
    out["lmi_fit_times_ms"] = lt
    print(
        f"\nfit_lpv_matrices per call ({lt['source']}, N=200, d=3) [ms] (wall p50/p99, CPU p50;"
        " warm: A0 = previous solution, velocities perturbed by 5 %):"
    )
    for K in (4, 8, 12, 20):
        for nm in ("position_P", "P_identity"):
            r = lt[str(K)][nm]
            print(
                f"  K={K:2d} {nm:10s}: p50 {r['p50_ms']:6.2f} p99 {r['p99_ms']:6.2f}"
                f" cpu {r['cpu_p50_ms']:6.2f} | warm p50 {r['warm_p50_ms']:6.2f}"
                f" p99 {r['warm_p99_ms']:6.2f}"
            )
    elapsed = time.perf_counter() - t_start
    try:
        load = os.getloadavg()
    except OSError:  # pragma: no cover
        load = (float("nan"),) * 3
    out["meta"] = {
        "motions": names,
        "n_single_per_motion": N_SINGLE,
        "repeat": args.repeat,
        "seed": args.seed,
        "elapsed_s": elapsed,
        "load_average": list(load),
        "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
    }
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2))
    print(f"\nwrote {path} ({elapsed:.0f} s, load average {load[0]:.1f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
