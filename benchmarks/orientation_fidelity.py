"""Orientation fidelity of the learned policies on the real SE(3) demonstrations (issue 20).

Run: ``python -m benchmarks.orientation_fidelity [--datasets DIR] [--starts 20] [--seed 0]``

For every demonstration of ``se3_demos`` (:mod:`emp_core.data.datasets`, preprocessed), three
policies are learned in the same run:

* ``emp``: :meth:`~emp_core.ds.policy.Se3Policy.fit` with its defaults (orientation P-QLF,
  certified rates 1/T and 0.1/T from the demo's duration T);
* ``reproducing``: :func:`~emp_core.ds.reproduction.fit_reproducing` (what the CLI learners use:
  the automatic K, then larger K and the fallback options until path, orientation lag and
  arrival time pass);
* ``fixed_v``: the paper's option as the reference, ``orientation_p_method="identity"``
  (``V = z^T z``) and both rates 0 (the LMI margin only), automatic K.

Per policy: the orientation error [deg] to its goal at the demo's end time of the rollout
from the demo's start (Euler, dt 0.01 s, speed saturated at 0.25 m/s as the reproduction
check), the arrival time over the demo's duration
(:func:`~emp_core.ds.reproduction.reproduction_measures`: within the path tolerance and 5 deg,
and staying there), the certified rates (:func:`~emp_core.ds.certificate.certify`), and
``--starts`` perturbed starts (seeded; each axis of the position within +-5 cm, a rotation of
up to 20 deg about a random axis) rolled out for up to ``HORIZON_S`` (60 s): how many end
within 1 cm and 5 deg, their largest final orientation error and their arrival times over the
demo's duration (median, max).

Besides the real demonstrations, ``turn_away`` is the issue's plate-like case, generated
(:func:`emp_core.data.synthetic.turn_away_carry`: the angle to the goal grows from 93 to 99 deg
before it falls; 6 s); it runs without the data sets.

Morphs at object yaws. For the ``reproducing`` policy of each demonstration, the elastic
policy (:class:`~emp_core.adapt.elastic.ElasticMotionPolicy`; the start object at the demo's
start, the end object at its goal) is adapted to the end object turned by each of
:data:`MORPH_YAWS_DEG` about the vertical through the goal (the start unchanged), and the
adapted policy is rolled out from the demo's start as above: its orientation error to the
moved goal at the demo's end time and its arrival time over the demo's duration (within
1 cm and 5 deg, staying; the rollout runs up to ``HORIZON_S``).

Writes ``benchmarks/results/orientation_fidelity.json`` (``--out``).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from benchmarks.emp_update import make_task  # noqa: E402
from emp_core.adapt.elastic import ElasticMotionPolicy  # noqa: E402
from emp_core.data.datasets import find_datasets_dir, load_demo  # noqa: E402
from emp_core.data.preprocess import preprocess  # noqa: E402
from emp_core.data.synthetic import turn_away_carry  # noqa: E402
from emp_core.ds.certificate import certify  # noqa: E402
from emp_core.ds.policy import Se3Policy  # noqa: E402
from emp_core.ds.reproduction import (  # noqa: E402
    DEFAULT_MAX_SPEED,
    fit_reproducing,
    reproduction_measures,
)
from emp_core.geometry.rotations import quat_multiply, quaternion_distance, quaternion_from_rotvec  # noqa: E402

DEMO_FILES = ("book_placing.h5", "umi_traj1.npy", "pouring_clfd.npy", "bottle2shelf.npy")
DT = 0.01
#: Rollout horizon [s] of the perturbed starts.
HORIZON_S = 60.0
#: Perturbation of the starts: position per axis [m], rotation angle [deg].
START_POS_M = 0.05
START_ROT_DEG = 20.0
#: A perturbed start has converged when its final errors are below these.
CONVERGED_M = 0.01
CONVERGED_DEG = 5.0
#: Yaws [deg] of the end object in the morph measurement (the issue's slow cases: -20 to -45).
MORPH_YAWS_DEG = (-45.0, -35.0, -30.0, -25.0, -20.0, -10.0, 10.0, 20.0, 30.0, 45.0)
FIXED_V = {"orientation_p_method": "identity", "rate_per_duration": 0.0,
           "position_rate_per_duration": 0.0}  # fmt: skip


def perturbed_starts(start: np.ndarray, n: int, seed: int) -> list[np.ndarray]:
    """``n`` poses (7,) around ``start``: uniform +-START_POS_M per axis, a rotation of
    uniform 0..START_ROT_DEG about a uniformly random axis (base frame), seeded."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        dq = quaternion_from_rotvec(np.deg2rad(rng.uniform(0.0, START_ROT_DEG)) * axis)
        q = quat_multiply(dq, start[3:])
        out.append(np.concatenate([start[:3] + rng.uniform(-START_POS_M, START_POS_M, 3),
                                   q / np.linalg.norm(q)]))  # fmt: skip
    return out


