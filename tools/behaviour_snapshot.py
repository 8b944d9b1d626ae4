"""Behaviour snapshot: every number the benchmarks and the learning/adaptation pipeline
compute, saved as named float64 arrays, and a bit-for-bit comparison of two snapshots.

Made to show that a refactoring (e.g. moving ``emp_core`` modules into subpackages) changes
no numbers: dump a snapshot before and after, then compare them.

Run from the root of the checkout to snapshot (the tool always imports the project from the
checkout it lives in, ahead of any installed copy, and checks that it did)::

    python tools/behaviour_snapshot.py dump OUT.npz [--sections table1 emp_update ...]
    python tools/behaviour_snapshot.py compare BASE.npz NEW.npz

``dump`` writes ``OUT.npz`` (``numpy.savez``, one key per array, keys ``section/.../name``;
numbers as float64, integers and booleans converted exactly; strings as numpy unicode
arrays) and ``OUT.json`` (a summary: array counts per section, the headline numbers,
versions and paths). Wall-clock timings are never saved. Sections:

``table1``
    What ``python -m benchmarks.lasa_table1 --quick`` computes, by calling its functions
    with recording stand-ins for its timer (and, in ``lmi_timing``, for the solvers it
    calls): per run of both protocols the run's data, every fitted P and its violation rate;
    the aggregated violation percentages; the learned arrays of ``se3_stage_times`` (the
    clustering, P, posterior, A_k, orientation DS) and of ``lmi_timing`` (clusterings and P
    per K, the A_k of every call, cold and warm-started).
``emp_update``
    ``benchmarks.emp_update.bench_k`` for every K with its defaults (200 poses, 20
    reference poses, seed K), the elastic policy class replaced by a subclass that records
    every ``adapt``: the fitted nominal policy, its task, every adaptation's object poses,
    report and adapted policy, the non-timing numbers of the benchmark's row; plus the
    adaptations and rollouts of the morph figure's cases (K = 8).
``adaptations``
    100 seeded elastic adaptations per case (each object moved by uniform +-10 cm in x, y
    and z and turned by a uniform +-30 deg yaw about the vertical, ``default_rng((1234,
    case))``), adapted in sequence (warm starts as in use): the real book-placing demo
    (``se3_demos/book_placing.h5``, ``demo_001``), the generated book-placing demo
    (``emp_core.data.synthetic``) and the three Table II tasks (every segment adapted to each
    layout). Per adaptation: the object poses, the success flag, the report's numbers and
    the adapted policy's arrays and its velocities at 16 fixed probe poses.
``table2``
    The learned Table II tasks (``benchmarks.table2.learned``: book, cube_pouring,
    pick_and_place): every segment's policy, demonstration, task, labels and gripper width,
    the policy's velocities at probe poses and its rollout from the segment's start.

Objects are flattened into arrays by walking their (dataclass) attributes recursively,
private ones included (the derived tables a policy evaluates with); attributes and mapping
keys that hold timings (``timings``, ``latency_s``, ...) are skipped.

``compare`` prints per section the number of arrays, how many are bit-identical, the
maximum absolute and relative differences and the keys missing on either side. Exit status
0 when every array is within 1e-12 (absolute or relative, per element) and no key is
missing ("bit-identical" when all are), 1 otherwise. ``--rename REGEX=REPLACEMENT`` compares a
private attribute that moved under its new key; ``--new-ok REGEX`` accepts keys that exist only
in the new snapshot (a new field). The tool also runs in a checkout from before the subpackages
(it falls back to the old module names), so the baseline is made by copying it there. The
redesign of issue 13 was checked against dc5ff1e with::

    git worktree add /tmp/base dc5ff1e && cp tools/behaviour_snapshot.py /tmp/base/tools/
    (cd /tmp/base && python tools/behaviour_snapshot.py dump /tmp/base.npz)
    python tools/behaviour_snapshot.py dump /tmp/new.npz

    python tools/behaviour_snapshot.py compare /tmp/base.npz /tmp/new.npz \\
        --rename 'elastic_policy/_time_derivative/=elastic_policy/_samples/time_derivative/' \\
        --rename 'elastic_policy/_(V|Wx|Wz|X|Z|Zdot|label_average|labels|mean_v|t)$=elastic_policy/_samples/\\1' \\
        --new-ok 'elastic_policy/_samples/z_start$' --new-ok '/task/symmetries/'
"""

from __future__ import annotations

import os

os.environ["OPENBLAS_NUM_THREADS"] = "1"  # before numpy loads: one BLAS thread, fixed sums
os.environ.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "SHM")
os.environ.setdefault("MPLBACKEND", "Agg")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import dataclasses  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import re  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import types  # noqa: E402
from collections.abc import Callable, Iterator, Mapping, Sequence  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import scipy  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the checkout this file lives in, ahead of an installed copy

