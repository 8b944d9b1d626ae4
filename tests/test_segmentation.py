"""Tests of emp_core.data.segmentation: UVD sub-goal segmentation of multi-step demonstrations."""

from __future__ import annotations

import numpy as np
import pytest

from emp_core.data.demonstration import Demonstration
from emp_core.data.segmentation import (
    Segment,
    demonstration_embedding,
    embed_object_relative,
    embed_pose,
    goal_distance_curve,
    gripper_events,
    segment_demonstration,
    segment_uvd,
    split_demonstration,
)
from emp_core.data.synthetic import generate_demo, minimum_jerk
from emp_core.exceptions import DemonstrationError, InvalidInputError
from emp_core.geometry.rotations import quat_multiply, quaternion_from_rotvec

TOL = 0.05  # boundary error allowed: 5 % of the (shorter adjacent) true segment length


def _boundaries(segments):
    return np.array([s.goal_index for s in segments[:-1]])


def _check_cover(segments, n):
    assert segments[0].start == 0 and segments[-1].stop == n
    for a, b in zip(segments[:-1], segments[1:], strict=True):
        assert b.start == a.goal_index == a.stop - 1  # shared boundary frame


def _relative_errors(found, truth, n):
    """Boundary errors in units of the shorter adjacent true segment.

    ``truth`` (B,) frames, or (B, 2) stop intervals [first, last] (a demonstrator stopped
    at the sub-goal: any frame of the stop is the sub-goal pose). The error is the distance
    of the found frame to the true frame / interval; segment lengths run between interval
    midpoints.
    """
    truth = np.asarray(truth).reshape(len(truth), -1)
    lo, hi = truth[:, 0], truth[:, -1]
    mid = 0.5 * (lo + hi)
    seg_len = np.diff(np.concatenate([[0], mid, [n - 1]]))
    scale = np.minimum(seg_len[:-1], seg_len[1:])
    found = np.asarray(found)
    return np.maximum(np.maximum(lo - found, found - hi), 0) / scale


# ----------------------------------------------------------------------- pure embeddings


def _phase_sequence(rng, n_phases, dim=16, noise=0.01):
    """Embeddings moving monotonically keyframe to keyframe; returns E and true boundaries.

    Phase k goes from keyframe P_k to P_{k+1} (80-200 frames) on a minimum-jerk profile
    with a smooth sideways bump (the distance to P_{k+1} still decreases monotonically,
    checked), then dwells 0-24 frames at P_{k+1}; the true sub-goal of phase k is that stop,
    the frames ``[arrival, arrival + dwell]`` (any of them is the sub-goal pose).
    Sequences are redrawn until every sub-goal is UVD-visible on the noise-free data: the
    distance to the next keyframe peaks at the keyframe (the phase arriving there heads
    away from the next one) and is >= 2 % lower where 10 % of that phase's path remained.
    """
    while True:
        P = rng.normal(size=(n_phases + 1, dim))
        rows = [np.tile(P[0], (int(rng.integers(0, 15)), 1))]
        truth, arrivals, leg_starts = [], [], []
        for k in range(n_phases):
            m = int(rng.integers(80, 200))
            s = minimum_jerk(np.linspace(0.0, 1.0, m))
            u = rng.normal(size=dim)
            step = P[k + 1] - P[k]
            u -= (u @ step) / (step @ step) * step
            u *= 0.3 / np.linalg.norm(u)
            leg = P[k] + s[:, None] * step + np.sin(np.pi * s)[:, None] * u
            dist = np.linalg.norm(leg - P[k + 1], axis=1)
            assert np.all(np.diff(dist) <= 1e-12)  # monotone phase (truth check)
            leg_starts.append(sum(len(r) for r in rows))
            rows.append(leg)
            w = int(rng.integers(0, 25))
            arrivals.append(sum(len(r) for r in rows) - 1)
            rows.append(np.tile(P[k + 1], (w, 1)))
            truth.append((arrivals[-1], arrivals[-1] + w))
        E = np.vstack(rows)
        visible = True
        for k in range(1, n_phases):
            a, b = leg_starts[k - 1], arrivals[k - 1]
            d = np.linalg.norm(E[a : b + 1] - P[k + 1], axis=1)
            visible &= int(np.argmax(d)) >= len(d) - 2
            at_90 = int(np.argmax(minimum_jerk(np.linspace(0.0, 1.0, len(d))) >= 0.9))
            visible &= d[at_90] <= 0.98 * d.max()
        if visible:
            break
    E = E + noise * rng.standard_normal(E.shape)
    return E, np.array(truth[:-1]).reshape(-1, 2)


