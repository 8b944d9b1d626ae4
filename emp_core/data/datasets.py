"""Loaders for the public demonstration data sets.

Every loader returns :class:`~emp_core.data.demonstration.Demonstration` objects in the project's
conventions: ``t`` (N,) [s], ``positions`` (N, 3) [m] (or (N, 2) for the planar LASA
set), ``quaternions`` (N, 4) unit (x, y, z, w), made sign-continuous along the trajectory
and flipped as a whole so that the final (attractor) quaternion has ``w >= 0``. Extra
per-sample data goes into ``Demonstration.meta`` as read-only arrays.

Locating the data: the repository ships the data sets in ``data/`` (``data/lasa``,
``data/se3_demos``, each with a README on source and licence). :func:`find_datasets_dir`
looks for the folder holding ``lasa/`` and ``se3_demos/``: an explicit path, else
``$EMP_DATASETS``, else the ``data/`` folder of the source checkout this package is imported
from. An installed wheel does not include the data sets; :func:`require_datasets_dir`
raises an error naming both ways to provide them.

What the files contain (inspected, numbers from the copies in ``data/``)
------------------------------------------------------------------------
``lasa/<Motion>.mat`` (30 motions; Khansari-Zadeh & Billard, IEEE T-RO 2011)
    MATLAB v5. ``demos``: 1x7 cell of structs with ``pos`` (2, 1000) [mm], ``vel``
    (2, 1000) [mm/s], ``acc`` (2, 1000) [mm/s^2], ``t`` (1, 1000) [s] starting at 0 and
    uniformly spaced within each demo (dt 1.3..7.2 ms, duration 1.9..7.8 s), ``dt``.
    Every demo ends exactly at the origin (the attractor). Path lengths 34..140 mm, peak
    speeds 17..69 mm/s. Loaded as 2-D positions in metres with identity orientation.

``se3_demos/book_placing.h5`` (Franka, human kinesthetic demonstrations)
    HDF5, file attributes ``schema_version='2'``, ``kv``, ``session_started_at``. Groups
    ``demo_001`` .. ``demo_005`` (attributes ``duration_s``, ``n_samples`` = 543, 452,
    457, 456, 401, ``started_at``...). Per group: ``t_robot`` (N,) [s] robot clock
    (absolute, ~49290 s); ``t_wall`` (N,) [s] host clock (jitters up to 16 ms against
    ``t_robot``: not used); ``ee_pos`` (N, 3) [m]; ``ee_quat_xyzw`` (N, 4) unit;
    ``O_T_EE`` (N, 16) column-major 4x4 ee2base (its translation equals ``ee_pos``
    exactly; its rotation agrees with ``ee_quat_xyzw`` to 5e-6 rad; its rotation block
    is orthonormal only to 2e-5, so it fails a strict 1e-5 transform check); ``q``,
    ``dq``, ``tau_J``, ``tau_ext`` (N, 7) joint positions [rad], velocities [rad/s],
    measured and external torques [N m]. Sampling: nominal 10 ms, with a 20-23 ms gap
    (one dropped sample) about every 20 samples. Quirk: each demo has exactly one
    antipodal sign flip of ``ee_quat_xyzw`` (where |w| passes 0.5), fixed here. Each
    demo starts and ends with ~0.35-1 s of standing still (speed < 3 mm/s); path length
    0.59-0.64 m, peak speed 0.27-0.31 m/s, rotation start-to-end 79-85 deg.

``se3_demos/umi_traj1.npy`` (UMI-style handheld gripper)
    (250, 4, 4) float64 homogeneous ee2world poses [m]; no time stamps (use
    dt = 0.02 s -> 5 s, mean speed 0.12 m/s). Rotation blocks are not orthonormal (up to
    1.2e-3, det 0.9988): projected onto SO(3) here (the maximum error is kept in
    ``meta``). Positions are noisy (step-to-step speed 0.04..0.27 m/s): smooth before
    differentiating. Path length 0.62 m, rotation start-to-end 19 deg.

``se3_demos/bottle2shelf.npy``, ``se3_demos/pouring_clfd.npy`` (RoboTasks / CLFD)
    (9, 1000, 7) float64: 9 demos x 1000 samples x (px, py, pz, qw, qx, qy, qz).
    Positions in CENTIMETRES (converted to metres here); quaternions SCALAR-FIRST
    (converted to xyzw; with that reading bottle2shelf starts with the gripper z axis
    pointing down and both tasks rotate about a horizontal world axis, as the tasks
    imply). No time stamps and very smooth (already resampled): samples are uniform in
    time with a speed profile from ~0.04 m/s at the start to ~0 at the end; all 9 demos
    of a file end at the same point. Path length 0.66-0.77 m per demo; we use
    ``dt = 0.01`` s (:data:`CLFD_DT`), giving 10 s demos with peak speeds 0.11 m/s
    (bottle2shelf) / 0.19 m/s (pouring), plausible for careful human demonstrations.
    Rotation start-to-end 73-93 deg (bottle2shelf), 106-116 deg (pouring, which ends
    tilted: it does not return upright).

Errors: problems with the file itself (missing, unreadable, truncated, unknown format,
missing fields, arrays of the wrong shape) raise :class:`~emp_core.exceptions.PolicyFileError`;
content that cannot form a demonstration (NaN, non-increasing time, too few samples,
inconsistent pose fields) raises :class:`~emp_core.exceptions.DemonstrationError`.
Both are ``ValueError`` subclasses.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from emp_core._validate import positive, readonly
from emp_core.exceptions import DemonstrationError, InvalidInputError, PolicyFileError
from emp_core.geometry.rotations import (
    make_sign_continuous,
    orthonormalize_rotation,
    quat_xyzw_from_wxyz,
    quaternion_distance,
    quaternion_from_matrix,
)

from .demonstration import Demonstration

__all__ = [
    "CLFD_DT",
    "UMI_DT",
    "DATASETS_ENV",
    "find_datasets_dir",
    "require_datasets_dir",
    "lasa_motion_names",
    "load_lasa",
    "franka_h5_demo_names",
    "load_franka_h5",
    "load_umi_npy",
    "load_clfd_npy",
    "load_demo",
]

#: Sample period [s] assumed for the CLFD / RoboTasks arrays (no time stamps in the files).
CLFD_DT = 0.01
#: Sample period [s] assumed for the UMI pose array (no time stamps in the file).
UMI_DT = 0.02

#: Environment variable naming a data-set folder (one holding ``lasa/`` and ``se3_demos/``).
DATASETS_ENV = "EMP_DATASETS"
_MM = 1e-3
_CM = 1e-2
# Tolerances for the consistency check of ee_quat_xyzw / ee_pos against O_T_EE.
_H5_QUAT_TOL_RAD = 1e-3
_H5_POS_TOL_M = 1e-6
# Rotation blocks further than this from orthonormal are rejected rather than projected.
_MAX_ORTHO_ERROR = 0.05

_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
_NPY_MAGIC = b"\x93NUMPY"
_MAT5_MAGIC = b"MATLAB 5.0"


# --------------------------------------------------------------------------- helpers


def _existing_file(path: str | os.PathLike) -> Path:
    p = Path(path)
    if not p.exists():
        raise PolicyFileError(f"Demonstration file not found: {p}")
    if not p.is_file():
        raise PolicyFileError(f"Expected a demonstration file, got a directory: {p}")
    return p


def _orient_quaternions(quaternions: NDArray[np.float64]) -> NDArray[np.float64]:
    """Sign-continuous (n, 4) xyzw sequence whose last quaternion has w >= 0."""
    q = make_sign_continuous(quaternions)
    if q[-1, 3] < 0.0:
        q = -q
    return q


def _build(**kwargs: Any) -> Demonstration:
    """Demonstration constructor that turns generic input errors into DemonstrationError."""
    try:
        return Demonstration(**kwargs)
    except DemonstrationError:
        raise
    except InvalidInputError as exc:
        raise DemonstrationError(str(exc)) from exc


def _sniff(path: Path) -> str:
    """'hdf5', 'npy', 'mat' or 'unknown' from the file's magic bytes."""
    try:
        with path.open("rb") as fh:
            head = fh.read(16)
    except OSError as exc:
        raise PolicyFileError(f"Cannot read demonstration file {path}: {exc}") from exc
    if head.startswith(_HDF5_MAGIC):
        return "hdf5"
    if head.startswith(_NPY_MAGIC):
        return "npy"
    if head.startswith(_MAT5_MAGIC):
        return "mat"
    return "unknown"