# ---- project imports: ONE block, one `from X import Y` per line (rewritten when modules move)
# isort: off
from benchmarks import emp_update  # noqa: E402
from benchmarks import lasa_table1  # noqa: E402
from benchmarks.table2 import learned  # noqa: E402

if (ROOT / "emp_core" / "ds").is_dir():
    from emp_core.ds import gmm  # noqa: E402
    from emp_core.ds import lmi  # noqa: E402
    from emp_core.data.datasets import lasa_motion_names  # noqa: E402
    from emp_core.data.datasets import require_datasets_dir  # noqa: E402
    from emp_core.adapt.elastic import ElasticMotionPolicy  # noqa: E402
    from emp_core.ds.lyapunov import violation_rate  # noqa: E402
    from emp_core.ds.policy import Se3Policy  # noqa: E402
    from emp_core.data.preprocess import preprocess  # noqa: E402
    from emp_core.geometry.rotations import quat_multiply  # noqa: E402
    from emp_core.geometry.rotations import quaternion_from_rotvec  # noqa: E402
    from emp_core.data.synthetic import generate_demo  # noqa: E402
else:  # a checkout from before the subpackages (dc5ff1e and older): the baseline
    from emp_core import gmm  # type: ignore[no-redef]  # noqa: E402
    from emp_core import lmi  # type: ignore[no-redef]  # noqa: E402
    from emp_core.datasets import lasa_motion_names  # type: ignore[no-redef]  # noqa: E402
    from emp_core.datasets import require_datasets_dir  # type: ignore[no-redef]  # noqa: E402
    from emp_core.elastic import ElasticMotionPolicy  # type: ignore[no-redef]  # noqa: E402
    from emp_core.lyapunov import violation_rate  # type: ignore[no-redef]  # noqa: E402
    from emp_core.policy import Se3Policy  # type: ignore[no-redef]  # noqa: E402
    from emp_core.preprocess import preprocess  # type: ignore[no-redef]  # noqa: E402
    from emp_core.rotations import quat_multiply  # type: ignore[no-redef]  # noqa: E402
    from emp_core.rotations import quaternion_from_rotvec  # type: ignore[no-redef]  # noqa: E402
    from emp_core.synthetic import generate_demo  # type: ignore[no-redef]  # noqa: E402
# isort: on
# ---- end of the project imports

Arrays = dict[str, np.ndarray]

PROJECT_PACKAGES = ("emp_core", "emp_ros", "emp_perception", "benchmarks", "sim")
SECTIONS = ("table1", "emp_update", "adaptations", "table2")
#: Attribute / mapping-key names whose values are wall-clock timings (never saved).
TIMING_NAMES = frozenset(
    {
        "timings",
        "latency_s",
        "stage_latency_s",
        "time_s",
        "time_s_p90",
        "elapsed_s",
        "speedup_p50",
        "load_average",
        "load_average_1_5_15",
        "load_average_1_5_15_start",
    }
)
TABLE1_QUICK_MOTIONS = 3  # --quick
TABLE1_SEED = 0  # lasa_table1 --seed default
EMP_UPDATE_POSES = 200  # emp_update --poses default
EMP_UPDATE_REFERENCE_POSES = 20  # emp_update --reference-poses default
EMP_UPDATE_SEED = 0  # emp_update --seed default (bench_k gets seed + K)
EMP_UPDATE_MORPH_K = 8  # the K of emp_update's morph figure
MORPH_MAX_STEPS = 4000
ADAPT_SEED = 1234
N_ADAPTATIONS = 100
ADAPT_SHIFT_M = 0.10
ADAPT_YAW_DEG = 30.0
N_PROBES = 16
ROLLOUT_DT = 0.01
ROLLOUT_MAX_STEPS = 3000
TABLE2_TASKS = ("book", "cube_pouring", "pick_and_place")
TOLERANCE = 1e-12


# ============================================================================ flattening


def _is_timing_name(name: str) -> bool:
    return name in TIMING_NAMES or name.endswith("_ms")


def _is_project_object(obj: Any) -> bool:
    return type(obj).__module__.split(".")[0] in PROJECT_PACKAGES


def _stored(arr: np.ndarray) -> np.ndarray:
    """Copy of ``arr`` as saved: numbers as float64 (complex as complex128), strings kept."""
    if arr.dtype.kind in "biuf":
        return np.array(arr, dtype=np.float64)
    if arr.dtype.kind == "c":
        return np.array(arr, dtype=np.complex128)
    if arr.dtype.kind == "U":
        return np.array(arr)
    raise TypeError(f"unsupported array dtype {arr.dtype}")


_SKIPPED_TYPES = (
    types.FunctionType,
    types.BuiltinFunctionType,
    types.MethodType,
    types.ModuleType,
    functools.partial,
    type,
)