@pytest.mark.parametrize("seed", range(12))
def test_uvd_finds_known_monotone_phases(seed):
    rng = np.random.default_rng(seed)
    E, truth = _phase_sequence(rng, n_phases=int(rng.integers(2, 6)))
    E0 = E.copy()
    segments = segment_uvd(E)
    np.testing.assert_array_equal(E, E0)  # not mutated
    _check_cover(segments, len(E))
    found = _boundaries(segments)
    assert len(found) == len(truth), f"found {found}, truth {truth}"
    assert np.max(_relative_errors(found, truth, len(E))) <= TOL
    assert [s.reason for s in segments] == ["uvd"] * len(truth) + ["end"]


def test_single_monotone_phase_is_not_cut():
    rng = np.random.default_rng(1)
    for _ in range(10):
        a, b = rng.normal(size=(2, 8))
        s = np.concatenate([np.zeros(30), np.linspace(0, 0.5, 200), np.full(60, 0.5),
                            np.linspace(0.5, 1.0, 150), np.ones(40)])  # stops half-way
        E = a + minimum_jerk(s)[:, None] * (b - a) + 0.005 * rng.standard_normal((len(s), 8))
        assert len(segment_uvd(E)) == 1


def test_gamma_is_the_threshold_on_the_normalised_distance():
    # 1-D embedding v(t), goal value 0 at the last frame: the distance curve is v itself
    v = np.concatenate([np.linspace(0.5, 1.0, 100), np.linspace(1.0, 0.0, 201)[1:]])
    segs = segment_uvd(v[:, None], smooth_window=0)
    assert len(segs) == 2 and segs[0].goal_index == 99  # the peak
    # a drop of 0.002 < gamma = 0.003 (normalised) is monotone enough: no cut ...
    v2 = np.concatenate([np.linspace(0.998, 1.0, 100), np.linspace(1.0, 0.0, 201)[1:]])
    assert len(segment_uvd(v2[:, None], smooth_window=0)) == 1
    # ... but not with gamma = 0.001: the walk stops at v < 0.999 (frame 49) and the
    # sub-goal is the centre of the plateau within gamma of the peak (frames 50..99)
    segs = segment_uvd(v2[:, None], smooth_window=0, gamma=0.001)
    assert len(segs) == 2 and segs[0].goal_index == 74
    # scale invariance: the same curve in other units gives the same cuts
    assert segment_uvd(1e3 * v[:, None], smooth_window=0) == segment_uvd(v[:, None],
                                                                          smooth_window=0)


def test_plateau_centre_is_the_sub_goal():
    # rise to 1, hold 40 frames, fall to 0: the sub-goal is the middle of the hold
    v = np.concatenate([np.linspace(0.0, 1.0, 100), np.ones(40), np.linspace(1.0, 0.0, 161)[1:]])
    segs = segment_uvd(v[:, None], smooth_window=0)
    assert len(segs) == 2 and abs(segs[0].goal_index - (100 + 19)) <= 1


def test_min_segment_len():
    # a reversal 10 frames before the goal is ignored with min_segment_len = 20, found with 5
    v = np.concatenate([np.linspace(0.0, 1.0, 200), np.linspace(1.0, 0.0, 11)[1:]])
    assert len(segment_uvd(v[:, None], smooth_window=0)) == 1
    segs = segment_uvd(v[:, None], smooth_window=0, min_segment_len=5)
    assert len(segs) == 2 and segs[0].goal_index == 199
    # and one 10 frames after the start is dropped too (the start joins the segment)
    v = np.concatenate([np.linspace(0.8, 1.0, 11), np.linspace(1.0, 0.0, 200)[1:]])
    assert len(segment_uvd(v[:, None], smooth_window=0)) == 1
    assert len(segment_uvd(v[:, None], smooth_window=0, min_segment_len=5)) == 2


def test_goal_distance_curve():
    rng = np.random.default_rng(2)
    E = rng.normal(size=(50, 4))
    d = goal_distance_curve(E, 30, smooth_window=0)
    assert d.shape == (31,) and d[30] == 0.0 and d.max() == pytest.approx(1.0)
    ref = np.linalg.norm(E[:31] - E[30], axis=1)
    np.testing.assert_allclose(d, ref / ref.max())


# ----------------------------------------------------------------------- pick and place


_DOWN = quaternion_from_rotvec([np.pi, 0.0, 0.0])  # gripper z pointing down


