"""Micro-benchmarks of two hot paths whose speed goals used to be asserted in tests.

Run: ``python -m benchmarks.micro_timing [--repeats 5] [--calls 2000]``

* ``fit_damm`` (the directionality-aware clustering, :mod:`emp_core.ds.gmm`) on a 500-sample
  3-D spiral (0.3 m scale, ending at rest): best of ``--repeats`` fits after one warm-up
  fit. Goal: < 0.25 s;
* ``modulate_impl`` (the obstacle modulation's control-rate path, :mod:`emp_core.control.obstacles`)
  at one position near the obstacles, with 1 and with 3 obstacles: mean over ``--calls``
  calls. Goal: < 500 us per call (a 1 kHz loop has 1000 us for everything).

Wall-clock times on whatever else the machine runs: the load average is recorded with the
results. Writes ``benchmarks/results/micro_timing.json``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from emp_core.control.obstacles import EllipsoidObstacle, SphereObstacle, modulate_impl  # noqa: E402
from emp_core.data.synthetic import spiral_path  # noqa: E402
from emp_core.ds.gmm import fit_damm  # noqa: E402

#: goals (the bounds the tests used to assert)
FIT_GOAL_S = 0.25
MODULATE_GOAL_S = 500e-6


spiral = spiral_path  # the data the clustering tests use


def time_fit(repeats: int) -> float:
    x, v = spiral(500)
    fit_damm(x, v)  # warm-up (imports, caches)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fit_damm(x, v)
        best = min(best, time.perf_counter() - t0)
    return best


def time_modulate(calls: int) -> dict[str, float]:
    # a sphere and a turned ellipsoid near x, and a third sphere farther away [m]
    obstacles = (
        SphereObstacle([0.35, 0.05, 0.20], 0.07, margin=0.02),
        EllipsoidObstacle(
            [0.45, 0.30, 0.30], [0.05, 0.08, 0.15], [0.0, 0.0, 0.3827, 0.9239], margin=0.02
        ),
        SphereObstacle([0.60, -0.20, 0.30], 0.05, margin=0.02),
    )
    x = np.array([0.30, 0.05, 0.22])
    f = np.array([0.1, 0.0, 0.0])
    out = {}
    for n_obs in (1, 3):
        obs = obstacles[:n_obs]
        modulate_impl(x, f, obs)
        t0 = time.perf_counter()
        for _ in range(calls):
            modulate_impl(x, f, obs)
        out[str(n_obs)] = (time.perf_counter() - t0) / calls
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--out", default="benchmarks/results")
    args = ap.parse_args(argv)
    load0 = os.getloadavg()
    fit_s = time_fit(args.repeats)
    mod_s = time_modulate(args.calls)
    load1 = os.getloadavg()
    print(f"{'what':40s} {'measured':>12s} {'goal':>10s}")
    print(f"{'fit_damm, N = 500 (best of ' + str(args.repeats) + ')':40s} "
          f"{fit_s * 1e3:9.2f} ms {FIT_GOAL_S * 1e3:7.0f} ms")  # fmt: skip
    for n, s in mod_s.items():
        print(f"{'modulate_impl, ' + n + ' obstacle(s), per call':40s} "
              f"{s * 1e6:9.1f} us {MODULATE_GOAL_S * 1e6:7.0f} us")  # fmt: skip
    print(f"load average {load0[0]:.2f} -> {load1[0]:.2f}")
    result = {
        "fit_damm_n500_best_s": fit_s,
        "fit_damm_goal_s": FIT_GOAL_S,
        "modulate_impl_per_call_s": mod_s,
        "modulate_impl_goal_s": MODULATE_GOAL_S,
        "load_average": [load0[0], load1[0]],
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "micro_timing.json").write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out / 'micro_timing.json'}")
    ok = fit_s < FIT_GOAL_S and all(s < MODULATE_GOAL_S for s in mod_s.values())
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