class Flattener:
    """Turns nested objects into ``{key: array}``; remembers the types it did not enter."""

    def __init__(self) -> None:
        self.skipped: set[str] = set()

    def __call__(self, obj: Any, prefix: str, out: Arrays) -> Arrays:
        self._walk(obj, prefix, out, frozenset())
        return out

    def _walk(self, obj: Any, key: str, out: Arrays, path: frozenset[int]) -> None:
        if obj is None or isinstance(obj, _SKIPPED_TYPES):
            return
        if isinstance(obj, (bool, int, float, complex, np.number, np.bool_)):
            out[key] = _stored(np.asarray(obj))
        elif isinstance(obj, (str, Path)):
            out[key] = np.array(str(obj))
        elif isinstance(obj, np.ndarray):
            self._walk_array(obj, key, out, path)
        elif isinstance(obj, Mapping):
            self._walk_items(((str(k), v) for k, v in obj.items()), key, out, path)
        elif isinstance(obj, (list, tuple)):
            self._walk_sequence(obj, key, out, path)
        elif dataclasses.is_dataclass(obj) or _is_project_object(obj):
            if id(obj) not in path:  # (no cycles)
                self._walk_items(_attributes(obj), key, out, path | {id(obj)})
        else:
            self.skipped.add(f"{type(obj).__module__}.{type(obj).__qualname__}")

    def _walk_array(self, arr: np.ndarray, key: str, out: Arrays, path: frozenset[int]) -> None:
        if arr.dtype.kind == "O":
            self._walk_sequence(arr.tolist(), key, out, path)
        else:
            out[key] = _stored(arr)

    def _walk_items(self, items: Any, key: str, out: Arrays, path: frozenset[int]) -> None:
        for name, value in sorted(items, key=lambda kv: kv[0]):
            if not _is_timing_name(name):
                self._walk(value, f"{key}/{name}", out, path)

    def _walk_sequence(self, seq: Sequence, key: str, out: Arrays, path: frozenset[int]) -> None:
        if all(isinstance(v, (bool, int, float, np.number, np.bool_)) for v in seq):
            out[key] = _stored(np.asarray(seq, dtype=np.float64).reshape(len(seq)))
            return
        for i, value in enumerate(seq):
            self._walk(value, f"{key}/{i}", out, path)


def _attributes(obj: Any) -> list[tuple[str, Any]]:
    """(name, value) of an object's instance attributes and dataclass fields."""
    attrs = dict(vars(obj)) if hasattr(obj, "__dict__") else {}
    for name in getattr(type(obj), "__slots__", ()):
        if hasattr(obj, name):
            attrs.setdefault(name, getattr(obj, name))
    if dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            attrs.setdefault(f.name, getattr(obj, f.name))
    return [(k, v) for k, v in attrs.items() if not k.startswith("__")]


FLATTEN = Flattener()


def flatten(obj: Any, prefix: str, out: Arrays | None = None) -> Arrays:
    """``obj``'s arrays under ``prefix`` (added to ``out`` when given)."""
    return FLATTEN(obj, prefix, {} if out is None else out)


# ============================================================================ recording


@contextlib.contextmanager
def patched(owner: Any, name: str, value: Any) -> Iterator[None]:
    """``owner.name = value`` for the duration of the block."""
    old = getattr(owner, name)
    setattr(owner, name, value)
    try:
        yield
    finally:
        setattr(owner, name, old)


def _call_label(fn: Callable, kwargs: Mapping[str, Any]) -> str:
    name = getattr(fn, "__name__", type(fn).__name__)
    return name + ("_" + "_".join(sorted(kwargs)) if kwargs else "")


class CallLog:
    """Records the calls made through its stand-ins: the result of every call and each
    array argument the first time it is passed (by identity), under ``prefix/group/NN_label``."""

    def __init__(self, prefix: str) -> None:
        self.prefix = prefix
        self.group = ""
        self.arrays: Arrays = {}
        self.results: list[tuple[str, str, Any]] = []  # (group, label, result)
        self._count = 0
        self._seen: dict[int, Any] = {}  # id -> object (kept alive: ids stay unique)

    def start_group(self, group: str, known_inputs: Sequence[Any] = ()) -> None:
        """Number calls from 0 under ``group``; ``known_inputs`` are saved elsewhere."""
        self.group, self._count = group, 0
        for a in known_inputs:
            self._seen[id(a)] = a

    def record(self, fn: Callable, args: Sequence[Any], kwargs: Mapping[str, Any], result: Any):
        label = _call_label(fn, kwargs)
        key = "/".join(p for p in (self.prefix, self.group, f"{self._count:02d}_{label}") if p)
        self._count += 1
        named = [(f"arg{i}", a) for i, a in enumerate(args)] + sorted(kwargs.items())
        for name, a in named:
            if isinstance(a, np.ndarray) and id(a) not in self._seen:
                self._seen[id(a)] = a
                flatten(a, f"{key}/{name}", self.arrays)
        flatten(result, f"{key}/result", self.arrays)
        self.results.append((self.group, label, result))
        return result

    def timed(self, fn: Callable, repeat: int, *args: Any, **kwargs: Any) -> tuple[float, Any]:
        """Stand-in for ``lasa_table1.timed``: one call, recorded, time 0."""
        return 0.0, self.record(fn, args, kwargs, fn(*args, **kwargs))

    def wrap(self, fn: Callable) -> Callable:
        """A recording stand-in for ``fn``."""

        @functools.wraps(fn)
        def recorded(*args: Any, **kwargs: Any) -> Any:
            return self.record(fn, args, kwargs, fn(*args, **kwargs))

        return recorded