def _load_npy(path: Path) -> NDArray[np.float64]:
    try:
        arr = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise PolicyFileError(f"Malformed or truncated .npy file {path}: {exc}") from exc
    if not isinstance(arr, np.ndarray) or not np.issubdtype(arr.dtype, np.number):
        raise PolicyFileError(
            f"Expected a numeric array in {path}, got dtype {getattr(arr, 'dtype', None)}"
        )
    return np.asarray(arr, dtype=float)


# --------------------------------------------------------------------------- location


def _checkout_data_dir() -> Path | None:
    """``<repo>/data`` when ``emp_core`` is imported from a source checkout, else ``None``.

    A checkout is recognised by ``pyproject.toml`` next to the ``emp_core`` package; an
    installed wheel (``site-packages/emp_core``) has neither that file nor ``data/``.
    """
    root = _package_parent()
    if (root / "pyproject.toml").is_file() and (root / "data").is_dir():
        return root / "data"
    return None


def _package_parent() -> Path:
    """The folder holding the ``emp_core`` package (a checkout's root, or site-packages)."""
    return Path(__file__).resolve().parents[2]


def find_datasets_dir(explicit: str | os.PathLike | None = None) -> Path | None:
    """Locate the data-set folder (the one holding ``lasa/`` and ``se3_demos/``).

    Parameters
    ----------
    explicit : path-like, optional
        Used if given (no fall-back to the other sources when it does not exist).

    Returns
    -------
    Path or None
        The first source that is set -- ``explicit``, else ``$EMP_DATASETS``, else the
        ``data/`` folder of the source checkout this package is imported from -- resolved,
        if it is an existing directory; ``None`` otherwise (an explicit path or
        ``$EMP_DATASETS`` that does not exist is not replaced by ``data/``).
    """
    if explicit is not None:
        cand: Path | None = Path(explicit)
    elif os.environ.get(DATASETS_ENV):
        cand = Path(os.environ[DATASETS_ENV])
    else:
        cand = _checkout_data_dir()
    return cand.resolve() if cand is not None and cand.is_dir() else None