def _pick_and_place(dt=0.01, seed=0, pos_noise=1e-3, rot_noise_deg=0.5, wobble=2e-3):
    """A pick-and-place demonstration from minimum-jerk legs through via points.

    start -> pre-grasp (above the cube) -> grasp [close] -> lift -> above the target
    (turning 90 deg about z) -> place [open] -> retreat, stopping at every via point.
    The true sub-goals: the two gripper events (in the middle of the stops at the grasp and
    the place) and the stop after the lift, which heads away from the target (its frames
    as an interval); the other via points lie on the way to the next goal (no sub-goal in UVD's
    sense). Noise: white (tracker-like, ``pos_noise`` [m], ``rot_noise_deg``) and a smooth
    wobble (``wobble`` [m], 0.5-1.2 Hz) that vanishes at the via points.
    Returns the demo, the true boundaries ((3, 2) frame intervals) and the object poses.
    """
    rng = np.random.default_rng(seed)
    cube = np.array([0.50, -0.10, 0.05])
    target = np.array([0.50, 0.25, 0.06])
    start, hold0 = np.array([0.30, -0.30, 0.40]), 0.2
    legs = [  # (to [m], yaw at the end [deg], move [s], stop after [s], event in the stop)
        (cube + [0, 0, 0.15], 0.0, 1.5, 0.2, None),
        (cube, 0.0, 1.0, 0.6, "close"),
        (cube + [0, 0, 0.15], 0.0, 1.0, 0.3, "lift"),
        (target + [0, 0, 0.14], 90.0, 1.5, 0.2, None),
        (target, 90.0, 1.0, 0.6, "open"),
        (target + [0, 0, 0.19], 90.0, 1.0, 0.3, None),
    ]
    total = hold0 + sum(leg[2] + leg[3] for leg in legs)
    t = np.arange(int(np.floor(total / dt + 1e-9)) + 1) * dt
    x = np.tile(start, (len(t), 1))
    yaw = np.zeros(len(t))
    env = np.zeros(len(t))
    x0, y0, t0 = start, 0.0, hold0
    event_t = {}
    for to, yaw_end, move, stop, event in legs:
        later = t >= t0
        tau = (t[later] - t0) / move
        x[later] = x0 + minimum_jerk(tau)[:, None] * (to - x0)
        yaw[later] = y0 + minimum_jerk(tau) * (yaw_end - y0)
        env += np.sin(np.pi * np.clip((t - t0) / move, 0.0, 1.0)) ** 2
        if event == "lift":
            event_t[event] = (t0 + move, t0 + move + stop)  # the stop after the lift
        elif event is not None:
            event_t[event] = t0 + move + stop / 2
        x0, y0, t0 = to, yaw_end, t0 + move + stop
    freq = rng.uniform(0.5, 1.2, 3)
    phase = rng.uniform(0, 2 * np.pi, 3)
    x = x + wobble * env[:, None] * np.sin(2 * np.pi * freq * t[:, None] + phase)
    x = x + pos_noise * rng.standard_normal(x.shape)
    rv = np.radians(yaw)[:, None] * [0.0, 0.0, 1.0]
    rv = rv + np.radians(rot_noise_deg) * rng.standard_normal(rv.shape)
    q = quat_multiply(quaternion_from_rotvec(rv), _DOWN)
    closed = (t >= event_t["close"]) & (t < event_t["open"])
    demo = Demonstration(t=t, positions=x, quaternions=q, gripper=closed,
                         name="synthetic/pick_and_place")
    close = int(np.argmax(t >= event_t["close"])) - 1  # last frame before the new state
    opening = int(np.argmax(t >= event_t["open"])) - 1
    lift = (int(np.ceil(event_t["lift"][0] / dt - 1e-9)),
            int(np.floor(event_t["lift"][1] / dt + 1e-9)))
    truth = np.array([(close, close), lift, (opening, opening)])
    objects = {
        "cube": np.concatenate([cube, quaternion_from_rotvec([0.0, 0.0, 0.3])]),
        "target": np.concatenate([target, [0.0, 0.0, 0.0, 1.0]]),
    }
    return demo, truth, objects