def recording_elastic_class(log: list[tuple[ElasticMotionPolicy, tuple, Any]]) -> type:
    """A subclass of ElasticMotionPolicy whose ``adapt`` appends (emp, args, result) to ``log``."""

    class RecordingElasticMotionPolicy(ElasticMotionPolicy):
        def adapt(self, *args: Any, **kwargs: Any) -> Any:
            result = super().adapt(*args, **kwargs)
            log.append((self, args + tuple(kwargs.values()), result))
            return result

    return RecordingElasticMotionPolicy


# ============================================================================ helpers


def probe_poses(demo: Any, n: int = N_PROBES) -> np.ndarray:
    """(n, 7) demo poses at evenly spaced indices (fixed probe points of a velocity field)."""
    poses = np.asarray(demo.poses)
    return poses[np.round(np.linspace(0, poses.shape[0] - 1, n)).astype(int)]


def probe_velocities(policy: Se3Policy, poses: np.ndarray) -> np.ndarray:
    """(n, 6) (linear, angular) velocity of ``policy`` at each pose."""
    return np.array([np.concatenate(policy.velocity(p)) for p in poses])


def adaptation_arrays(result: Any, prefix: str, probes: np.ndarray) -> Arrays:
    """Arrays of one AdaptationResult: the report (always) and, when it succeeded, the
    adapted policy and its velocities at ``probes``."""
    out = flatten(result.report, f"{prefix}/report")
    if result.report.ok:
        flatten(result.policy, f"{prefix}/policy", out)
        out[f"{prefix}/probe_velocities"] = probe_velocities(result.policy, probes)
    return out


def rollout_arrays(policy: Se3Policy, start: np.ndarray, prefix: str, max_steps: int) -> Arrays:
    roll = policy.rollout(start, dt=ROLLOUT_DT, max_steps=max_steps)
    return flatten(roll, f"{prefix}/rollout")