def require_datasets_dir(explicit: str | os.PathLike | None = None) -> Path:
    """:func:`find_datasets_dir`, raising when the data sets are not found.

    Raises
    ------
    PolicyFileError
        No data-set folder: the message names the source that was tried, ``$EMP_DATASETS``
        and the repository's ``data/`` folder.
    """
    found = find_datasets_dir(explicit)
    if found is not None:
        return found
    if explicit is not None:
        tried = f"{explicit} is not a directory"
    elif os.environ.get(DATASETS_ENV):
        tried = f"${DATASETS_ENV}={os.environ[DATASETS_ENV]} is not a directory"
    else:
        tried = (
            f"${DATASETS_ENV} is not set, and {_package_parent() / 'data'} is not the data/ "
            "folder of a source checkout"
        )
    raise PolicyFileError(
        f"Data sets not found ({tried}). They are in the data/ folder of the repository "
        f"(data/lasa, data/se3_demos): run from a checkout, or set ${DATASETS_ENV} to a "
        "folder holding lasa/ and se3_demos/ (an installed package does not include them)."
    )


def _lasa_dir(dataset_dir: str | os.PathLike | None) -> Path:
    root = require_datasets_dir(dataset_dir)
    # Accept the data-set root (holding lasa/) or the lasa folder itself.
    return root / "lasa" if (root / "lasa").is_dir() else root


# --------------------------------------------------------------------------- LASA


def lasa_motion_names(dataset_dir: str | os.PathLike | None = None) -> list[str]:
    """Sorted motion names (file stems, e.g. ``"CShape"``) of the LASA handwriting set.

    Parameters
    ----------
    dataset_dir : path-like, optional
        The data-set root (holding ``lasa/``) or the ``lasa`` folder itself; default
        from :func:`require_datasets_dir`.
    """
    d = _lasa_dir(dataset_dir)
    names = sorted(p.stem for p in d.glob("*.mat"))
    if not names:
        raise PolicyFileError(f"No LASA .mat files in {d}")
    return names


