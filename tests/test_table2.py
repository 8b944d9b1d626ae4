"""Table II harness (benchmarks.table2): simulator judges and one ID trial per task with EMP."""

from __future__ import annotations

import numpy as np
import pytest

from emp_core.exceptions import InvalidInputError
from emp_core.geometry.poses import compose_poses

pytest.importorskip("pybullet")


def _sim(scene_name: str):
    from benchmarks.table2.common import load_task_scene as _scene
    from sim.robot import FrankaSim

    return FrankaSim(_scene(scene_name))


def _settle(sim, seconds: float = 0.6) -> None:
    """Let the objects settle with the arm held still (gravity torque each step)."""
    for _ in range(int(round(seconds / sim.dt))):
        sim.command_torque(sim.gravity_torque())
        sim.step()


def _yaw(a: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(a / 2.0), np.cos(a / 2.0)])


# ---------------------------------------------------------------- book judge
def test_book_placed_in_slot_by_hand_is_success_and_outside_is_failure():
    from sim.judges import BookEntryMonitor, RackGeometry, book_in_slot, object_speeds

    g = RackGeometry()
    with _sim("table2_book") as sim:
        rack = sim.object_pose("rack")
        in_slot = compose_poses(rack, np.r_[0.01, g.slot_y, g.floor_z + 0.11 + 0.002, 0, 0, 0, 1])
        sim.set_object_pose("book", in_slot)
        _settle(sim)
        v = book_in_slot(sim.object_pose("book"), rack,
                         speed=object_speeds(sim, ["book"])["book"])
        assert v.ok, v.reason
        # the middle slot is not the target
        sim.set_object_pose("book", compose_poses(rack, np.r_[0.01, 0.0, 0.122, 0, 0, 0, 1]))
        _settle(sim)
        v = book_in_slot(sim.object_pose("book"), rack)
        assert not v.ok and "not in the slot" in v.reason
        # standing on the table in front of the rack
        sim.set_object_pose("book", compose_poses(rack, np.r_[-0.25, g.slot_y, 0.11, 0, 0, 0, 1]))
        _settle(sim)
        v = book_in_slot(sim.object_pose("book"), rack)
        assert not v.ok and "not in the slot" in v.reason
        # a held book is not placed
        assert not book_in_slot(in_slot, rack, held=True).ok
        # touching a divider's front edge before insertion is a collision
        mon = BookEntryMonitor(sim)
        sim.set_object_pose("book", compose_poses(
            rack, np.r_[-0.10 - 0.08 + 0.005, -0.0375, 0.13, 0, 0, 0, 1]))
        sim.step()
        mon.update()
        assert not mon.verdict().ok and "hit the rack" in mon.verdict().reason


def test_book_entry_monitor_accepts_the_front_path_and_rejects_the_top():
    from sim.judges import BookEntryMonitor, RackGeometry

    g = RackGeometry()
    with _sim("table2_book") as sim:
        rack = sim.object_pose("rack")
        mon = BookEntryMonitor(sim)
        for x in np.linspace(-0.30, 0.01, 40):  # slid in through the front, 2 cm above the floor
            sim.set_object_pose("book", compose_poses(
                rack, np.r_[x, g.slot_y, g.floor_z + 0.02 + 0.11, 0, 0, 0, 1]))
            sim.step()
            mon.update()
        assert mon.verdict().ok, mon.verdict().reason
        assert mon.inserted
        mon = BookEntryMonitor(sim)
        for z in np.linspace(0.45, 0.14, 40):  # lowered into the slot from the top
            sim.set_object_pose("book", compose_poses(rack, np.r_[0.01, g.slot_y, z, 0, 0, 0, 1]))
            sim.step()
            mon.update()
        assert not mon.verdict().ok
        assert "not through the slot's front opening" in mon.verdict().reason