def moved_pose(pose: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``pose`` shifted by uniform +-ADAPT_SHIFT_M per axis and yawed by +-ADAPT_YAW_DEG."""
    shift = rng.uniform(-ADAPT_SHIFT_M, ADAPT_SHIFT_M, size=3)
    yaw = np.deg2rad(rng.uniform(-ADAPT_YAW_DEG, ADAPT_YAW_DEG))
    q = quat_multiply(quaternion_from_rotvec([0.0, 0.0, yaw]), pose[3:])
    return np.concatenate([pose[:3] + shift, q / np.linalg.norm(q)])


def moved_layout(nominal: Mapping[str, np.ndarray], rng: np.random.Generator) -> dict:
    return {name: moved_pose(np.asarray(nominal[name]), rng) for name in sorted(nominal)}


def count_values(arrays: Arrays) -> int:
    return int(sum(a.size for a in arrays.values()))


# ============================================================================ section: Table I


def table1_protocol(names: list[str], root: Path, protocol: str) -> tuple[Arrays, dict]:
    """``lasa_table1.bench_protocol`` with recording stand-ins for ``runs`` and ``timed``."""
    log = CallLog(f"table1/{protocol}")
    run_data: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    original_runs = lasa_table1.runs

    def recorded_runs(*args: Any, **kwargs: Any) -> Iterator[tuple]:
        for i, item in enumerate(original_runs(*args, **kwargs)):
            name, Xr, V, _X, tids, x_att, traj = item
            group = f"run{i:03d}"
            flatten({"motion": name, "x_rel": Xr, "v": V, "trajectory_ids": tids,
                     "attractor": x_att, "trajectories": list(traj)},
                    f"table1/{protocol}/{group}/data", log.arrays)  # fmt: skip
            log.start_group(group, known_inputs=(Xr, V))
            run_data[group] = (Xr, V)
            yield item

    with patched(lasa_table1, "runs", recorded_runs), patched(lasa_table1, "timed", log.timed):
        res = lasa_table1.bench_protocol(names, root, protocol, 1, TABLE1_SEED, lambda _m: None)
    counts: dict[str, int] = {}
    for group, label, P in log.results:  # the violation rate of every fitted P
        n = counts[group] = counts.get(group, 0) + 1
        Xr, V = run_data[group]
        key = f"table1/{protocol}/{group}/violation/{n - 1:02d}_{label}"
        log.arrays[key] = np.asarray(violation_rate(P, Xr, V), dtype=np.float64)
    summary = {m: {k: v for k, v in r.items() if not _is_timing_name(k)} for m, r in res.items()}
    flatten(summary, f"table1/{protocol}/summary", log.arrays)
    return log.arrays, summary


def table1_se3_stages(root: Path) -> tuple[Arrays, dict]:
    """The learned arrays of ``lasa_table1.se3_stage_times`` (its timer recorded)."""
    log = CallLog("table1/se3_stages")
    with patched(lasa_table1, "timed", log.timed):
        stages = lasa_table1.se3_stage_times(root, repeat=1)
    info = {k: stages[k] for k in ("demo", "n_samples", "K") if k in stages}
    flatten(info, "table1/se3_stages/info", log.arrays)
    return log.arrays, info


def table1_lmi_fits(root: Path) -> tuple[Arrays, dict]:
    """The learned arrays of ``lasa_table1.lmi_timing``: its clusterings, P and A_k fits."""
    log = CallLog("table1/lmi_fits")
    with (
        patched(gmm, "fit_damm", log.wrap(gmm.fit_damm)),
        patched(lasa_table1, "fit_p_gmm", log.wrap(lasa_table1.fit_p_gmm)),
        patched(lmi, "fit_lpv_matrices", log.wrap(lmi.fit_lpv_matrices)),
    ):
        info = lasa_table1.lmi_timing(root)
    flatten({"source": info["source"], "n_calls": len(log.results)}, "table1/lmi_fits/info",
            log.arrays)  # fmt: skip
    return log.arrays, {"source": info["source"], "n_recorded_calls": len(log.results)}


def section_table1(root: Path) -> tuple[Arrays, dict]:
    names = lasa_motion_names(root)[:TABLE1_QUICK_MOTIONS]
    arrays: Arrays = {}
    summary: dict[str, Any] = {"motions": names}
    for protocol in ("single", "all"):
        a, s = table1_protocol(names, root, protocol)
        arrays.update(a)
        summary[protocol] = s
    for name, part in (("se3_stages", table1_se3_stages), ("lmi_fits", table1_lmi_fits)):
        a, s = part(root)
        arrays.update(a)
        summary[name] = s
    return arrays, summary


# ============================================================================ section: emp_update


def emp_update_k(demo: Any, K: int) -> tuple[Arrays, dict, tuple]:
    """``emp_update.bench_k`` at K with every adaptation recorded."""
    log: list[tuple[ElasticMotionPolicy, tuple, Any]] = []
    with patched(emp_update, "ElasticMotionPolicy", recording_elastic_class(log)):
        # one pass: the adaptations as recorded before --passes existed (the later passes
        # repeat them, and the benchmark checks that they are bit for bit the same)
        row, ctx = emp_update.bench_k(
            demo, K, EMP_UPDATE_POSES, EMP_UPDATE_REFERENCE_POSES, EMP_UPDATE_SEED + K,
            passes=1,
        )
    policy, task, _emp, _poses = ctx
    prefix = f"emp_update/K{K:02d}"
    out = flatten(policy, f"{prefix}/nominal_policy")
    flatten(task, f"{prefix}/task", out)
    probes = probe_poses(demo)
    out[f"{prefix}/nominal_probe_velocities"] = probe_velocities(policy, probes)
    numbers = {k: v for k, v in row.items() if not _is_timing_name(k)}
    flatten(numbers, f"{prefix}/row", out)
    counters: dict[str, int] = {}
    for emp, args, result in log:
        kind = "adapt" if emp.solver != "cvxpy" else "reference"
        i = counters[kind] = counters.get(kind, 0) + 1
        key = f"{prefix}/{kind}{i - 1:03d}"
        flatten(list(args), f"{key}/inputs", out)
        out.update(adaptation_arrays(result, key, probes))
    numbers["n_recorded_adaptations"] = counters
    return out, numbers, ctx


def emp_update_morph(demo: Any, ctx: tuple) -> Arrays:
    """The adaptations and rollouts of ``emp_update.plot_morph`` (without the figure)."""
    policy, task, emp, _ = ctx
    nominal = {k: np.asarray(v) for k, v in task.nominal_object_poses.items()}
    cases = [nominal]
    for _title, moves in emp_update.PLOT_CASES:
        layout = dict(nominal)
        for name, t, yaw, tilt in moves:
            layout[name] = emp_update._moved(nominal[name], t, yaw, tilt)
        cases.append(layout)
    out: Arrays = {}
    probes = probe_poses(demo)
    for i, layout in enumerate(cases):
        key = f"emp_update/morph/case{i}"
        flatten(layout, f"{key}/object_poses", out)
        res = emp.adapt(layout)
        out.update(adaptation_arrays(res, key, probes))
        pol = res.policy if res.report.ok else policy
        start = res.report.start_pose if res.report.ok else np.asarray(demo.poses[0])
        out.update(rollout_arrays(pol, start, key, MORPH_MAX_STEPS))
    return out


def section_emp_update(demo: Any) -> tuple[Arrays, dict]:
    arrays: Arrays = {}
    summary: dict[str, Any] = {}
    for K in emp_update.KS:
        a, numbers, ctx = emp_update_k(demo, K)
        arrays.update(a)
        summary[f"K{K}"] = numbers
        if K == EMP_UPDATE_MORPH_K:
            arrays.update(emp_update_morph(demo, ctx))
    return arrays, summary


# ============================================================================ section: adaptations


def single_demo_case(demo: Any) -> tuple[list[tuple[str, ElasticMotionPolicy, Any]], dict]:
    """([("policy", elastic policy, demo)], nominal object poses) of one demonstration."""
    policy = Se3Policy.fit(demo)
    task = emp_update.make_task(demo, policy)
    emp = ElasticMotionPolicy(policy, demo, task)
    return [("policy", emp, demo)], dict(task.nominal_object_poses)


def table2_case(task_name: str) -> tuple[list[tuple[str, ElasticMotionPolicy, Any]], dict]:
    """(one elastic policy per segment of a Table II task, its nominal layout)."""
    segments, _demo, nominal = learned(task_name)
    adapters = [(f"segment{i}", s.make_adapter("emp"), s.demo) for i, s in enumerate(segments)]
    return adapters, dict(nominal)


def adaptation_case(
    name: str, index: int, adapters: list[tuple[str, ElasticMotionPolicy, Any]], nominal: dict
) -> tuple[Arrays, dict]:
    """N_ADAPTATIONS random layouts, every adapter adapted to each in turn."""
    rng = np.random.default_rng((ADAPT_SEED, index))
    prefix = f"adaptations/{name}"
    out: Arrays = {}
    for seg, emp, _demo in adapters:
        flatten(emp, f"{prefix}/{seg}/elastic_policy", out)
    probes = {seg: probe_poses(demo) for seg, _emp, demo in adapters}
    n_ok = dict.fromkeys(probes, 0)
    for n in range(N_ADAPTATIONS):
        layout = moved_layout(nominal, rng)
        flatten(layout, f"{prefix}/{n:03d}/object_poses", out)
        for seg, emp, _demo in adapters:
            res = emp.adapt(layout)
            n_ok[seg] += int(res.report.ok)
            out.update(adaptation_arrays(res, f"{prefix}/{n:03d}/{seg}", probes[seg]))
    return out, {"n_adaptations": N_ADAPTATIONS, "n_ok": n_ok}


def section_adaptations(book_demo: Any) -> tuple[Arrays, dict]:
    cases: list[tuple[str, Callable[[], tuple]]] = [
        ("book_placing_h5", lambda: single_demo_case(book_demo)),
        ("synthetic_book_placing",
         lambda: single_demo_case(preprocess(generate_demo("book_placing", seed=0)))),
    ] + [(f"table2_{t}", functools.partial(table2_case, t)) for t in TABLE2_TASKS]  # fmt: skip
    arrays: Arrays = {}
    summary: dict[str, Any] = {}
    for index, (name, make) in enumerate(cases):
        adapters, nominal = make()
        a, s = adaptation_case(name, index, adapters, nominal)
        arrays.update(a)
        summary[name] = s
    return arrays, summary


# ============================================================================ section: Table II


def table2_task(task_name: str) -> tuple[Arrays, dict]:
    """Every segment of a learned Table II task, with probe velocities and a rollout."""
    segments, demo, nominal = learned(task_name)
    prefix = f"table2/{task_name}"
    out = flatten({"demo": demo, "nominal_layout": dict(nominal)}, prefix)
    info = []
    for i, seg in enumerate(segments):
        key = f"{prefix}/segment{i}"
        flatten(seg, key, out)
        out[f"{key}/probe_velocities"] = probe_velocities(seg.policy, probe_poses(seg.demo))
        start = np.asarray(seg.demo.poses[0])
        out.update(rollout_arrays(seg.policy, start, key, ROLLOUT_MAX_STEPS))
        info.append({"name": seg.name, "K": seg.policy.n_components,
                     "end_object": seg.task.end.object, "start": seg.task.start.type,
                     "gripper_after": seg.gripper_after})  # fmt: skip
    return out, {"segments": info}


def section_table2() -> tuple[Arrays, dict]:
    arrays: Arrays = {}
    summary: dict[str, Any] = {}
    for task_name in TABLE2_TASKS:
        a, s = table2_task(task_name)
        arrays.update(a)
        summary[task_name] = s
    return arrays, summary


# ============================================================================ dump


def check_checkout() -> dict[str, str]:
    """Every loaded project module must come from ROOT (not an installed copy)."""
    files = {}
    for name, mod in sorted(sys.modules.items()):
        file = getattr(mod, "__file__", None)
        if name.split(".")[0] in PROJECT_PACKAGES and file:
            path = Path(file).resolve()
            if ROOT not in path.parents:
                raise SystemExit(f"{name} imported from {path}, not from the checkout {ROOT}")
            files[name] = str(path)
    return files


def git_head(root: Path) -> str:
    try:
        out = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                             text=True, check=True)  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return out.stdout.strip()


def run_sections(selected: Sequence[str]) -> tuple[Arrays, dict]:
    root = require_datasets_dir(None)
    book_demo, book_source = emp_update.load_book_placing(None)
    makers: dict[str, Callable[[], tuple[Arrays, dict]]] = {
        "table1": lambda: section_table1(root),
        "emp_update": lambda: section_emp_update(book_demo),
        "adaptations": lambda: section_adaptations(book_demo),
        "table2": section_table2,
    }
    arrays: Arrays = {}
    summary: dict[str, Any] = {"datasets": str(root), "book_placing_demo": book_source}
    for name in selected:
        t0 = time.perf_counter()
        a, s = makers[name]()
        print(f"  {name}: {len(a)} arrays ({time.perf_counter() - t0:.1f} s)", flush=True)
        arrays.update(a)
        summary[name] = s
    return arrays, summary


def section_counts(arrays: Arrays) -> dict[str, dict[str, int]]:
    counts: dict[str, dict[str, int]] = {}
    for key, a in arrays.items():
        c = counts.setdefault(key.split("/")[0], {"n_arrays": 0, "n_values": 0})
        c["n_arrays"] += 1
        c["n_values"] += int(a.size)
    return counts


def dump(out_path: Path, selected: Sequence[str]) -> int:
    t0 = time.perf_counter()
    modules = check_checkout()
    print(f"snapshot of {ROOT} (emp_core from {Path(modules['emp_core']).parent})", flush=True)
    arrays, summary = run_sections(selected)
    modules = check_checkout()  # the modules imported while running, too
    out_path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(out_path, **arrays)  # type: ignore[arg-type]
    meta = {
        "root": str(ROOT),
        "git_head": git_head(ROOT),
        "emp_core": modules["emp_core"],
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "sections": list(selected),
        "skipped_types": sorted(FLATTEN.skipped),
    }
    doc = {"meta": meta, "counts": section_counts(arrays), "results": summary}
    json_path = out_path.with_suffix(".json")
    json_path.write_text(json.dumps(doc, indent=2, default=_json_default) + "\n")
    print(f"wrote {out_path} ({len(arrays)} arrays, {count_values(arrays)} values) and "
          f"{json_path} in {time.perf_counter() - t0:.0f} s")  # fmt: skip
    return 0


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return str(o)


# ============================================================================ compare


@dataclasses.dataclass
class Diff:
    identical: bool
    within: bool
    abs_diff: float
    rel_diff: float


def diff_arrays(a: np.ndarray, b: np.ndarray) -> Diff:
    """Bit identity, and the max absolute / relative element differences of two arrays."""
    if a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes():
        return Diff(True, True, 0.0, 0.0)
    numeric = a.dtype.kind in "fc" and b.dtype.kind in "fc"
    if a.shape != b.shape or not numeric:
        return Diff(False, False, float("inf"), float("inf"))
    same = (a == b) | (np.isnan(a) & np.isnan(b))
    with np.errstate(invalid="ignore", over="ignore"):
        d = np.where(same, 0.0, np.abs(a - b))
        scale = np.maximum(np.abs(a), np.abs(b))
        rel = np.where(same, 0.0, d / np.where(scale > 0.0, scale, 1.0))
    d = np.where(np.isnan(d), np.inf, d)
    rel = np.where(np.isnan(rel), np.inf, rel)
    ok = (d <= TOLERANCE) | (rel <= TOLERANCE)
    return Diff(False, bool(ok.all()), float(d.max(initial=0.0)), float(rel.max(initial=0.0)))


@dataclasses.dataclass
class SectionStats:
    n: int = 0
    identical: int = 0
    within: int = 0
    abs_diff: float = 0.0
    rel_diff: float = 0.0
    only_base: list[str] = dataclasses.field(default_factory=list)
    only_new: list[str] = dataclasses.field(default_factory=list)
    worst: list[tuple[float, str, Diff]] = dataclasses.field(default_factory=list)

    def add(self, key: str, d: Diff) -> None:
        self.n += 1
        self.identical += int(d.identical)
        self.within += int(d.within)
        self.abs_diff = max(self.abs_diff, d.abs_diff)
        self.rel_diff = max(self.rel_diff, d.rel_diff)
        if not d.identical:
            self.worst.append((min(d.abs_diff, d.rel_diff), key, d))


def load_npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


def compare_snapshots(base: dict[str, np.ndarray], new: dict[str, np.ndarray]) -> dict:
    stats: dict[str, SectionStats] = {}
    for key in sorted(set(base) | set(new)):
        s = stats.setdefault(key.split("/")[0], SectionStats())
        if key not in new:
            s.only_base.append(key)
        elif key not in base:
            s.only_new.append(key)
        else:
            s.add(key, diff_arrays(base[key], new[key]))
    return stats


def print_report(stats: dict[str, SectionStats], n_show: int = 10) -> bool:
    """Print the comparison table (and the worst arrays); True when within tolerance."""
    head = (f"{'section':14s}{'arrays':>9s}{'identical':>11s}{'within':>9s}{'max abs':>11s}"
            f"{'max rel':>11s}{'only base':>11s}{'only new':>10s}")  # fmt: skip
    print(head)
    print("-" * len(head))
    for name, s in stats.items():
        print(f"{name:14s}{s.n:9d}{s.identical:11d}{s.within:9d}{s.abs_diff:11.3g}"
              f"{s.rel_diff:11.3g}{len(s.only_base):11d}{len(s.only_new):10d}")  # fmt: skip
    total = SectionStats()
    for s in stats.values():
        total.n += s.n
        total.identical += s.identical
        total.within += s.within
        total.only_base += s.only_base
        total.only_new += s.only_new
        total.worst += s.worst
    print(f"{'all':14s}{total.n:9d}{total.identical:11d}{total.within:9d}"
          f"{max((s.abs_diff for s in stats.values()), default=0.0):11.3g}"
          f"{max((s.rel_diff for s in stats.values()), default=0.0):11.3g}"
          f"{len(total.only_base):11d}{len(total.only_new):10d}")  # fmt: skip
    for label, keys in (("only in BASE", total.only_base), ("only in NEW", total.only_new)):
        for key in keys[:n_show]:
            print(f"  {label}: {key}")
        if len(keys) > n_show:
            print(f"  {label}: ... {len(keys) - n_show} more")
    for _score, key, d in sorted(total.worst, key=lambda w: -w[0])[:n_show]:
        print(f"  differs: {key} (abs {d.abs_diff:.3g}, rel {d.rel_diff:.3g}"
              f"{'' if d.within else ', OUT of tolerance'})")  # fmt: skip
    ok = total.within == total.n and not total.only_base and not total.only_new
    if ok and total.identical == total.n:
        print(f"bit-identical: all {total.n} arrays")
    elif ok:
        print(f"within {TOLERANCE:g}: all {total.n} arrays ({total.n - total.identical} not "
              "bit-identical)")  # fmt: skip
    else:
        print(f"DIFFERENT: {total.n - total.within} arrays out of tolerance, "
              f"{len(total.only_base) + len(total.only_new)} keys missing")  # fmt: skip
    return ok


def rename_keys(arrays: dict[str, np.ndarray], renames: list[str]) -> dict[str, np.ndarray]:
    """BASE keys under new names: each rename is ``REGEX=REPLACEMENT`` (``re.sub``, in order).

    For private attributes that moved (e.g. ``_X`` -> ``_samples/X``): their arrays are still
    compared, under the new key.
    """
    rules = []
    for rule in renames:
        pattern, sep, repl = rule.partition("=")
        if not sep:
            raise SystemExit(f"--rename expects REGEX=REPLACEMENT, got {rule!r}")
        rules.append((re.compile(pattern), repl))
    out = {}
    for key, value in arrays.items():
        for pattern, repl in rules:
            key = pattern.sub(repl, key)
        out[key] = value
    return out


def compare(
    base_path: Path, new_path: Path, renames: list[str] = (), new_ok: list[str] = ()
) -> int:
    """Exit status 0 when NEW has BASE's numbers (after ``renames``).

    Keys only in NEW that match a ``new_ok`` regex (a new cached value) are listed, not failed.
    """
    print(f"BASE {base_path}\nNEW  {new_path}")
    base = rename_keys(load_npz(base_path), list(renames))
    new = load_npz(new_path)
    allowed = [re.compile(p) for p in new_ok]
    extra = sorted(k for k in set(new) - set(base) if any(p.search(k) for p in allowed))
    for key in extra:
        del new[key]
    if extra:
        print(f"{len(extra)} keys only in NEW allowed by --new-ok (e.g. {extra[0]})")
    ok = print_report(compare_snapshots(base, new))
    return 0 if ok else 1


# ============================================================================ main


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    d = sub.add_parser("dump", help="compute the snapshot, write OUT.npz and OUT.json")
    d.add_argument("out", type=Path)
    d.add_argument("--sections", nargs="+", choices=SECTIONS, default=list(SECTIONS))
    c = sub.add_parser("compare", help="compare two snapshots (exit 0: same numbers)")
    c.add_argument("base", type=Path)
    c.add_argument("new", type=Path)
    c.add_argument("--rename", action="append", default=[], metavar="REGEX=REPLACEMENT",
                   help="rename BASE keys before comparing (repeatable)")  # fmt: skip
    c.add_argument("--new-ok", action="append", default=[], metavar="REGEX",
                   help="keys only in NEW that may be new (repeatable)")  # fmt: skip
    args = ap.parse_args(argv)
    if args.command == "dump":
        return dump(args.out, args.sections)
    return compare(args.base, args.new, args.rename, args.new_ok)


if __name__ == "__main__":
    raise SystemExit(main())