def load_lasa(
    path_or_name: str | os.PathLike, dataset_dir: str | os.PathLike | None = None
) -> list[Demonstration]:
    """Load the 7 demonstrations of one LASA handwriting motion.

    Parameters
    ----------
    path_or_name : str or path-like
        A ``.mat`` file, or a motion name (``"CShape"``) looked up in ``dataset_dir``.
    dataset_dir : path-like, optional
        See :func:`lasa_motion_names`; only used when a name is given.

    Returns
    -------
    list of Demonstration
        2-D demonstrations: ``positions`` (1000, 2) [m] (file mm / 1000), ``t`` from the
        file [s], identity quaternions, ``name`` = the motion name. ``meta`` holds
        ``index`` (0..6), ``velocities`` (N, 2) [m/s] and ``accelerations`` (N, 2)
        [m/s^2] from the file, and ``source``.

    Raises
    ------
    PolicyFileError
        File or motion not found, not a LASA file, or malformed.
    DemonstrationError
        A demo with NaN or non-increasing time.
    """
    p = Path(path_or_name)
    if p.suffix.lower() != ".mat" and not p.exists():
        d = _lasa_dir(dataset_dir)
        p = d / f"{path_or_name}.mat"
        if not p.exists():
            names = ", ".join(sorted(x.stem for x in d.glob("*.mat")))
            raise PolicyFileError(
                f"Unknown LASA motion {str(path_or_name)!r} in {d}; available: {names}"
            )
    p = _existing_file(p)
    import scipy.io

    try:
        mat = scipy.io.loadmat(p, simplify_cells=True)
    except Exception as exc:  # scipy raises several types for malformed files
        raise PolicyFileError(f"Malformed LASA .mat file {p}: {exc}") from exc
    demos = mat.get("demos")
    if demos is None:
        raise PolicyFileError(
            f"Expected a 'demos' cell array in LASA file {p}, got keys {sorted(mat)}"
        )
    if isinstance(demos, dict):  # a single struct is simplified to a dict
        demos = [demos]
    out = []
    motion = p.stem
    for i, d in enumerate(demos):
        if not isinstance(d, dict) or "pos" not in d or "t" not in d:
            raise PolicyFileError(f"LASA file {p}: demo {i} lacks 'pos'/'t' fields")
        pos = np.atleast_2d(np.asarray(d["pos"], dtype=float))
        t = np.ravel(np.asarray(d["t"], dtype=float))
        if pos.ndim != 2 or pos.shape[0] != 2 or pos.shape[1] != t.shape[0]:
            raise PolicyFileError(
                f"LASA file {p}: demo {i} expected pos with shape (2, {t.shape[0]}), "
                f"got {pos.shape}"
            )
        meta: dict[str, Any] = {"index": i, "source": str(p), "dataset": "lasa"}
        for key, out_key in (("vel", "velocities"), ("acc", "accelerations")):
            if key in d and np.shape(d[key]) == pos.shape:
                meta[out_key] = readonly(np.asarray(d[key], dtype=float).T * _MM)
        n = t.shape[0]
        out.append(
            _build(
                t=t,
                positions=pos.T * _MM,
                quaternions=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
                name=motion,
                meta=meta,
            )
        )
    if not out:
        raise PolicyFileError(f"LASA file {p} holds no demonstrations")
    return out


# --------------------------------------------------------------------------- Franka HDF5


def _open_h5(path: str | os.PathLike):
    import h5py

    p = _existing_file(path)
    try:
        return h5py.File(p, "r")
    except OSError as exc:
        raise PolicyFileError(
            f"Cannot open HDF5 file {p} (malformed or truncated?): {exc}"
        ) from exc


def franka_h5_demo_names(path: str | os.PathLike) -> list[str]:
    """Sorted names of the demonstration groups (``demo_001``, ...) in a Franka HDF5 file."""
    import h5py

    with _open_h5(path) as f:
        names = sorted(k for k in f if isinstance(f[k], h5py.Group) and "ee_pos" in f[k])
    if not names:
        raise PolicyFileError(f"No demonstration groups (with 'ee_pos') in {path}")
    return names


