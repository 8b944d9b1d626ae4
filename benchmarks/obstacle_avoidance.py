"""Book placing with a 0.18 m diameter sphere on the demonstrated path (issue 7).

For each trial a sphere (radius 0.09 m) is centred on the demonstrated path at a random
arc-length fraction in [0.3, 0.65], shifted sideways by up to 2 cm (random direction normal
to the path), and the learned book-placing policy (first real demo of
``se3_demos/book_placing.h5``) drives the simulated arm from the demonstration's recorded
start configuration:

* physics: :class:`sim.robot.FrankaSim` (PyBullet, 1 kHz, DIRECT), in-process;
* controller: the controller node's passive DS impedance law
  (:class:`emp_core.control.impedance.PassiveDsImpedance` on the pinocchio terms, default gains);
* policy: evaluated at 200 Hz like the policy node, the linear velocity modulated around
  the sphere (:func:`emp_core.control.obstacles.modulate_impl`, safety margin ``MARGIN``),
  saturated at 0.25 m/s / 1 rad/s.

Contact is judged on the TCP point: a trial is contact-free when the TCP never comes
closer than the sphere radius to its centre (the clearance to the margin-inflated surface
is reported too); it succeeds when it is contact-free AND the TCP reaches the keypose within
5 mm / 3 deg before ``T_MAX``. The robot's links are not checked against the sphere (the
sphere is not a PyBullet body). The same start is also run without the obstacle, and the
first trial's trajectories with and without it are plotted.

Run: ``python -m benchmarks.obstacle_avoidance [--trials 10] [--seed 0]``; writes
``benchmarks/results/obstacle_avoidance.json`` and ``obstacle_book_placing.png``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

RADIUS = 0.09  # [m] 0.18 m diameter
MARGIN = 0.03  # [m] safety margin of the modulation
POS_TOL = 5e-3  # [m]
ANG_TOL = np.deg2rad(3.0)
T_MAX = 20.0  # [s] simulated
POLICY_DECIMATION = 5  # 1 kHz physics / 200 Hz policy
MAX_LINEAR = 0.25
MAX_ANGULAR = 1.0


def learn_book_placing():
    """(policy, demo, recorded start configuration q0 (7,)) of the first real book-placing demo."""
    from emp_core.data.datasets import load_franka_h5, require_datasets_dir
    from emp_core.data.preprocess import preprocess
    from emp_core.tasks.learning import learn_task

    path = require_datasets_dir() / "se3_demos" / "book_placing.h5"
    raw = load_franka_h5(path, demo="demo_001")
    demo = preprocess(raw)
    seg = learn_task(demo, end_object="target")
    return seg.policy, demo, np.asarray(raw.meta["q"][0], dtype=float)


def sphere_on_path(demo, rng) -> np.ndarray:
    """Centre (3,) [m] on the demonstrated path at a random arc-length fraction, shifted <= 2 cm."""
    X = np.asarray(demo.positions)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(X, axis=0), axis=1))])
    i = int(np.searchsorted(s, rng.uniform(0.3, 0.65) * s[-1]))
    tangent = X[min(i + 1, len(X) - 1)] - X[max(i - 1, 0)]
    tangent /= np.linalg.norm(tangent)
    d = rng.standard_normal(3)
    d -= (d @ tangent) * tangent
    return X[i] + rng.uniform(0.0, 0.02) * d / np.linalg.norm(d)


def run_trial(policy, q0, obstacles, *, t_max: float = T_MAX):
    """Closed loop from q0; returns (TCP positions (n, 3) at 100 Hz, reached, time [s])."""
    from emp_core.control.impedance import PassiveDsImpedance
    from emp_core.control.obstacles import modulate_impl
    from emp_core.geometry.rotations import quaternion_distance
    from emp_core.robot.model import RobotModel
    from emp_ros.controller_node import gains_from_parameters
    from sim.robot import FrankaSim

    model = RobotModel()
    ctrl = PassiveDsImpedance(gains_from_parameters({}))
    goal = np.asarray(policy.attractor_pose)
    twist = np.zeros(6)
    trace = []
    reached_t = None
    with FrankaSim(q_init=q0) as sim:
        n_steps = int(round(t_max / sim.dt))
        for k in range(n_steps):
            q, dq, _ = sim.read_state()
            terms = model.terms_unchecked(q, dq)
            pose = np.concatenate([terms.tcp_position, terms.tcp_quaternion])
            if k % POLICY_DECIMATION == 0:
                v, w = policy._velocity(pose)
                if obstacles:
                    v = modulate_impl(pose[:3], v, obstacles)
                sv, sw = np.linalg.norm(v), np.linalg.norm(w)
                twist[:3] = v if sv <= MAX_LINEAR else v * (MAX_LINEAR / sv)
                twist[3:] = w if sw <= MAX_ANGULAR else w * (MAX_ANGULAR / sw)
            if k % 10 == 0:
                tcp = sim.ee_pose()  # ground truth (PyBullet)
                trace.append(tcp[:3])
                if (
                    np.linalg.norm(tcp[:3] - goal[:3]) < POS_TOL
                    and quaternion_distance(tcp[3:], goal[3:]) < ANG_TOL
                ):
                    reached_t = k * sim.dt
                    break
            cmd = ctrl.step_unchecked(
                q,
                dq,
                terms.tcp_position,
                terms.tcp_quaternion,
                terms.jacobian,
                terms.mass_inverse,
                terms.nonlinear,
                terms.gravity,
                twist,
                None,
            )
            sim.command_torque(cmd.torque)
            sim.step()
    return np.asarray(trace), reached_t is not None, reached_t


def main(argv: list[str] | None = None) -> int:
    from emp_core.control.obstacles import SphereObstacle

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="benchmarks/results")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    policy, demo, q0 = learn_book_placing()
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    free, _, t_free = run_trial(policy, q0, ())
    rows, traces = [], []
    for i in range(args.trials):
        c = sphere_on_path(demo, rng)
        obs = (SphereObstacle(c, RADIUS, MARGIN),)
        trace, reached, t_reach = run_trial(policy, q0, obs)
        d = np.linalg.norm(trace - c, axis=1)
        demo_d = float(np.min(np.linalg.norm(np.asarray(demo.positions) - c, axis=1)))
        contact_free = bool(np.min(d) > RADIUS)
        rows.append(
            {
                "trial": i,
                "center": c.round(4).tolist(),
                "demo_path_distance_m": round(demo_d, 4),
                "min_distance_m": round(float(np.min(d)), 4),
                "clearance_to_margin_m": round(float(np.min(d)) - RADIUS - MARGIN, 4),
                "contact_free": contact_free,
                "reached": reached,
                "time_s": None if t_reach is None else round(t_reach, 3),
                "success": contact_free and reached,
            }
        )
        traces.append((c, trace))
        print(
            f"trial {i}: centre {np.round(c, 3)} (demo path {demo_d * 100:.1f} cm from it), "
            "min TCP "
            f"distance {np.min(d) * 100:.1f} cm (radius {RADIUS * 100:.0f}), reached={reached} "
            f"t={t_reach if t_reach is None else round(t_reach, 2)} s"
        )
    n_ok = sum(r["success"] for r in rows)
    summary = {
        "trials": args.trials,
        "successes": n_ok,
        "contact_free": sum(r["contact_free"] for r in rows),
        "reached": sum(r["reached"] for r in rows),
        "radius_m": RADIUS,
        "margin_m": MARGIN,
        "tolerance": {"position_m": POS_TOL, "angle_deg": 3.0},
        "no_obstacle_time_s": None if t_free is None else round(t_free, 3),
        "wall_s": round(time.perf_counter() - t0, 1),
        "rows": rows,
    }
    (out / "obstacle_avoidance.json").write_text(json.dumps(summary, indent=2))
    print(
        f"contact-free successes: {n_ok}/{args.trials} "
        f"(no obstacle: reached in {summary['no_obstacle_time_s']} s)"
    )

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c, trace = traces[0]
    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.plot(*np.asarray(demo.positions).T, "k:", lw=1, label="demonstration")
    ax.plot(*free.T, "b-", lw=1.5, label="without obstacle")
    ax.plot(*trace.T, "r-", lw=1.5, label="with obstacle")
    u, v = np.mgrid[0 : 2 * np.pi : 24j, 0 : np.pi : 12j]
    ax.plot_surface(
        c[0] + RADIUS * np.cos(u) * np.sin(v),
        c[1] + RADIUS * np.sin(u) * np.sin(v),
        c[2] + RADIUS * np.cos(v),
        color="grey",
        alpha=0.35,
    )
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_aspect("equal")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("book placing, sphere d = 0.18 m (trial 0)")
    ax2 = fig.add_subplot(1, 2, 2)
    for i, (ci, tr) in enumerate(traces):
        ax2.plot(
            np.arange(len(tr)) * 0.01,
            np.linalg.norm(tr - ci, axis=1) - RADIUS,
            lw=1,
            label="trials" if i == 0 else None,
        )
    ax2.axhline(0.0, color="k", lw=1, label="sphere surface")
    ax2.axhline(MARGIN, color="k", ls="--", lw=1, label="safety margin")
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("TCP distance to the sphere surface [m]")
    ax2.set_title(f"{n_ok}/{args.trials} contact-free successes")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "obstacle_book_placing.png", dpi=120)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