# ---------------------------------------------------------------- pouring judge
def test_cubes_teleported_into_the_pot_count_and_a_tilted_cup_fails():
    from benchmarks.table2.tasks import STAND_H, _cubes_in_cup
    from sim.judges import count_in_pot, cup_at_start, object_speeds

    cubes = [n for n, _ in _cubes_in_cup()]
    with _sim("table2_pouring") as sim:
        pot, stand = sim.object_pose("pot"), sim.object_pose("stand")
        _settle(sim, 0.3)
        assert count_in_pot([sim.object_pose(c) for c in cubes], pot) == 0  # still in the cup
        for i, c in enumerate(cubes):
            sim.set_object_pose(c, compose_poses(
                pot, np.r_[-0.06 + 0.03 * (i % 4), -0.03 + 0.04 * (i // 4), 0.03, 0, 0, 0, 1]))
        _settle(sim)
        assert count_in_pot([sim.object_pose(c) for c in cubes], pot) == len(cubes)
        start = stand.copy()
        start[2] += STAND_H
        v = cup_at_start(sim.object_pose("cup"), start, speed=object_speeds(sim, ["cup"])["cup"])
        assert v.ok, v.reason
        # laid on its side on the stand: not upright
        tilted = compose_poses(start, np.r_[0.0, 0.0, 0.035, np.sin(np.pi / 4), 0, 0,
                                            np.cos(np.pi / 4)])
        sim.set_object_pose("cup", tilted)
        _settle(sim)
        v = cup_at_start(sim.object_pose("cup"), start)
        assert not v.ok and "not upright" in v.reason
    moved = start.copy()
    moved[0] += 0.05
    assert "from its start place" in cup_at_start(moved, start).reason
    assert not cup_at_start(start, start, held=True).ok
    with pytest.raises(InvalidInputError, match="max_offset"):
        cup_at_start(start, start, max_offset=0.0)
    with pytest.raises(InvalidInputError, match="pose"):
        count_in_pot([np.zeros(3)], start)


# ---------------------------------------------------------------- layouts, table
def test_layouts_are_deterministic_and_ood_ranges_hold():
    from benchmarks.table2 import learned, trial_seed
    from benchmarks.table2.common import yaw_of
    from benchmarks.table2.tasks import get_task

    _, _, nominal = learned("book")
    task = get_task("book")
    a = task.layout("OOD", np.random.default_rng(trial_seed(0, "book", "OOD", 3)), nominal)
    b = task.layout("OOD", np.random.default_rng(trial_seed(0, "book", "OOD", 3)), nominal)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    racks = [task.layout("OOD", np.random.default_rng(i), nominal)["rack"] for i in range(50)]
    yaws = [abs(np.rad2deg(yaw_of(r[3:]))) for r in racks]
    assert max(yaws) <= 90.0 + 1e-9 and max(yaws) > 60.0
    idl = task.layout("ID", np.random.default_rng(1), nominal)
    assert np.linalg.norm(idl["rack"][:2] - nominal["rack"][:2]) < 0.015
    with pytest.raises(InvalidInputError, match="Unknown task"):
        get_task("juggling")


def test_pouring_ood_layouts_keep_the_stand_clear_of_the_pot():
    from benchmarks.table2 import learned
    from benchmarks.table2.common import planar_pose as _planar
    from benchmarks.table2.feasibility import pouring_layout_problem
    from benchmarks.table2.tasks import (
        POT_HALF,
        POUR_CLEARANCE,
        STAND_HALF,
        get_task,
        squares_clear,
    )

    # the separating-axis test against hand-checked cases: aligned squares 5 cm apart, and a
    # square turned 45 deg whose corner comes within 0.86 cm
    a = _planar(0.0, 0.0, 0.0, 0.0)
    assert squares_clear(a, 0.05, _planar(0.2, 0.0, 0.0, 0.0), 0.1, 0.049)
    assert not squares_clear(a, 0.05, _planar(0.2, 0.0, 0.0, 0.0), 0.1, 0.051)
    turned = _planar(0.2, 0.0, 0.0, np.pi / 4)
    assert squares_clear(a, 0.05, turned, 0.1, 0.008)
    assert not squares_clear(a, 0.05, turned, 0.1, 0.009)
    _, _, nominal = learned("cube_pouring")
    task = get_task("cube_pouring")
    for i in range(2):  # each OOD draw runs IK and a collision query (3-10 s a layout)
        lay = task.layout("OOD", np.random.default_rng(i), nominal)
        assert squares_clear(lay["stand"], STAND_HALF, lay["pot"], POT_HALF, POUR_CLEARANCE)
        assert 0.55 <= lay["pot"][0] <= 0.72 and -0.45 <= lay["pot"][1] <= -0.22
        assert -0.15 <= lay["stand"][1] <= 0.0
        assert pouring_layout_problem(lay) is None
    # the first OOD range's trial-1 layout: the arm starts with its forearm in the pot's wall
    bad = {"stand": _planar(0.4211, -0.0884, 0.0, -0.324), "pot": _planar(0.4706, -0.3404, 0.0, -0.2255)}
    bad["cup"] = bad["stand"].copy()
    bad["cup"][2] += 0.05
    why = pouring_layout_problem(bad)
    assert why is not None and "of the pot" in why


def test_contact_log_names_the_robot_links_that_touched_an_object():
    from sim.judges import RobotContactLog

    with _sim("table2_pouring") as sim:
        log = RobotContactLog(sim, ignore=("cup",))
        log.update(0.0)
        assert log.reasons() == []
        # the pot moved so that its -x wall cuts through the hand
        tcp = sim.ee_pose()
        sim.set_object_pose("pot", np.r_[tcp[0] + 0.105, tcp[1], tcp[2] - 0.04, 0.0, 0.0, 0.0, 1.0])
        sim.step()
        log.update(0.25)
        (line,) = log.reasons()
        assert "touched pot (first at 0.2 s)" in line
        log.update(0.5)  # the first contact time is kept
        assert log.reasons() == [line]


def test_format_table_puts_the_paper_beside():
    from benchmarks.table2 import format_table

    txt = format_table({"book": {"OOD": {"emp": {"success": 9, "trials": 10}}}})
    assert "9/10" in txt and "8/10" in txt and "4/10" in txt


# ---------------------------------------------------------------- one ID trial per task
@pytest.mark.timeout(300)
@pytest.mark.parametrize("task", ["book", "cube_pouring", "pick_and_place"])
def test_one_id_trial_with_emp_succeeds(task):
    from benchmarks.table2 import learned, run_trial, trial_seed
    from benchmarks.table2.tasks import get_task

    _, _, nominal = learned(task)
    s = trial_seed(0, task, "ID", 0)
    layout = get_task(task).layout("ID", np.random.default_rng(s), nominal)
    r = run_trial(task, layout, "emp", seed=s, cell="ID", trial=0)
    assert r.success, r.reasons
    assert r.segments_done == r.n_segments
    assert len(r.trace) > 10


def test_traces_of_earlier_runs_are_kept_for_the_plots(tmp_path):
    """A run of one method merges its traces with those on record (the figure shows all)."""
    from benchmarks.table2.table import TRACE_STORE_EVERY, _update_traces

    path = tmp_path / "t_traces.npz"
    tr = np.column_stack([np.linspace(0, 1, 101), np.zeros(101), np.ones(101)])
    first = [{"task": "book", "cell": "ID", "method": m, "trial": 0, "trace": tr.tolist()}
             for m in ("emp", "dmp")]
    _update_traces(path, first)
    rerun = [{"task": "book", "cell": "ID", "method": "emp", "trial": 0,
              "trace": (2 * tr).tolist()},
             {"task": "book", "cell": "OOD", "method": "emp", "trial": 1, "trace": []}]
    got = _update_traces(path, rerun)
    assert sorted(got) == ["book|ID|dmp|0", "book|ID|emp|0", "book|OOD|emp|1"]
    n = len(tr[::TRACE_STORE_EVERY]) + 1
    assert got["book|ID|dmp|0"].shape == (n, 3)  # from the file: the first run's
    np.testing.assert_allclose(got["book|ID|emp|0"][-1], 2 * tr[-1])  # replaced, end kept
    np.testing.assert_allclose(got["book|ID|dmp|0"][-1], tr[-1])
    assert got["book|OOD|emp|1"].shape == (0, 3)
    # an unreadable file is replaced, not fatal
    path.write_bytes(b"not an npz")
    got = _update_traces(path, first[:1])
    assert sorted(got) == ["book|ID|emp|0"]
    with np.load(path) as z:
        assert sorted(z.files) == ["book|ID|emp|0"]


def test_progress_lines_count_trials_and_estimate_the_time_left():
    """Long runs (30+ min) say how far they are: i/N, elapsed, ETA (issue 14, point 9)."""
    import io

    from benchmarks.table2 import Progress

    now = [0.0]
    out = io.StringIO()
    p = Progress(4, stream=out, clock=lambda: now[0])
    assert "ETA ?" in p.line()  # nothing finished yet: no estimate
    for k in range(2):
        now[0] += 10.0
        p.step(f"book ID emp #{k} ok")
    lines = out.getvalue().splitlines()
    assert lines[0] == "[table2 1/4  25%] elapsed 10s, ETA 30s -- book ID emp #0 ok"
    assert lines[1] == "[table2 2/4  50%] elapsed 20s, ETA 20s -- book ID emp #1 ok"
