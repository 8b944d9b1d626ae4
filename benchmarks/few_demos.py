"""Learning from 1 vs 2 demonstrations: what the second one buys on the demonstrations left out.

Run: ``python -m benchmarks.few_demos [--quick] [--files book_placing,...] [--out PATH]``

Data: the shared se3_demos files (``$EMP_SHARED_DATASETS`` or ``../shared/datasets``, else
the repository's ``data/``): ``book_placing.h5`` (5 demonstrations), ``bottle2shelf.npy``
and ``pouring_clfd.npy`` (9 each; the first 5 are used, so every file runs the same
protocol), preprocessed as ``emp-learn`` does (:func:`emp_core.tasks.learning.load_demos`).

Protocol, per file with demonstrations 0..4:

* "from 1": a policy from demonstration i alone, i = 0..4;
* "from 2": a policy from demonstrations i and i+1 (mod 5), i = 0..4 (five pairs);

each learned as ``emp-learn`` learns (:func:`emp_core.ds.reproduction.fit_reproducing`:
K by reproduction of its own demonstrations). Evaluated on every demonstration the policy
did NOT see (4 per single policy, 3 per pair; as recorded, not aligned):

* path: the rollout from that demonstration's own start (Euler, dt 10 ms, speed saturated at
  0.25 m/s as the policy node) against its recorded path, nearest-sample distance: the
  mean and the largest [cm]; "within tol" is the share with the largest distance within
  that demonstration's reproduction tolerance ``max(1 cm, 2 % of its path)``; "goal gap"
  the distance of the left-out demonstration's own end from the policy's goal [cm] (a
  rollout ends at the policy's goal, so the largest distance is at least this);
* convergence: 20 perturbed starts per policy (left-out starts, cycled, moved by N(0, 5 cm)
  per axis and turned by N(0, 15 deg) per axis, seeded), the share that converges (1 mm,
  0.5 deg) within 60 s of simulated time, and their median convergence time [s].

The morph: for the first single policy and the first pair of each file, 20 elastic updates
(:class:`emp_core.adapt.elastic.ElasticMotionPolicy`, the goal object moved by N(0, 5 cm)
and turned about z by N(0, 0.3 rad), seeded), interleaved with the same updates of the pair
fitted at the single policy's K (the latency at equal K) and of that policy re-learning
from as many samples as the single one (``max_samples``: the per-sample stages at equal
N). The table gives K, the samples used N, the share that certified, and the median update
latency [ms] with its ratio to the single policy's.

LASA: the all-trajectories protocol of Table I (the 7 trajectories of a motion at once)
is :mod:`benchmarks.lasa_table1`; its numbers are copied from
``benchmarks/results/lasa_table1.json`` into the output (not re-run here).

Writes ``--out`` (default ``benchmarks/results/few_demos.json``): ``{"files": {file: {"from_1":
{...}, "from_2": {...}, "morph": {...}}}, "lasa_table1": {...}, "meta": {...}}``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

from emp_core.data.demo_set import split_stacked  # noqa: E402
from emp_core.ds.reproduction import (  # noqa: E402
    DEFAULT_MAX_SPEED,
    fit_reproducing,
    reproduction_tolerance,
)
from emp_core.geometry.rotations import quat_multiply, quaternion_from_rotvec  # noqa: E402

FILES = {
    "book_placing": "book_placing.h5",
    "bottle2shelf": "bottle2shelf.npy",
    "pouring_clfd": "pouring_clfd.npy",
}
N_DEMOS = 5
N_PERTURBED = 20
N_UPDATES = 20
DT = 0.01
MAX_TIME_S = 60.0


def _shared_dir() -> Path:
    env = os.environ.get("EMP_SHARED_DATASETS")
    cands = [Path(env)] if env else []
    cands += [Path.cwd().parent / "shared" / "datasets", Path.cwd() / "data"]
    for c in cands:
        if (c / "se3_demos").is_dir():
            return c / "se3_demos"
    raise SystemExit(f"no se3_demos folder in {[str(c) for c in cands]}")


def _path_distances(policy, demo) -> tuple[float, float, bool]:
    """(mean [m], max [m], within tolerance) of the rollout from demo's start to its path."""
    duration = float(demo.t[-1] - demo.t[0])
    r = policy.rollout(
        np.asarray(demo.poses[0]), dt=DT, max_steps=max(2000, int(20 * duration / DT)),
        max_speed=DEFAULT_MAX_SPEED,
    )  # fmt: skip
    dist, _ = cKDTree(np.asarray(demo.positions)).query(np.asarray(r.poses)[:, :3])
    return float(np.mean(dist)), float(np.max(dist)), bool(
        np.max(dist) <= reproduction_tolerance(demo)
    )