@pytest.mark.parametrize(
    "dt,seed,embedding",
    [(0.01, 0, "pose"), (0.01, 1, "object_relative"), (0.01, 2, "position"),
     (1 / 30, 3, "object_relative"), (1 / 30, 4, "pose+gripper"), (0.002, 5, "pose")],
)
def test_pick_and_place_sub_goals(dt, seed, embedding):
    demo, truth, objects = _pick_and_place(dt=dt, seed=seed)
    segments = segment_demonstration(demo, embedding=embedding, objects=objects)
    _check_cover(segments, demo.n_samples)
    found = _boundaries(segments)
    assert len(found) == len(truth), f"found {found}, truth {truth}"
    assert [s.reason for s in segments] == ["gripper", "uvd", "gripper", "end"]
    err = _relative_errors(found, truth, demo.n_samples)
    assert err[0] == 0.0 and err[2] == 0.0  # gripper cuts are exact
    assert err[1] <= TOL
    assert [s.gripper_after for s in segments] == [True, True, False, False]
    # the segments split into valid demonstrations
    parts = split_demonstration(demo, segments)
    assert [p.n_samples for p in parts] == [s.n_samples for s in segments]
    for p, s in zip(parts, segments, strict=True):
        np.testing.assert_array_equal(p.positions, demo.positions[s.start:s.stop])
        np.testing.assert_array_equal(p.t, demo.t[s.start:s.stop])
        assert np.unique(p.gripper[1:]).size == 1  # constant gripper inside (after the start)
        assert p.meta["segment"]["goal_index"] == s.goal_index


def test_noise_floor_on_noisy_tracker_data():
    """30 Hz, 3 mm / 1.5 deg white noise: the noise floor keeps stops from being cut."""
    ok = {True: 0, False: 0}
    for seed in range(5):
        demo, truth, _ = _pick_and_place(dt=1 / 30, seed=seed, pos_noise=3e-3, rot_noise_deg=1.5)
        for floor in (True, False):
            found = _boundaries(segment_demonstration(demo, embedding="pose", noise_floor=floor))
            ok[floor] += len(found) == 3 and np.max(
                _relative_errors(found, truth, demo.n_samples)) <= TOL
    assert ok[True] == 5
    assert ok[False] <= 2  # gamma alone is below this noise level


def test_pick_and_place_with_tracked_object_poses():
    """(N, 7) per-frame object poses: the cube rides in the hand between grasp and release."""
    demo, truth, objects = _pick_and_place(seed=6)
    cube = np.tile(objects["cube"], (demo.n_samples, 1))
    held = slice(truth[0, 0] + 1, truth[2, 0] + 1)
    cube[held, :3] = demo.positions[held] - [0.0, 0.0, 0.0]  # grasped at the TCP
    tracked = {"cube": cube + np.r_[1e-3 * np.ones(3), np.zeros(4)], "target": objects["target"]}
    segments = segment_demonstration(demo, embedding="object_relative", objects=tracked)
    found = _boundaries(segments)
    assert len(found) == 3
    assert np.max(_relative_errors(found, truth, demo.n_samples)) <= TOL


def test_gripper_events_always_cut():
    demo, truth, objects = _pick_and_place(seed=7)
    no_cut = segment_demonstration(demo, embedding="pose", cut_on_gripper=False)
    assert "gripper" not in [s.reason for s in no_cut]
    # an event in a monotone stretch, with no geometric cue, still cuts
    d = generate_demo("book_placing", seed=0)
    g = np.zeros(d.n_samples, bool)
    g[200:] = True
    d2 = Demonstration(t=d.t, positions=d.positions, quaternions=d.quaternions, gripper=g)
    segs = segment_demonstration(d2, embedding="pose")
    assert [s.reason for s in segs] == ["gripper", "end"] and segs[0].goal_index == 199
    assert segs[0].gripper_after is True
    np.testing.assert_array_equal(gripper_events(g), [200])
    # events too close to each other raise; events at the very ends are absorbed
    g3 = g.copy()
    g3[204:] = False
    d3 = Demonstration(t=d.t, positions=d.positions, quaternions=d.quaternions, gripper=g3)
    with pytest.raises(DemonstrationError, match="debounce"):
        segment_demonstration(d3, embedding="pose")
    g4 = np.zeros(d.n_samples, bool)
    g4[-3:] = True  # closes in the last frames
    d4 = Demonstration(t=d.t, positions=d.positions, quaternions=d.quaternions, gripper=g4)
    segs = segment_demonstration(d4, embedding="pose")
    assert segs[-1].reason == "end" and segs[-1].gripper_after is True


def test_generated_demos():
    for seed in range(3):
        # book placing: one monotone approach to the shelf
        d = generate_demo("book_placing", seed=seed)
        assert len(segment_demonstration(d, embedding="pose")) == 1
        # pouring: turning back upright heads away from the tilted pose, so the pour (the
        # 0.5 s hold at full tilt, 4.2-4.7 s) is a sub-goal
        d = generate_demo("pouring", seed=seed)
        segs = segment_demonstration(d, embedding="pose")
        assert [s.reason for s in segs] == ["uvd", "end"]
        assert 4.2 <= d.t[segs[0].goal_index] <= 4.7


