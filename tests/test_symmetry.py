"""Object symmetries: group tables, the nearest equivalent pose, parsing, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import quat_multiply, quaternion_distance, quaternion_from_rotvec
from emp_core.geometry.symmetry import (
    SYMMETRY_GROUPS,
    canonical_pose,
    canonical_poses,
    parse_symmetries,
    symmetry_rotations,
)


def _pose(p, rot: Rotation) -> np.ndarray:
    return np.concatenate([np.asarray(p, dtype=float), rot.as_quat()])


def _in_group(q_a, q_b, group: str) -> bool:
    """q_b = q_a g for some g of the (finite) group, up to sign."""
    d = quat_multiply(q_a * np.array([-1.0, -1.0, -1.0, 1.0]), q_b)
    G = symmetry_rotations(group)
    return bool(np.max(np.abs(G @ d)) > 1.0 - 1e-9)


@pytest.mark.parametrize("group, n", [("none", 1), ("z2", 2), ("z4", 4), ("cube", 24)])
def test_finite_groups_are_closed_proper_rotation_groups(group, n):
    G = symmetry_rotations(group)
    assert G.shape == (n, 4)
    assert np.allclose(np.linalg.norm(G, axis=1), 1.0)
    # distinct elements (as rotations), closed under composition
    assert all(quaternion_distance(G[i], G[j]) > 1e-6 for i in range(n) for j in range(i))
    for a in G:
        for b in G:
            ab = quat_multiply(a, b)
            assert np.max(np.abs(G @ ab)) > 1.0 - 1e-9
    with pytest.raises(ValueError):
        G[0, 0] = 1.0  # read-only tables


def test_tipped_cube_maps_back_to_an_upright_frame_near_the_reference():
    rng = np.random.default_rng(3)
    reference = _pose([0.5, 0.2, 0.02], Rotation.from_euler("z", 20, degrees=True))
    for _ in range(50):
        yaw = rng.uniform(-40, 40)
        face = Rotation.from_euler(rng.choice(["x", "y"]), rng.choice([90, -90, 180]), degrees=True)
        measured = _pose([0.52, 0.21, 0.02], Rotation.from_euler("z", yaw, degrees=True) * face)
        out = canonical_pose(measured, reference, "cube")
        assert np.array_equal(out[:3], measured[:3])
        R = Rotation.from_quat(out[3:])
        assert np.allclose(R.apply([0.0, 0.0, 1.0]), [0.0, 0.0, 1.0], atol=1e-9)  # upright
        # its yaw is the cube's yaw (mod 90 deg) nearest the reference's 20 deg
        nearest = min(abs(yaw + 90.0 * k - 20.0) for k in (-1, 0, 1))
        assert np.degrees(quaternion_distance(out[3:], reference[3:])) == pytest.approx(
            nearest, abs=1e-6
        )
        assert _in_group(measured[3:], out[3:], "cube")
        assert np.dot(out[3:], reference[3:]) >= 0.0


@pytest.mark.parametrize("group", ["z2", "z4", "cube"])
def test_result_is_an_equivalent_and_never_farther_than_the_measurement(group):
    rng = np.random.default_rng(11)
    for _ in range(100):
        measured = _pose(rng.uniform(-0.5, 0.5, 3), Rotation.random(random_state=rng))
        reference = _pose(np.zeros(3), Rotation.random(random_state=rng))
        out = canonical_pose(measured, reference, group)
        assert _in_group(measured[3:], out[3:], group)
        assert quaternion_distance(out[3:], reference[3:]) <= (
            quaternion_distance(measured[3:], reference[3:]) + 1e-12
        )
        # best over the whole group
        best = min(
            quaternion_distance(quat_multiply(measured[3:], g), reference[3:])
            for g in symmetry_rotations(group)
        )
        assert quaternion_distance(out[3:], reference[3:]) == pytest.approx(best, abs=1e-9)


def test_continuous_z_symmetry_keeps_the_tilt_and_removes_the_spin():
    reference = _pose([0, 0, 0], Rotation.from_euler("z", 10, degrees=True))
    tilt = Rotation.from_euler("x", 25, degrees=True)
    for spin in (-170.0, -60.0, 0.0, 35.0, 120.0, 179.0):
        measured = _pose([0.3, 0.1, 0.05], tilt * Rotation.from_euler("z", spin, degrees=True))
        out = canonical_pose(measured, reference, "z")
        R = Rotation.from_quat(out[3:])
        # the object's axis is where it was measured (z symmetry keeps it)
        assert np.allclose(R.apply([0, 0, 1]), tilt.apply([0, 0, 1]), atol=1e-9)
        # and no spin about that axis does better
        spins = np.linspace(-np.pi, np.pi, 721)
        cand = [
            quaternion_distance(
                (Rotation.from_quat(measured[3:]) * Rotation.from_rotvec([0, 0, s])).as_quat(),
                reference[3:],
            )
            for s in spins
        ]
        assert quaternion_distance(out[3:], reference[3:]) <= min(cand) + 1e-9
    # a pure spin is undone exactly
    spun = _pose([0, 0, 0], Rotation.from_euler("z", 95, degrees=True))
    assert quaternion_distance(canonical_pose(spun, reference, "z")[3:], reference[3:]) < 1e-9


def test_none_and_mapping_helpers_copy_and_leave_inputs_alone():
    measured = _pose([0.1, 0.2, 0.3], Rotation.from_euler("x", 90, degrees=True))
    keep = measured.copy()
    ref = _pose([0, 0, 0], Rotation.identity())
    out = canonical_pose(measured, ref, "none")
    assert np.allclose(out, measured) and out is not measured
    poses = {"cube": measured, "box": measured}
    mapped = canonical_poses(poses, {"cube": ref, "box": ref}, {"cube": "cube"})
    assert np.array_equal(measured, keep)
    assert np.allclose(mapped["box"], measured)  # no symmetry given: unchanged
    assert quaternion_distance(mapped["cube"][3:], ref[3:]) < 1e-9  # tipped cube -> upright
    # an object without a reference is copied
    assert np.allclose(canonical_poses(poses, {}, {"cube": "cube"})["cube"], measured)


def test_parse_symmetries():
    assert parse_symmetries("") == {}
    assert parse_symmetries(None) == {}
    assert parse_symmetries(" cube_a:cube, cube_b : cube ,") == {"cube_a": "cube", "cube_b": "cube"}
    assert parse_symmetries({"pot": "z"}) == {"pot": "z"}
    assert set(SYMMETRY_GROUPS) == {"none", "z2", "z4", "z", "cube"}
    with pytest.raises(InvalidInputError, match="Malformed symmetry entry 'cube_a'"):
        parse_symmetries("cube_a")
    with pytest.raises(InvalidInputError, match="Unknown symmetry group 'sphere'"):
        parse_symmetries("ball:sphere")


def test_bad_input_is_rejected_clearly():
    ref = _pose([0, 0, 0], Rotation.identity())
    with pytest.raises(InvalidInputError, match="Unknown symmetry group"):
        canonical_pose(ref, ref, "cubic")
    with pytest.raises(InvalidInputError, match="finite object pose"):
        canonical_pose(np.r_[np.nan, ref[1:]], ref, "cube")
    with pytest.raises(InvalidInputError, match="reference pose"):
        canonical_pose(ref, ref[:4], "cube")
    with pytest.raises(InvalidInputError, match="continuous"):
        symmetry_rotations("z")
    # an unnormalised measurement is normalised, not rejected
    out = canonical_pose(np.r_[ref[:3], 2.0 * ref[3:]], ref, "cube")
    assert np.linalg.norm(out[3:]) == pytest.approx(1.0)


def test_hysteresis_keeps_the_previous_equivalent_near_the_half_way_angle():
    reference = _pose([0, 0, 0], Rotation.identity())
    hyst = np.deg2rad(10.0)
    previous = None
    chosen = []
    # a cube yawing back and forth across 45 deg (half-way between two equivalents)
    for yaw in (40.0, 44.0, 46.0, 44.6, 47.0, 45.6, 52.0, 56.0, 44.0):
        measured = _pose([0, 0, 0], Rotation.from_euler("z", yaw, degrees=True))
        out = canonical_pose(measured, reference, "cube", previous=previous, hysteresis=hyst)
        plain = canonical_pose(measured, reference, "cube")
        assert _in_group(measured[3:], out[3:], "cube")
        # never more than the hysteresis worse than the nearest equivalent
        assert quaternion_distance(out[3:], reference[3:]) <= (
            quaternion_distance(plain[3:], reference[3:]) + hyst + 1e-9
        )
        chosen.append(round(float(Rotation.from_quat(out[3:]).as_euler("xyz", degrees=True)[2])))
        previous = out
    # it keeps the +yaw equivalent across 45 deg until 52 deg (more than 10 deg worse than
    # -38), then keeps the -yaw one when the cube comes back to 44 deg
    assert chosen == [40, 44, 46, 45, 47, 46, -38, -34, -46]
    with pytest.raises(InvalidInputError, match="hysteresis"):
        canonical_pose(reference, reference, "cube", previous=reference, hysteresis=-1.0)


# --------------------------------------------------------------------------- in the task


def _cube_task(**symmetries):
    from emp_core.tasks.task import EndConstraint, StartConstraint, Task

    pose = np.array([0.5, 0.0, 0.1, 0.0, 0.0, 0.0, 1.0])
    return Task(
        start=StartConstraint("robot"),
        end=EndConstraint("cube", pose),
        nominal_object_poses={"cube": pose},
        symmetries=symmetries,
    )


def test_task_records_symmetries_and_files_keep_them(tmp_path):
    from emp_core.tasks.task import Task

    task = _cube_task(cube="cube")
    assert dict(task.symmetries) == {"cube": "cube"}
    again = Task.from_dict(task.to_dict())
    assert dict(again.symmetries) == {"cube": "cube"}
    assert dict(Task.load(task.save(tmp_path / "t.yaml")).symmetries) == {"cube": "cube"}
    # without symmetries the file content is what it was before the field existed
    plain = _cube_task()
    assert "symmetries" not in plain.to_dict() and dict(plain.symmetries) == {}
    assert dict(_cube_task(cube="none").symmetries) == {}


@pytest.mark.parametrize(
    "symmetries, message",
    [({"shelf": "cube"}, r"symmetries name \['shelf'\]"), ({"cube": "ball"}, "Unknown symmetry")],
)
def test_task_symmetries_checked(symmetries, message):
    with pytest.raises(InvalidInputError, match=message):
        _cube_task(**symmetries)


def _reach_grasp_and_carry():
    """A 2-segment demonstration: reach the cube (gripper closes), carry it to the box."""
    from emp_core.data.demonstration import Demonstration
    from emp_core.data.synthetic import minimum_jerk

    objects = {
        "cube": np.array([0.5, -0.2, 0.1, 0.0, 0.0, 0.0, 1.0]),
        "box": np.array([0.4, 0.3, 0.1, 0.0, 0.0, 0.0, 1.0]),
    }
    start = np.array([0.3, 0.0, 0.4])
    t = np.arange(0.0, 6.0, 0.01)
    s1 = minimum_jerk(t / 3.0)[:, None]
    s2 = minimum_jerk((t - 3.0) / 3.0)[:, None]
    x = start + s1 * (objects["cube"][:3] - start) + s2 * (objects["box"][:3] - objects["cube"][:3])
    q = np.tile([1.0, 0.0, 0.0, 0.0], (t.size, 1))
    demo = Demonstration(t=t, positions=x, quaternions=q, gripper=t >= 3.0, name="carry")
    return demo, objects


@pytest.fixture(scope="module")
def carry_segments():
    from emp_core.tasks.multistep import learn_multistep_task

    demo, objects = _reach_grasp_and_carry()
    return learn_multistep_task(demo, objects, symmetries={"cube": "cube"}), demo, objects


def test_learned_multistep_task_records_each_segments_own_symmetries(carry_segments, tmp_path):
    from emp_core.tasks.multistep import learn_multistep_task
    from emp_core.tasks.taskfile import TaskBundle, load_task_file, save_task_file

    segments, demo, objects = carry_segments
    assert len(segments) >= 2
    for seg in segments:
        expected = {"cube": "cube"} if "cube" in seg.task.objects else {}
        assert dict(seg.task.symmetries) == expected
    assert not segments[-1].task.symmetries or "cube" in segments[-1].task.objects
    bundle = load_task_file(save_task_file(tmp_path / "t.npz", segments))
    assert bundle.symmetries == {"cube": "cube"} == TaskBundle(tuple(segments)).symmetries
    with pytest.raises(InvalidInputError, match=r"symmetries name \['shelf'\]"):
        learn_multistep_task(demo, objects, symmetries={"shelf": "cube"})


def test_segments_that_disagree_on_a_symmetry_are_refused(carry_segments):
    import dataclasses

    from emp_core.tasks.taskfile import TaskBundle

    segments = carry_segments[0]
    first = segments[0]
    assert "cube" in first.task.objects
    other = dataclasses.replace(
        first, task=dataclasses.replace(first.task, symmetries={"cube": "z4"})
    )
    with pytest.raises(InvalidInputError, match="disagree on the symmetry of object 'cube'"):
        TaskBundle((first, other))


def test_object_symmetries_take_the_task_groups_and_the_override():
    from emp_core.control.policy_serving import ObjectSymmetries

    nominal = {"cube": np.array([0.5, 0.0, 0.1, 0.0, 0.0, 0.0, 1.0])}
    tipped = nominal["cube"].copy()
    tipped[3:] = quaternion_from_rotvec([np.pi / 2, 0.0, 0.0])
    from_task = ObjectSymmetries("", ["cube"], nominal, 0.0, task_groups={"cube": "cube"})
    pose, mapped = from_task.map("cube", tipped)
    assert mapped and quaternion_distance(pose[3:], nominal["cube"][3:]) < 1e-9
    off = ObjectSymmetries("cube:none", ["cube"], nominal, 0.0, task_groups={"cube": "cube"})
    assert off.map("cube", tipped) == (tipped, False)
    assert ObjectSymmetries("", ["cube"], nominal, 0.0).groups == {}