def _perturbed(policy, starts, rng) -> tuple[float, float]:
    ok, times = 0, []
    for i in range(N_PERTURBED):
        p = np.array(starts[i % len(starts)], dtype=float)
        p[:3] += rng.normal(0.0, 0.05, 3)
        p[3:] = quat_multiply(quaternion_from_rotvec(rng.normal(0.0, np.deg2rad(15.0), 3)), p[3:])
        r = policy.rollout(p, dt=DT, max_steps=int(MAX_TIME_S / DT), max_speed=DEFAULT_MAX_SPEED)
        if r.converged:
            ok += 1
            times.append(float(r.t[-1]))
    return ok / N_PERTURBED, float(np.median(times)) if times else float("nan")


def _evaluate(policy, left_out, rng) -> dict:
    rows = [_path_distances(policy, d) for d in left_out]
    conv, t_conv = _perturbed(policy, [d.poses[0] for d in left_out], rng)
    goal = np.asarray(policy.position.attractor)
    return {
        "goal_gap_cm": [100 * float(np.linalg.norm(d.positions[-1] - goal)) for d in left_out],
        "mean_cm": [100 * r[0] for r in rows],
        "max_cm": [100 * r[1] for r in rows],
        "within_tol": [r[2] for r in rows],
        "converged": conv,
        "convergence_time_s": t_conv,
    }


def _summary(evals: list[dict], ks: list[int], fit_s: list[float], ok: list[bool]) -> dict:
    mean = [v for e in evals for v in e["mean_cm"]]
    mx = [v for e in evals for v in e["max_cm"]]
    within = [v for e in evals for v in e["within_tol"]]
    return {
        "n_policies": len(evals),
        "n_left_out_evaluations": len(mean),
        "path_mean_cm": float(np.mean(mean)),
        "path_max_cm_median": float(np.median(mx)),
        "path_max_cm_worst": float(np.max(mx)),
        "goal_gap_cm_median": float(np.median([v for e in evals for v in e["goal_gap_cm"]])),
        "within_tolerance_pct": 100.0 * float(np.mean(within)),
        "perturbed_converged_pct": 100.0 * float(np.mean([e["converged"] for e in evals])),
        "perturbed_convergence_time_s": float(np.nanmedian([e["convergence_time_s"]
                                                            for e in evals])),
        "K": ks,
        "own_reproduction_ok": ok,
        "fit_time_s_median": float(np.median(fit_s)),
        "per_policy": evals,
    }


def _adapter(policy, labels, demos, **options):
    from emp_core.adapt.elastic import ElasticMotionPolicy
    from emp_core.data.demo_set import make_demo_set
    from emp_core.tasks.task import task_from_demo

    stacked = make_demo_set(demos).stacked()
    goal = np.asarray(policy.attractor_pose)
    obj = np.concatenate([goal[:3], [0.0, 0.0, 0.0, 1.0]])
    task = task_from_demo(stacked, {"goal": obj}, end_object="goal", end_pose=goal)
    emp = ElasticMotionPolicy(policy, stacked, task, labels=labels, **options)
    info = {"K": policy.n_components, "n_samples": stacked.n_samples,
            "n_demos": len(split_stacked(stacked)),
            "max_samples": options.get("max_samples")}
    return emp, obj, info


def _morph(adapters: dict, seed: int) -> dict:
    """N_UPDATES elastic updates of each adapter, interleaved (the same moves, one adapter
    after the other for each move, so that a change of the machine's load hits all alike)."""
    rng = np.random.default_rng(seed)
    lat: dict = {k: [] for k in adapters}
    ok = dict.fromkeys(adapters, 0)
    for _ in range(N_UPDATES):
        dx = rng.normal(0.0, 0.05, 3)
        dq = quaternion_from_rotvec([0.0, 0.0, rng.normal(0.0, 0.3)])
        for k, (emp, obj, _) in adapters.items():
            o = obj.copy()
            o[:3] += dx
            o[3:] = quat_multiply(dq, o[3:])
            res = emp.adapt({"goal": o})
            ok[k] += int(res.report.ok)
            lat[k].append(res.report.latency_s)
    ref = 1e3 * float(np.median(lat["from_1"]))
    out = {}
    for k, (_, _, info) in adapters.items():
        ms = 1e3 * float(np.median(lat[k]))
        out[k] = {**info, "certified_pct": 100.0 * ok[k] / N_UPDATES, "latency_ms_median": ms,
                  "latency_ratio_to_single": ms / ref}
    return out