def load_franka_h5(path: str | os.PathLike, demo: str = "demo_001") -> Demonstration:
    """Load one demonstration group of a Franka HDF5 recording (e.g. ``book_placing.h5``).

    Parameters
    ----------
    path : path-like
        The HDF5 file.
    demo : str
        Group name (see :func:`franka_h5_demo_names`).

    Returns
    -------
    Demonstration
        ``t`` = ``t_robot`` [s] (robot clock, absolute), ``positions`` = ``ee_pos`` [m],
        ``quaternions`` = ``ee_quat_xyzw`` made sign-continuous (base frame), name
        ``"<file stem>/<demo>"``. ``meta`` holds read-only arrays ``q``, ``dq``, ``tau_J``,
        ``tau_ext`` (N, 7) when present, ``ee2base`` (N, 4, 4) from ``O_T_EE``,
        ``t_wall`` (N,), plus ``attrs`` (the group attributes), ``source``, ``demo``.

    Raises
    ------
    PolicyFileError
        Missing/unreadable/truncated file, unknown group, missing fields or wrong shapes.
    DemonstrationError
        Bad content (NaN, non-increasing time), or ``ee_pos``/``ee_quat_xyzw`` disagreeing
        with ``O_T_EE`` (more than 1e-6 m / 1e-3 rad).
    """
    import h5py

    with _open_h5(path) as f:
        if demo not in f or not isinstance(f[demo], h5py.Group):
            groups = ", ".join(sorted(f))
            raise PolicyFileError(f"No demonstration group {demo!r} in {path}; available: {groups}")
        g = f[demo]
        data: dict[str, NDArray] = {}
        try:
            for key in g:
                if isinstance(g[key], h5py.Dataset):
                    data[key] = np.asarray(g[key][()], dtype=float)
            attrs = {k: (v.item() if hasattr(v, "item") else v) for k, v in g.attrs.items()}
        except (OSError, KeyError, RuntimeError, TypeError, ValueError) as exc:
            raise PolicyFileError(
                f"Cannot read group {demo!r} of {path} (malformed?): {exc}"
            ) from exc
    for key in ("t_robot", "ee_pos", "ee_quat_xyzw"):
        if key not in data:
            raise PolicyFileError(f"{path}:{demo} lacks the required dataset {key!r}")
    t = data["t_robot"].ravel()
    n = t.shape[0]
    expected = {"ee_pos": (n, 3), "ee_quat_xyzw": (n, 4), "O_T_EE": (n, 16)}
    expected.update({k: (n, 7) for k in ("q", "dq", "tau_J", "tau_ext")})
    for key, shape in expected.items():
        if key in data and data[key].shape != shape:
            raise PolicyFileError(
                f"{path}:{demo} expected {key} with shape {shape}, got {data[key].shape}"
            )
    pos = data["ee_pos"]
    quat = data["ee_quat_xyzw"]
    for key, arr in (("t_robot", t), ("ee_pos", pos), ("ee_quat_xyzw", quat)):
        if not np.all(np.isfinite(arr)):
            raise DemonstrationError(f"{path}:{demo} {key} contains NaN/inf")
    meta: dict[str, Any] = {
        "source": str(path),
        "demo": demo,
        "attrs": attrs,
        "dataset": "franka_h5",
    }
    if "O_T_EE" in data:
        # Column-major 4x4 (libfranka): reshape row-major then transpose.
        ee2base = data["O_T_EE"].reshape(n, 4, 4).transpose(0, 2, 1)
        if not np.all(np.isfinite(ee2base)):
            raise DemonstrationError(f"{path}:{demo} O_T_EE contains NaN/inf")
        pos_err = float(np.max(np.abs(ee2base[:, :3, 3] - pos)))
        if pos_err > _H5_POS_TOL_M:
            raise DemonstrationError(
                f"{path}:{demo} ee_pos disagrees with the translation of O_T_EE by {pos_err:.3g} m"
            )
        ang_err = float(
            np.max(
                quaternion_distance(
                    quaternion_from_matrix(ee2base[:, :3, :3]),
                    quat / np.linalg.norm(quat, axis=1, keepdims=True),
                )
            )
        )
        if ang_err > _H5_QUAT_TOL_RAD:
            raise DemonstrationError(
                f"{path}:{demo} ee_quat_xyzw disagrees with the rotation of O_T_EE "
                f"by {ang_err:.3g} rad"
            )
        meta["ee2base"] = readonly(ee2base)
        meta["o_t_ee_quat_error_rad"] = ang_err
    for key in ("q", "dq", "tau_J", "tau_ext", "t_wall"):
        if key in data:
            meta[key] = readonly(data[key])
    try:
        q = _orient_quaternions(quat)
    except InvalidInputError as exc:
        raise DemonstrationError(f"{path}:{demo} ee_quat_xyzw: {exc}") from exc
    return _build(t=t, positions=pos, quaternions=q, name=f"{Path(path).stem}/{demo}", meta=meta)


