"""Object symmetries: group tables, the nearest equivalent pose, parsing, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import quat_multiply, quaternion_distance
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
