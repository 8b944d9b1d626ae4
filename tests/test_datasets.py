"""Tests of emp_core.data.datasets: locating the data sets, the real files in data/, and bad files."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io

import emp_core.data.datasets
from emp_core.data.datasets import (
    CLFD_DT,
    DATASETS_ENV,
    UMI_DT,
    find_datasets_dir,
    franka_h5_demo_names,
    lasa_motion_names,
    load_clfd_npy,
    load_demo,
    load_franka_h5,
    load_lasa,
    load_umi_npy,
    require_datasets_dir,
)
from emp_core.exceptions import DemonstrationError, InvalidInputError, PolicyFileError
from emp_core.geometry.rotations import (
    matrix_from_quaternion,
    quat_xyzw_from_wxyz,
    quaternion_from_rotvec,
)

SE3 = "se3_demos"
#: The checkout emp_core is imported from (the tests run from it).
CHECKOUT = Path(emp_core.data.datasets.__file__).resolve().parents[2]


def _assert_sign_continuous(q: np.ndarray) -> None:
    assert np.min(np.sum(q[1:] * q[:-1], axis=1)) > 0.0


def _assert_demo_conventions(demo, n: int | None = None, dim: int = 3) -> None:
    if n is not None:
        assert demo.n_samples == n
    assert demo.positions.shape == (demo.n_samples, dim)
    assert demo.quaternions.shape == (demo.n_samples, 4)
    np.testing.assert_allclose(np.linalg.norm(demo.quaternions, axis=1), 1.0, atol=1e-12)
    _assert_sign_continuous(demo.quaternions)
    assert demo.quaternions[-1, 3] >= 0.0
    assert np.all(np.diff(demo.t) > 0.0)
    for arr in (demo.t, demo.positions, demo.quaternions):
        assert not arr.flags.writeable


# --------------------------------------------------------------------------- locating


def test_find_datasets_dir_priority(tmp_path, monkeypatch):
    explicit = tmp_path / "explicit"
    env = tmp_path / "env"
    for d in (explicit, env):
        d.mkdir()
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv(DATASETS_ENV, raising=False)
    # imported from a checkout: its data/ folder, whatever the working directory
    assert find_datasets_dir() == (CHECKOUT / "data").resolve()
    assert require_datasets_dir() == (CHECKOUT / "data").resolve()
    monkeypatch.setenv(DATASETS_ENV, str(env))
    assert find_datasets_dir() == env.resolve()
    assert find_datasets_dir(explicit) == explicit.resolve()
    # an explicit path that does not exist is not silently replaced by another source
    assert find_datasets_dir(tmp_path / "missing") is None
    monkeypatch.setenv(DATASETS_ENV, str(tmp_path / "missing"))
    assert find_datasets_dir() is None


def test_require_datasets_dir_names_the_ways_to_provide_the_data(tmp_path, monkeypatch):
    monkeypatch.delenv(DATASETS_ENV, raising=False)
    with pytest.raises(PolicyFileError, match=r"missing is not a directory.*data/.*EMP_DATASETS"):
        require_datasets_dir(tmp_path / "missing")
    monkeypatch.setenv(DATASETS_ENV, str(tmp_path / "gone"))
    with pytest.raises(PolicyFileError, match=r"\$EMP_DATASETS=.*gone is not a directory"):
        require_datasets_dir()
    with pytest.raises(PolicyFileError, match="Data sets not found"):
        lasa_motion_names()


def _copy_core(root: Path) -> Path:
    """A copy of the ``emp_core`` package in ``root`` (a fake checkout or site-packages)."""
    shutil.copytree(
        CHECKOUT / "emp_core", root / "emp_core", ignore=shutil.ignore_patterns("__pycache__")
    )
    return root


def _lookup(root: Path, cwd: Path) -> str:
    """What ``find_datasets_dir()`` returns in a process importing ``emp_core`` from ``root``."""
    env = {k: v for k, v in os.environ.items() if k != DATASETS_ENV}
    env["PYTHONPATH"] = str(root)
    code = (
        "import emp_core.data.datasets as d; "
        f"assert d.__file__.startswith({str(root)!r}), d.__file__; "
        "print(d.find_datasets_dir())"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout.strip()


def test_lookup_never_consults_shared(tmp_path):
    """A checkout without data/ does not fall back to ../shared/datasets (nor ./shared/...)."""
    for sub in ("lasa", "se3_demos"):
        (tmp_path / "shared" / "datasets" / sub).mkdir(parents=True)
    proj = _copy_core(tmp_path / "proj")
    (proj / "pyproject.toml").write_text("[project]\nname = 'fake-checkout'\n")
    assert _lookup(proj, cwd=proj) == "None"
    assert _lookup(proj, cwd=tmp_path) == "None"


def test_lookup_finds_the_checkout_data_from_any_directory(tmp_path):
    proj = _copy_core(tmp_path / "proj")
    (proj / "pyproject.toml").write_text("[project]\nname = 'fake-checkout'\n")
    (proj / "data" / "lasa").mkdir(parents=True)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    assert _lookup(proj, cwd=elsewhere) == str((proj / "data").resolve())


def test_lookup_in_an_installed_package_finds_nothing(tmp_path):
    """site-packages has no pyproject.toml: a data/ folder there is not taken for ours."""
    site = _copy_core(tmp_path / "site-packages")
    (site / "data" / "lasa").mkdir(parents=True)
    assert _lookup(site, cwd=tmp_path) == "None"


# --------------------------------------------------------------------------- LASA


def test_lasa_motion_names(datasets_dir):
    names = lasa_motion_names(datasets_dir)
    assert len(names) == 30
    assert "CShape" in names and "heee" in names
    assert names == lasa_motion_names(datasets_dir / "lasa")  # root or lasa folder


def test_load_lasa_units_and_time(datasets_dir):
    demos = load_lasa("CShape", datasets_dir)
    raw = scipy.io.loadmat(datasets_dir / "lasa" / "CShape.mat", simplify_cells=True)["demos"]
    assert len(demos) == 7
    for i, (d, r) in enumerate(zip(demos, raw, strict=True)):
        _assert_demo_conventions(d, n=1000, dim=2)
        assert d.name == "CShape" and d.meta["index"] == i
        np.testing.assert_allclose(d.positions, r["pos"].T / 1000.0, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(d.t, r["t"])
        np.testing.assert_allclose(d.quaternions, np.tile([0, 0, 0, 1.0], (1000, 1)), atol=0)
        np.testing.assert_allclose(d.positions[-1], 0.0, atol=1e-12)  # attractor at the origin
        assert 0.02 < np.max(np.abs(d.positions)) < 0.1  # tens of mm, in metres
        np.testing.assert_allclose(d.meta["velocities"], r["vel"].T / 1000.0, atol=1e-15)
    assert (
        load_lasa(datasets_dir / "lasa" / "CShape.mat")[3].positions[0, 0]
        == demos[3].positions[0, 0]
    )


def test_every_lasa_motion_loads(datasets_dir):
    for name in lasa_motion_names(datasets_dir):
        demos = load_lasa(name, datasets_dir)
        assert len(demos) == 7, name
        assert all(d.positions.shape == (1000, 2) for d in demos), name


def test_lasa_unknown_motion(datasets_dir):
    with pytest.raises(PolicyFileError, match="Unknown LASA motion 'NoSuchShape'"):
        load_lasa("NoSuchShape", datasets_dir)


# --------------------------------------------------------------------------- Franka h5


def test_franka_h5_all_demos(datasets_dir):
    path = datasets_dir / SE3 / "book_placing.h5"
    names = franka_h5_demo_names(path)
    assert names == [f"demo_{i:03d}" for i in range(1, 6)]
    with h5py.File(path, "r") as f:
        for name in names:
            g = f[name]
            d = load_franka_h5(path, name)
            n = int(g.attrs["n_samples"])
            _assert_demo_conventions(d, n=n)
            assert d.name == f"book_placing/{name}"
            np.testing.assert_array_equal(d.t, g["t_robot"][()])
            np.testing.assert_array_equal(d.positions, g["ee_pos"][()])
            raw_q = g["ee_quat_xyzw"][()]
            # the raw data contains an antipodal flip; the loaded sequence is +-raw row-wise
            assert np.min(np.sum(raw_q[1:] * raw_q[:-1], axis=1)) < 0.0
            np.testing.assert_allclose(
                np.abs(np.sum(d.quaternions * raw_q, axis=1)), 1.0, atol=1e-12
            )
            # 10 ms nominal with ~20 ms gaps; duration as in the attributes
            dt = np.diff(d.t)
            assert abs(np.median(dt) - 0.01) < 1e-3 and 0.015 < dt.max() < 0.03
            assert abs(d.duration - float(g.attrs["duration_s"])) < 0.02
            # joint data in meta, read-only
            assert d.meta["q"].shape == (n, 7) and d.meta["tau_ext"].shape == (n, 7)
            with pytest.raises(ValueError):
                d.meta["q"][0, 0] = 1.0
            assert 0.5 < d.path_length() < 0.7
            assert np.radians(75) < d.rotation_angle() < np.radians(90)


def test_franka_h5_quaternion_matches_o_t_ee(datasets_dir):
    path = datasets_dir / SE3 / "book_placing.h5"
    with h5py.File(path, "r") as f:
        o_t_ee = f["demo_003"]["O_T_EE"][()]
    d = load_franka_h5(path, "demo_003")
    # column-major: the 16 numbers are the columns of the 4x4 matrix one after the other
    ee2base = o_t_ee.reshape(-1, 4, 4, order="C").transpose(0, 2, 1)
    np.testing.assert_allclose(ee2base[:, 3], np.tile([0, 0, 0, 1.0], (d.n_samples, 1)), atol=0)
    np.testing.assert_allclose(ee2base[:, :3, 3], d.positions, atol=1e-12)
    np.testing.assert_allclose(matrix_from_quaternion(d.quaternions), ee2base[:, :3, :3], atol=5e-5)
    # reading it row-major instead would be a different (wrong) rotation
    wrong = o_t_ee.reshape(-1, 4, 4)[:, :3, :3]
    assert np.max(np.abs(matrix_from_quaternion(d.quaternions) - wrong)) > 0.5
    assert d.meta["o_t_ee_quat_error_rad"] < 1e-4
    np.testing.assert_allclose(d.meta["ee2base"], ee2base, atol=0)


# --------------------------------------------------------------------------- npy files


def test_umi(datasets_dir):
    path = datasets_dir / SE3 / "umi_traj1.npy"
    raw = np.load(path)
    d = load_umi_npy(path)
    _assert_demo_conventions(d, n=250)
    np.testing.assert_allclose(d.t, np.arange(250) * UMI_DT, atol=1e-12)
    np.testing.assert_array_equal(d.positions, raw[:, :3, 3])
    # the raw rotation blocks are off by ~1e-3; ours are exact rotations close to them
    assert 1e-4 < d.meta["max_orthonormality_error"] < 5e-3
    np.testing.assert_allclose(matrix_from_quaternion(d.quaternions), raw[:, :3, :3], atol=3e-3)
    assert 0.5 < d.path_length() < 0.7


@pytest.mark.parametrize("fname", ["bottle2shelf.npy", "pouring_clfd.npy"])
def test_clfd(datasets_dir, fname):
    path = datasets_dir / SE3 / fname
    raw = np.load(path)
    assert raw.shape == (9, 1000, 7)
    for idx in (0, 8):
        d = load_clfd_npy(path, demo_index=idx)
        _assert_demo_conventions(d, n=1000)
        np.testing.assert_allclose(d.positions, raw[idx, :, :3] / 100.0, atol=1e-15)
        q_raw = quat_xyzw_from_wxyz(raw[idx, :, 3:])
        np.testing.assert_allclose(np.abs(np.sum(d.quaternions * q_raw, axis=1)), 1.0, atol=1e-9)
        np.testing.assert_allclose(np.diff(d.t), CLFD_DT, atol=1e-12)
        assert 0.6 < d.path_length() < 0.8  # metres (the file is in cm)
        speed = np.linalg.norm(d.velocities(), axis=1)
        assert 0.05 < speed.max() < 0.3  # plausible human speeds with dt = 0.01 s
    # all demos of a file end at the same point
    ends = np.array([load_clfd_npy(path, demo_index=i).positions[-1] for i in range(9)])
    assert np.max(np.ptp(ends, axis=0)) < 1e-6
    with pytest.raises(InvalidInputError, match="demo_index 9 out of range for 9 demos"):
        load_clfd_npy(path, demo_index=9)


def test_load_demo_dispatch(datasets_dir):
    se3 = datasets_dir / SE3
    pairs = [
        (load_demo(se3 / "book_placing.h5"), load_franka_h5(se3 / "book_placing.h5", "demo_001")),
        (
            load_demo(se3 / "book_placing.h5", demo="demo_002"),
            load_franka_h5(se3 / "book_placing.h5", "demo_002"),
        ),
        (load_demo(se3 / "umi_traj1.npy"), load_umi_npy(se3 / "umi_traj1.npy")),
        (
            load_demo(se3 / "pouring_clfd.npy", demo_index=2),
            load_clfd_npy(se3 / "pouring_clfd.npy", 2),
        ),
        (
            load_demo(datasets_dir / "lasa" / "Sine.mat", demo_index=4),
            load_lasa("Sine", datasets_dir)[4],
        ),
    ]
    for a, b in pairs:
        assert a.name == b.name
        np.testing.assert_array_equal(a.t, b.t)
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.quaternions, b.quaternions)


# --------------------------------------------------------------------------- files we write


def _write_h5(path: Path, n: int = 50, flip_at: int = 20, **override) -> dict[str, np.ndarray]:
    """A small Franka-like file: rotation about z at 0.5 rad/s, O_T_EE column-major."""
    t = 100.0 + 0.01 * np.arange(n)
    pos = np.stack([0.4 + 0.1 * t / t[-1], np.zeros(n), 0.3 * np.ones(n)], axis=1)
    q = quaternion_from_rotvec(np.outer(0.5 * (t - t[0]), [0.0, 0.0, 1.0]) + [np.pi, 0, 0])
    ee2base = np.tile(np.eye(4), (n, 1, 1))
    ee2base[:, :3, :3] = matrix_from_quaternion(q)
    ee2base[:, :3, 3] = pos
    q_file = q.copy()
    q_file[flip_at:] *= -1.0
    data = {
        "t_robot": t,
        "ee_pos": pos,
        "ee_quat_xyzw": q_file,
        "O_T_EE": ee2base.transpose(0, 2, 1).reshape(n, 16),
        "q": np.zeros((n, 7)),
    }
    data.update(override)
    with h5py.File(path, "w") as f:
        g = f.create_group("demo_001")
        for k, v in data.items():
            if v is not None:
                g[k] = v
    return data


def test_h5_written_file_roundtrip(tmp_path):
    path = tmp_path / "demo.h5"
    data = _write_h5(path)
    d = load_demo(path)
    _assert_demo_conventions(d, n=50)
    np.testing.assert_allclose(
        np.abs(np.sum(d.quaternions * data["ee_quat_xyzw"], axis=1)), 1.0, atol=1e-12
    )
    assert franka_h5_demo_names(path) == ["demo_001"]


def test_h5_errors(tmp_path):
    missing = tmp_path / "nope.h5"
    with pytest.raises(PolicyFileError, match="not found"):
        load_franka_h5(missing)
    good = tmp_path / "good.h5"
    _write_h5(good)
    truncated = tmp_path / "truncated.h5"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(PolicyFileError, match="malformed or truncated"):
        load_franka_h5(truncated)
    with pytest.raises(PolicyFileError, match="malformed or truncated"):
        load_demo(truncated)
    with pytest.raises(PolicyFileError, match="No demonstration group 'demo_009'"):
        load_franka_h5(good, "demo_009")

    cases = [
        ({"ee_pos": None}, PolicyFileError, "lacks the required dataset 'ee_pos'"),
        ({"ee_pos": np.zeros((50, 2))}, PolicyFileError, r"expected ee_pos with shape \(50, 3\)"),
        ({"q": np.zeros((50, 6))}, PolicyFileError, r"expected q with shape \(50, 7\)"),
        (
            {"ee_quat_xyzw": np.tile([0, 0, 0, 1.0], (50, 1))},
            DemonstrationError,
            "ee_quat_xyzw disagrees with the rotation of O_T_EE",
        ),
        ({"ee_pos": np.full((50, 3), 0.5)}, DemonstrationError, "ee_pos disagrees"),
    ]
    for i, (override, exc, match) in enumerate(cases):
        p = tmp_path / f"bad{i}.h5"
        _write_h5(p, **override)
        with pytest.raises(exc, match=match):
            load_franka_h5(p)

    nan_pos = _write_h5(tmp_path / "tmp.h5")["ee_pos"].copy()
    nan_pos[7, 1] = np.nan
    _write_h5(tmp_path / "nan.h5", ee_pos=nan_pos, O_T_EE=None)
    with pytest.raises(DemonstrationError, match="ee_pos contains NaN"):
        load_franka_h5(tmp_path / "nan.h5")
    t_bad = 100.0 + 0.01 * np.arange(50)
    t_bad[30] = t_bad[29]
    _write_h5(tmp_path / "time.h5", t_robot=t_bad)
    with pytest.raises(DemonstrationError, match="strictly increasing"):
        load_franka_h5(tmp_path / "time.h5")


def test_npy_errors(tmp_path):
    poses = np.tile(np.eye(4), (30, 1, 1))
    poses[:, 0, 3] = np.linspace(0.0, 0.3, 30)
    np.save(tmp_path / "umi.npy", poses)
    d = load_demo(tmp_path / "umi.npy", dt=0.05)
    np.testing.assert_allclose(d.t[-1], 29 * 0.05)

    np.save(tmp_path / "flat.npy", np.zeros((10, 3)))
    with pytest.raises(PolicyFileError, match=r"Unsupported array shape \(10, 3\)"):
        load_demo(tmp_path / "flat.npy")
    with pytest.raises(PolicyFileError, match=r"shape \(N, 4, 4\)"):
        load_umi_npy(tmp_path / "flat.npy")
    with pytest.raises(PolicyFileError, match=r"shape \(D, N, 7\)"):
        load_clfd_npy(tmp_path / "flat.npy")

    raw = (tmp_path / "umi.npy").read_bytes()
    (tmp_path / "cut.npy").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(PolicyFileError, match="Malformed or truncated .npy"):
        load_umi_npy(tmp_path / "cut.npy")

    scaled = poses.copy()
    scaled[:, :3, :3] *= 2.0
    np.save(tmp_path / "scaled.npy", scaled)
    with pytest.raises(DemonstrationError, match="not rotations"):
        load_umi_npy(tmp_path / "scaled.npy")
    not_homog = poses.copy()
    not_homog[:, 3, 0] = 0.5
    np.save(tmp_path / "nh.npy", not_homog)
    with pytest.raises(PolicyFileError, match="not homogeneous"):
        load_umi_npy(tmp_path / "nh.npy")

    clfd = np.zeros((2, 20, 7))
    clfd[:, :, 0] = np.linspace(0.0, 30.0, 20)
    clfd[:, :, 3] = 1.0  # qw
    clfd[1, 5, 1] = np.nan
    np.save(tmp_path / "clfd.npy", clfd)
    assert load_clfd_npy(tmp_path / "clfd.npy", 0).positions[-1, 0] == pytest.approx(0.30)
    with pytest.raises(DemonstrationError, match="contains NaN"):
        load_clfd_npy(tmp_path / "clfd.npy", 1)
    with pytest.raises(InvalidInputError, match="positive sample period"):
        load_clfd_npy(tmp_path / "clfd.npy", 0, dt=0.0)
    with pytest.raises(InvalidInputError, match="Unexpected keyword"):
        load_demo(tmp_path / "clfd.npy", demo="demo_001")
    caller = clfd.copy()
    load_clfd_npy(tmp_path / "clfd.npy", 0)
    np.testing.assert_array_equal(np.load(tmp_path / "clfd.npy"), caller)


def test_other_file_errors(tmp_path):
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(PolicyFileError, match="Unknown demonstration file format"):
        load_demo(tmp_path / "notes.txt")
    with pytest.raises(PolicyFileError, match="not found"):
        load_demo(tmp_path / "absent.npy")
    with pytest.raises(PolicyFileError, match="directory"):
        load_demo(tmp_path)
    (tmp_path / "junk.mat").write_bytes(b"\x00" * 200)
    with pytest.raises(PolicyFileError, match="Malformed LASA"):
        load_lasa(tmp_path / "junk.mat")
    scipy.io.savemat(tmp_path / "other.mat", {"x": np.zeros(3)})
    with pytest.raises(PolicyFileError, match="Expected a 'demos' cell array"):
        load_lasa(tmp_path / "other.mat")
    with pytest.raises(PolicyFileError, match="Data sets not found"):
        lasa_motion_names(tmp_path / "nowhere")