def bench_file(name: str, path: Path, log) -> dict:
    from emp_core.tasks.learning import load_demos

    demos = load_demos([str(path)], list(range(1, N_DEMOS + 1)))
    rng = np.random.default_rng(0)
    out: dict = {"n_demos": len(demos), "names": [d.name for d in demos]}
    first = {}
    for tag, groups in (
        ("from_1", [[i] for i in range(N_DEMOS)]),
        ("from_2", [[i, (i + 1) % N_DEMOS] for i in range(N_DEMOS)]),
    ):
        evals, ks, fit_s, ok = [], [], [], []
        for g in groups:
            t0 = time.perf_counter()
            policy, report = fit_reproducing([demos[i] for i in g])
            fit_s.append(time.perf_counter() - t0)
            ks.append(policy.n_components)
            ok.append(bool(report.ok))
            left = [d for i, d in enumerate(demos) if i not in g]
            evals.append(_evaluate(policy, left, rng))
            evals[-1]["trained_on"] = [demos[i].name for i in g]
            first.setdefault(tag, (policy, report.labels, [demos[i] for i in g]))
            log(f"  {name} {tag} {g}: K={policy.n_components} own ok={report.ok} "
                f"left-out mean {np.mean(evals[-1]['mean_cm']):.2f} cm, max "
                f"{np.max(evals[-1]['max_cm']):.2f} cm, perturbed {evals[-1]['converged']:.2f}")
        out[tag] = _summary(evals, ks, fit_s, ok)
    from emp_core.ds.policy import Se3Policy

    single = _adapter(*first["from_1"])
    pair = first["from_2"][2]
    same_k = Se3Policy.fit_with_labels(pair, n_components=single[2]["K"])
    adapters = {
        "from_1": single,
        "from_2": _adapter(*first["from_2"]),
        "from_2_same_K": _adapter(same_k[0], same_k[1], pair),
        "from_2_same_K_capped": _adapter(same_k[0], same_k[1], pair,
                                         max_samples=single[2]["n_samples"]),
    }
    out["morph"] = _morph(adapters, seed=1)
    return out


def _table(res: dict) -> str:
    lines = [
        f"{'file':14s} {'demos':>5s} {'mean cm':>8s} {'max cm':>7s} {'worst':>6s} "
        f"{'gap cm':>6s} {'in tol %':>8s} {'conv %':>7s} {'t_conv s':>8s} {'K':>12s}"
    ]
    for f, r in res.items():
        for tag in ("from_1", "from_2"):
            s = r[tag]
            lines.append(
                f"{f:14s} {tag[-1]:>5s} {s['path_mean_cm']:8.2f} {s['path_max_cm_median']:7.2f} "
                f"{s['path_max_cm_worst']:6.2f} {s['goal_gap_cm_median']:6.2f} "
                f"{s['within_tolerance_pct']:8.1f} "
                f"{s['perturbed_converged_pct']:7.1f} {s['perturbed_convergence_time_s']:8.2f} "
                f"{','.join(map(str, s['K'])):>12s}"
            )
    lines.append("")
    lines.append(f"{'morph':14s} {'demos':>5s} {'K':>3s} {'N':>5s} {'cert %':>7s} {'ms':>7s} "
                 f"{'ratio':>6s}")
    for f, r in res.items():
        for tag, m in r["morph"].items():
            used = m["n_samples"] if m["max_samples"] is None else m["max_samples"]
            lines.append(f"{f:14s} {m['n_demos']:>5d} {m['K']:3d} {used:5d} "
                         f"{m['certified_pct']:7.1f} {m['latency_ms_median']:7.2f} "
                         f"{m['latency_ratio_to_single']:6.2f}  {tag}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="book_placing only")
    ap.add_argument("--files", default=None, help="comma-separated subset of " + ",".join(FILES))
    ap.add_argument("--out", default="benchmarks/results/few_demos.json")
    args = ap.parse_args(argv)
    root = _shared_dir()
    names = list(FILES) if args.files is None else args.files.split(",")
    if args.quick:
        names = ["book_placing"]
    t0 = time.perf_counter()
    res = {n: bench_file(n, root / FILES[n], print) for n in names}
    print(_table(res))
    lasa = Path("benchmarks/results/lasa_table1.json")
    lasa_part = None
    if lasa.is_file():
        d = json.loads(lasa.read_text())
        lasa_part = {
            "source": str(lasa),
            "single": d.get("single"),
            "all": d.get("all"),
            "paper": d.get("paper"),
        }
    out = {
        "files": res,
        "lasa_table1": lasa_part,
        "meta": {
            "data": str(root),
            "n_demos": N_DEMOS,
            "n_perturbed": N_PERTURBED,
            "n_updates": N_UPDATES,
            "wall_s": time.perf_counter() - t0,
            "argv": argv,
        },
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1, default=float))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