def _arrival(poses: np.ndarray, x_goal, q_goal) -> tuple[float, float, float]:
    """(arrival time [s] within CONVERGED_M / CONVERGED_DEG and staying, final position error
    [m], final orientation error [deg]); inf if not arrived at the end."""
    pe = np.linalg.norm(poses[:, :3] - x_goal, axis=1)
    oe = np.rad2deg(quaternion_distance(poses[:, 3:], q_goal))
    out = np.flatnonzero((pe > CONVERGED_M) | (oe > CONVERGED_DEG))
    if out.size == 0:
        t = 0.0
    elif out[-1] == poses.shape[0] - 1:
        t = float("inf")
    else:
        t = float(out[-1] + 1) * DT
    return t, float(pe[-1]), float(oe[-1])


def measure(policy: Se3Policy, demo, starts: list[np.ndarray]) -> dict:
    T = float(demo.duration)
    x_goal = np.asarray(policy.position.attractor)
    q_goal = np.asarray(policy.orientation.attractor)
    roll = policy.rollout(np.asarray(demo.poses[0]), dt=DT, max_steps=int(HORIZON_S / DT),
                          max_speed=DEFAULT_MAX_SPEED)  # fmt: skip
    n_end = min(int(round(T / DT)), roll.poses.shape[0] - 1)
    err_end = float(np.rad2deg(quaternion_distance(roll.poses[n_end, 3:], q_goal)))
    demo_err_end = float(np.rad2deg(quaternion_distance(demo.quaternions[-1], q_goal)))
    m = reproduction_measures(policy, demo)
    cert = certify(policy)
    arr, fin_p, fin_o = [], [], []
    for s in starts:
        r = policy.rollout(s, dt=DT, max_steps=int(HORIZON_S / DT), max_speed=DEFAULT_MAX_SPEED)
        t, p, o = _arrival(np.asarray(r.poses), x_goal, q_goal)
        arr.append(t / T)
        fin_p.append(p)
        fin_o.append(o)
    arr_a = np.asarray(arr)
    ok = np.isfinite(arr_a)
    return {
        "n_components": policy.n_components,
        "orientation_error_at_demo_end_deg": err_end,
        "demo_orientation_error_at_end_deg": demo_err_end,
        "position_error_at_demo_end_m": float(np.linalg.norm(roll.poses[n_end, :3] - x_goal)),
        "arrival_over_duration": m.arrival_ratio,
        "path_deviation_m": m.deviation_m,
        "orientation_lag_deg": float(np.rad2deg(m.orientation_lag_rad)),
        "certified": bool(cert.ok),
        "position_rate": cert.position_rate,
        "orientation_rate": cert.orientation_rate,
        "position_rate_required": cert.position_rate_required,
        "orientation_rate_required": cert.orientation_rate_required,
        "orientation_lmi_max": float(np.max(cert.orientation_lmi)),
        "perturbed_converged": int(ok.sum()),
        "perturbed_n": len(starts),
        "perturbed_arrival_p50": float(np.median(arr_a)),
        "perturbed_arrival_max": float(np.max(arr_a)),
        "perturbed_final_orientation_max_deg": float(np.max(fin_o)),
        "perturbed_final_position_max_m": float(np.max(fin_p)),
    }


def morph_at_yaws(policy: Se3Policy, demo, yaws_deg=MORPH_YAWS_DEG) -> dict:
    """The elastic policy of ``policy`` adapted to the end object turned by each yaw [deg]
    about the vertical through the goal: per yaw, the adaptation's outcome and the adapted
    rollout's orientation error at the demo's end time [deg] and arrival over the duration."""
    T = float(demo.duration)
    goal = np.asarray(policy.attractor_pose, dtype=float)
    task = make_task(demo, policy)
    poses = dict(task.nominal_object_poses)
    emp = ElasticMotionPolicy(policy, demo, task)
    out = {}
    for yaw in yaws_deg:
        q = quat_multiply(quaternion_from_rotvec([0.0, 0.0, np.deg2rad(yaw)]), goal[3:])
        moved = dict(poses, end_object=np.concatenate([goal[:3], q / np.linalg.norm(q)]))
        res = emp.adapt(moved)
        row: dict = {"ok": bool(res.report.ok)}
        if res.report.ok:
            pol = res.policy
            roll = pol.rollout(np.asarray(demo.poses[0]), dt=DT, max_steps=int(HORIZON_S / DT),
                               max_speed=DEFAULT_MAX_SPEED)  # fmt: skip
            q_goal = np.asarray(pol.orientation.attractor)
            n_end = min(int(round(T / DT)), roll.poses.shape[0] - 1)
            t, _, o = _arrival(np.asarray(roll.poses), np.asarray(pol.position.attractor), q_goal)
            row.update({
                "orientation_error_at_demo_end_deg":
                    float(np.rad2deg(quaternion_distance(roll.poses[n_end, 3:], q_goal))),
                "arrival_over_duration": t / T,
                "final_orientation_deg": o,
            })  # fmt: skip
        else:
            row["reason"] = str(getattr(res.report, "reason", ""))
        out[f"{yaw:g}"] = row
    return out