# --------------------------------------------------------------------------- npy arrays


def _umi_from_array(arr: NDArray[np.float64], dt: float, source: str) -> Demonstration:
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise PolicyFileError(
            f"Expected UMI poses with shape (N, 4, 4) in {source}, got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise DemonstrationError(f"UMI poses in {source} contain NaN/inf")
    last_row_err = float(np.max(np.abs(arr[:, 3, :] - [0.0, 0.0, 0.0, 1.0])))
    if last_row_err > 1e-6:
        raise PolicyFileError(
            f"UMI poses in {source} are not homogeneous (last row off by {last_row_err:.3g})"
        )
    rot = arr[:, :3, :3]
    ortho_err = float(np.max(np.abs(np.einsum("nji,njk->nik", rot, rot) - np.eye(3))))
    if ortho_err > _MAX_ORTHO_ERROR or np.any(np.linalg.det(rot) <= 0.0):
        raise DemonstrationError(
            f"UMI poses in {source} are not rotations "
            f"(orthonormality error {ortho_err:.3g}, or det <= 0)"
        )
    rot = orthonormalize_rotation(rot)
    n = arr.shape[0]
    q = _orient_quaternions(quaternion_from_matrix(rot))
    meta = {"source": source, "dataset": "umi", "dt": dt, "max_orthonormality_error": ortho_err}
    return _build(
        t=np.arange(n) * dt,
        positions=arr[:, :3, 3],
        quaternions=q,
        name=Path(source).stem,
        meta=meta,
    )


def load_umi_npy(path: str | os.PathLike, dt: float = UMI_DT) -> Demonstration:
    """Load a UMI-style (N, 4, 4) array of ee2world homogeneous poses [m].

    Parameters
    ----------
    path : path-like
        ``.npy`` file with shape (N, 4, 4).
    dt : float
        Sample period [s] (the file has no time stamps); default 0.02.

    Returns
    -------
    Demonstration
        ``t = arange(N) * dt`` [s], positions [m], quaternions from the rotation blocks
        after projecting them onto SO(3) (``meta['max_orthonormality_error']`` is the
        largest deviation found).

    Raises
    ------
    PolicyFileError
        Missing/malformed file, wrong shape, non-homogeneous last row.
    DemonstrationError
        NaN, or rotation blocks too far from orthonormal (> 0.05) to be repaired.
    """
    dt = positive(dt, "sample period dt", unit="s")
    p = _existing_file(path)
    return _umi_from_array(_load_npy(p), dt, str(p))


def _clfd_from_array(
    arr: NDArray[np.float64], demo_index: int, dt: float, source: str
) -> Demonstration:
    if arr.ndim != 3 or arr.shape[2] != 7:
        raise PolicyFileError(
            f"Expected CLFD array with shape (D, N, 7) in {source}, got {arr.shape}"
        )
    n_demos = arr.shape[0]
    if not -n_demos <= int(demo_index) < n_demos:
        raise InvalidInputError(
            f"demo_index {demo_index} out of range for {n_demos} demos in {source}"
        )
    idx = int(demo_index) % n_demos
    a = arr[idx]
    if not np.all(np.isfinite(a)):
        raise DemonstrationError(f"CLFD demo {idx} in {source} contains NaN/inf")
    try:
        q = _orient_quaternions(quat_xyzw_from_wxyz(a[:, 3:7]))
    except InvalidInputError as exc:
        raise DemonstrationError(f"CLFD demo {idx} in {source}: {exc}") from exc
    meta = {"source": source, "dataset": "clfd", "index": idx, "n_demos": n_demos, "dt": dt}
    return _build(
        t=np.arange(a.shape[0]) * dt,
        positions=a[:, :3] * _CM,
        quaternions=q,
        name=f"{Path(source).stem}/{idx}",
        meta=meta,
    )


def load_clfd_npy(
    path: str | os.PathLike, demo_index: int = 0, dt: float = CLFD_DT
) -> Demonstration:
    """Load one demonstration of a RoboTasks/CLFD (D, N, 7) array.

    Parameters
    ----------
    path : path-like
        ``.npy`` with columns px, py, pz [cm], qw, qx, qy, qz (scalar first).
    demo_index : int
        Which of the D demonstrations (negative indices count from the end).
    dt : float
        Sample period [s] (no time stamps in the file); default :data:`CLFD_DT` = 0.01,
        which makes the 1000-sample demos last 10 s (see the module docstring).

    Returns
    -------
    Demonstration
        Positions [m] (cm / 100), quaternions (x, y, z, w), ``t = arange(N) * dt``.

    Raises
    ------
    PolicyFileError
        Missing/malformed file or wrong shape.
    InvalidInputError
        ``demo_index`` out of range or bad ``dt``.
    DemonstrationError
        NaN or zero quaternions.
    """
    dt = positive(dt, "sample period dt", unit="s")
    p = _existing_file(path)
    return _clfd_from_array(_load_npy(p), demo_index, dt, str(p))


# --------------------------------------------------------------------------- dispatch


def load_demo(path: str | os.PathLike, **kwargs: Any) -> Demonstration:
    """Load one demonstration from any supported file, chosen by content (magic bytes).

    * HDF5 -> :func:`load_franka_h5` (keyword ``demo``, default ``"demo_001"``, or
      ``demo_index``: the position in :func:`franka_h5_demo_names`),
    * ``.npy`` of shape (N, 4, 4) -> :func:`load_umi_npy` (keyword ``dt``),
    * ``.npy`` of shape (D, N, 7) -> :func:`load_clfd_npy` (keywords ``demo_index``, ``dt``),
    * MATLAB ``.mat`` -> one LASA demo, :func:`load_lasa` (keyword ``demo_index``, default 0).

    Raises
    ------
    PolicyFileError
        Missing file, unknown format, or an array shape none of the loaders accepts.
    InvalidInputError
        Keywords the chosen loader does not take.
    """
    p = _existing_file(path)
    kind = _sniff(p)

    def take(allowed: set[str]) -> dict[str, Any]:
        extra = set(kwargs) - allowed
        if extra:
            raise InvalidInputError(
                f"Unexpected keyword(s) {sorted(extra)} for a {kind} demonstration file {p}"
            )
        return dict(kwargs)

    if kind == "hdf5":
        kw = take({"demo", "demo_index"})
        if "demo_index" in kw:
            if "demo" in kw:
                raise InvalidInputError("Give the HDF5 group as demo or demo_index, not both")
            names = franka_h5_demo_names(p)
            i = int(kw.pop("demo_index"))
            if not -len(names) <= i < len(names):
                raise InvalidInputError(
                    f"demo_index {i} out of range for {len(names)} demos in {p}"
                )
            kw["demo"] = names[i]
        return load_franka_h5(p, **kw)
    if kind == "mat":
        kw = take({"demo_index"})
        demos = load_lasa(p)
        i = int(kw.get("demo_index", 0))
        if not -len(demos) <= i < len(demos):
            raise InvalidInputError(f"demo_index {i} out of range for {len(demos)} demos in {p}")
        return demos[i]
    if kind == "npy":
        arr = _load_npy(p)
        if arr.ndim == 3 and arr.shape[1:] == (4, 4):
            kw = take({"dt"})
            dt = positive(kw.get("dt", UMI_DT), "sample period dt", unit="s")
            return _umi_from_array(arr, dt, str(p))
        if arr.ndim == 3 and arr.shape[2] == 7:
            kw = take({"demo_index", "dt"})
            dt = positive(kw.get("dt", CLFD_DT), "sample period dt", unit="s")
            return _clfd_from_array(arr, kw.get("demo_index", 0), dt, str(p))
        raise PolicyFileError(
            f"Unsupported array shape {arr.shape} in {p}: "
            "expected (N, 4, 4) poses or (D, N, 7) CLFD demos"
        )
    raise PolicyFileError(
        f"Unknown demonstration file format: {p} (expected HDF5, .npy or MATLAB .mat)"
    )