@pytest.mark.data
def test_recorded_single_step_demos_are_not_cut(datasets_dir):
    """Real human book-placing demonstrations (one step each): no spurious sub-goals."""
    from emp_core.data.datasets import franka_h5_demo_names, load_franka_h5
    from emp_core.data.preprocess import preprocess

    path = datasets_dir / "se3_demos" / "book_placing.h5"
    for name in franka_h5_demo_names(path):
        demo = load_franka_h5(path, name)
        assert len(segment_demonstration(demo, embedding="pose")) == 1, name
        assert len(segment_demonstration(preprocess(demo), embedding="pose")) == 1, name


def test_embeddings_and_sources(tmp_path):
    demo, truth, objects = _pick_and_place(seed=8)
    E = embed_pose(demo)
    assert E.shape == (demo.n_samples, 12)
    # rotation part measures 2 s sin(theta / 2): a 90 deg yaw at s = 0.1 m/rad
    qa = demo.quaternions[0]
    qb = quat_multiply(quaternion_from_rotvec([0, 0, np.pi / 2]), qa)
    da = Demonstration.from_arrays(np.arange(10) * 0.1, np.zeros((10, 3)), np.tile(qa, (10, 1)))
    db = Demonstration.from_arrays(np.arange(10) * 0.1, np.zeros((10, 3)), np.tile(qb, (10, 1)))
    assert np.linalg.norm(embed_pose(da)[0] - embed_pose(db)[0]) == pytest.approx(
        2 * 0.1 * np.sin(np.pi / 4))
    # sign invariance
    dneg = Demonstration.from_arrays(np.arange(10) * 0.1, np.zeros((10, 3)), -np.tile(qa, (10, 1)))
    np.testing.assert_allclose(embed_pose(dneg), embed_pose(da), atol=1e-15)
    # object_relative with static objects preserves pose distances; without objects = pose
    Eo = embed_object_relative(demo, objects)
    i, j = 100, 400
    assert np.linalg.norm(Eo[i] - Eo[j]) == pytest.approx(np.linalg.norm(E[i] - E[j]))
    np.testing.assert_array_equal(embed_object_relative(demo, None), E)
    ref = segment_demonstration(demo, embedding="pose")
    assert segment_demonstration(demo, embedding=E) == ref
    assert segment_demonstration(demo, embedding=lambda d: embed_pose(d)) == ref
    path = tmp_path / "emb.npy"
    np.save(path, E)
    assert segment_demonstration(demo, embedding=path) == ref
    assert segment_demonstration(demo, embedding=str(path)) == ref
    assert demonstration_embedding(demo, "pose+gripper").shape == (demo.n_samples, 13)


def test_bad_inputs_raise(tmp_path):
    demo, truth, objects = _pick_and_place(seed=9)
    with pytest.raises(InvalidInputError, match="shape"):
        segment_uvd(np.zeros(10))
    with pytest.raises(InvalidInputError, match="NaN"):
        segment_uvd(np.full((10, 2), np.nan))
    with pytest.raises(InvalidInputError, match="gamma"):
        segment_uvd(np.zeros((10, 2)), gamma=0.0)
    with pytest.raises(InvalidInputError, match="min_segment_len"):
        segment_uvd(np.zeros((10, 2)), min_segment_len=1)
    with pytest.raises(InvalidInputError, match="smooth_window"):
        segment_uvd(np.zeros((10, 2)), smooth_window=-1)
    with pytest.raises(InvalidInputError, match="Unknown embedding"):
        segment_demonstration(demo, embedding="dinov2")
    with pytest.raises(InvalidInputError, match="one row per sample"):
        segment_demonstration(demo, embedding=np.zeros((5, 3)))
    with pytest.raises(InvalidInputError, match="Cannot read"):
        segment_demonstration(demo, embedding=tmp_path / "missing.npy")
    with pytest.raises(InvalidInputError, match="pose of object 'cube'"):
        segment_demonstration(demo, objects={"cube": np.zeros(6)})
    with pytest.raises(InvalidInputError, match="Demonstration"):
        segment_demonstration(demo.positions)
    with pytest.raises(InvalidInputError, match="goal_index"):
        Segment(5, 10, 12, "uvd")
    with pytest.raises(InvalidInputError, match="reason"):
        Segment(0, 10, 9, "because")
    with pytest.raises(DemonstrationError, match="need >= 10"):
        split_demonstration(demo, [Segment(0, 5, 4, "uvd")])
    with pytest.raises(InvalidInputError, match="past the last"):
        split_demonstration(demo, [Segment(0, demo.n_samples + 5, demo.n_samples + 4, "end")])