def load_demos(datasets: str | None) -> list[tuple[str, object]]:
    """(name, preprocessed demo): the real se3_demos when the data sets are found (else a
    note on stderr), then the generated turn-away demo."""
    import sys

    root = find_datasets_dir(datasets)
    out = []
    if root is None:
        print("se3_demos not found (../shared/datasets): the real demonstrations are skipped",
              file=sys.stderr)  # fmt: skip
    else:
        out = [(f, preprocess(load_demo(Path(root) / "se3_demos" / f))) for f in DEMO_FILES]
    out.append(("turn_away", preprocess(turn_away_carry())))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--datasets", default=None, help="folder holding se3_demos/")
    ap.add_argument("--starts", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="benchmarks/results/orientation_fidelity.json")
    args = ap.parse_args(argv)
    results: dict = {"meta": {"horizon_s": HORIZON_S, "starts": args.starts, "seed": args.seed,
                              "start_pos_m": START_POS_M, "start_rot_deg": START_ROT_DEG,
                              "load_start": os.getloadavg()[0]}, "demos": {}}  # fmt: skip
    cols = ("K", "err@T deg", "arrive/T", "rate pos", "rate ori", "lmi ori", "starts ok",
            "starts arr p50/max", "starts ori max")  # fmt: skip
    print(f"{'demo':16s} {'policy':12s} " + " ".join(f"{c:>12s}" for c in cols))
    morph_rows = []
    for fname, demo in load_demos(args.datasets):
        starts = perturbed_starts(np.asarray(demo.poses[0]), args.starts, args.seed)
        t0 = time.perf_counter()
        variants = {
            "emp": Se3Policy.fit(demo),
            "reproducing": fit_reproducing(demo)[0],
            "fixed_v": Se3Policy.fit(demo, **FIXED_V),
        }
        row = {"duration_s": float(demo.duration), "fit_s": time.perf_counter() - t0}
        for name, pol in variants.items():
            r = measure(pol, demo, starts)
            row[name] = r
            print(
                f"{fname:16s} {name:12s} {r['n_components']:12d} "
                f"{r['orientation_error_at_demo_end_deg']:12.2f} {r['arrival_over_duration']:12.2f} "
                f"{r['position_rate']:12.3f} {r['orientation_rate']:12.3f} "
                f"{r['orientation_lmi_max']:12.4f} "
                f"{r['perturbed_converged']:>9d}/{r['perturbed_n']:<2d} "
                f"{r['perturbed_arrival_p50']:7.2f}/{r['perturbed_arrival_max']:<4.2f} "
                f"{r['perturbed_final_orientation_max_deg']:12.2f}",
                flush=True,
            )
        row["morph_yaws"] = morph_at_yaws(variants["reproducing"], demo)
        morph_rows.append((fname, row["morph_yaws"]))
        results["demos"][fname] = row
    print("\nmorphs: end object turned by yaw [deg]; adapted rollout's orientation error at the "
          "demo's end time [deg] / arrival over the duration")  # fmt: skip
    print(f"{'demo':16s} " + " ".join(f"{y:>11g}" for y in MORPH_YAWS_DEG))
    for fname, m in morph_rows:
        cells = []
        for y in MORPH_YAWS_DEG:
            r = m[f"{y:g}"]
            cells.append(f"{r['orientation_error_at_demo_end_deg']:5.1f}/{r['arrival_over_duration']:<5.2f}"
                         if r["ok"] else f"{'refused':>11s}")  # fmt: skip
        print(f"{fname:16s} " + " ".join(f"{c:>11s}" for c in cells))
    results["meta"]["load_end"] = os.getloadavg()[0]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
