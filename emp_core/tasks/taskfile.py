"""Learned task files: what the policy node loads.

A task file holds one or more *segments* (a single-step task has one). Each segment is
everything an elastic policy needs at run time:

* the certified nominal :class:`~emp_core.ds.policy.Se3Policy`,
* the (preprocessed) demonstration it was learned from (the elastic step moves its
  samples with the Gaussians and re-learns from them) and the clustering labels,
* its :class:`~emp_core.tasks.task.Task` (start/end constraints, nominal object poses),
* ``gripper_after``: gripper width [m] to command when the segment completes (or None).

Format (version 1): one ``.npz`` of plain arrays, readable with
``numpy.load(path, allow_pickle=False)``::

    header                 () str   JSON {"format": "emp-task-file", "version": 1, "name": ...,
                                          "segments": [{"name": .., "task": Task.to_dict(),
                                                        "gripper_after": float | null}, ...]}
    seg<i>/<policy array>  the arrays of Se3Policy.to_arrays() (see emp_core.ds.policy.FILE_FORMAT)
    seg<i>/demo_t          (N,)    [s]
    seg<i>/demo_positions  (N, 3)  [m], base frame
    seg<i>/demo_quaternions (N, 4) (x, y, z, w)
    seg<i>/demo_gripper    (N,)    bool (optional)
    seg<i>/labels          (N,)    int, component of each demo sample
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from emp_core._validate import readonly
from emp_core.data.demonstration import Demonstration
from emp_core.ds.policy import Se3Policy
from emp_core.exceptions import CertificateError, InvalidInputError, PolicyFileError

from .factory import make_adapter
from .remorph import DEFAULT_MIN_CHANGE
from .sequencer import SegmentAdapters, TaskSequencer
from .task import Task

__all__ = [
    "TaskSegment",
    "TaskBundle",
    "save_task_file",
    "load_task_file",
    "adapter_from_task_file",
    "segment_adapters_from_task_file",
    "TASK_FILE_FORMAT_VERSION",
]

TASK_FILE_FORMAT_VERSION = 1
_FORMAT = "emp-task-file"


@dataclass(frozen=True, eq=False)
class TaskSegment:
    """One goal-directed segment: nominal policy, its demonstration, labels and task."""

    policy: Se3Policy
    demo: Demonstration
    task: Task
    labels: NDArray[np.int64] | None = None
    gripper_after: float | None = None
    name: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.policy, Se3Policy):
            raise InvalidInputError("TaskSegment.policy must be an Se3Policy")
        if not isinstance(self.demo, Demonstration):
            raise InvalidInputError("TaskSegment.demo must be a Demonstration")
        if not isinstance(self.task, Task):
            raise InvalidInputError("TaskSegment.task must be a Task")
        if self.labels is not None:
            lab = readonly(self.labels, dtype=np.int64)
            if lab.shape != (self.demo.n_samples,):
                raise InvalidInputError(
                    f"Expected labels with shape ({self.demo.n_samples},), got {lab.shape}"
                )
            object.__setattr__(self, "labels", lab)
        if self.gripper_after is not None:
            g = float(self.gripper_after)
            if not (np.isfinite(g) and 0.0 <= g <= 0.1):
                raise InvalidInputError(
                    f"gripper_after must be a width in [0, 0.1] m, got {self.gripper_after}"
                )
            object.__setattr__(self, "gripper_after", g)

    def make_adapter(self, method: str = "emp", **options: Any) -> Any:
        """An adapter for this segment: "emp" (elastic), "baseline" (rigid) or "nominal"
        (:func:`emp_core.tasks.factory.make_adapter`)."""
        return make_adapter(
            self.policy, self.demo, self.task, labels=self.labels, method=method, **options
        )


@dataclass(frozen=True, eq=False)
class TaskBundle:
    """The content of a task file: ordered segments (see module docstring)."""

    segments: tuple[TaskSegment, ...]
    name: str = ""

    def __post_init__(self) -> None:
        segs = tuple(self.segments)
        if not segs:
            raise InvalidInputError("A task file needs at least one segment")
        object.__setattr__(self, "segments", segs)
        self.symmetries  # noqa: B018 - raises on segments that disagree

    @property
    def symmetries(self) -> dict[str, str]:
        """Object -> symmetry group over every segment's task (:attr:`Task.symmetries`).

        Raises InvalidInputError when two segments give one object different groups.
        """
        out: dict[str, str] = {}
        for s in self.segments:
            for n, g in s.task.symmetries.items():
                if out.setdefault(n, g) != g:
                    raise InvalidInputError(
                        f"Segments disagree on the symmetry of object {n!r}: {out[n]!r} and {g!r}"
                    )
        return out

    @property
    def n_segments(self) -> int:
        return len(self.segments)

    @property
    def object_names(self) -> tuple[str, ...]:
        """Every object any segment depends on, in first-use order."""
        names: list[str] = []
        for s in self.segments:
            for n in s.task.objects:
                if n not in names:
                    names.append(n)
        return tuple(names)

    @property
    def nominal_object_poses(self) -> dict[str, NDArray[np.float64]]:
        out: dict[str, NDArray[np.float64]] = {}
        for s in self.segments:
            for n, p in s.task.nominal_object_poses.items():
                out.setdefault(n, np.array(p))
        return out

    @property
    def needs_robot_start(self) -> bool:
        """True when the first segment starts wherever the robot is."""
        return self.segments[0].task.start.type == "robot"

    def make_adapter(self, method: str = "emp", **options: Any) -> Any:
        """Adapter for the whole task: the segment's own for one segment, else a sequencer."""
        if self.n_segments == 1:
            return self.segments[0].make_adapter(method, **options)
        return TaskSequencer(
            [s.make_adapter(method, **options) for s in self.segments], self.segments
        )


def save_task_file(
    path: str | Path, segments: TaskSegment | Sequence[TaskSegment], name: str = ""
) -> Path:
    """Write segments to a task file (``.npz``); returns the path written."""
    segs = [segments] if isinstance(segments, TaskSegment) else list(segments)
    bundle = TaskBundle(tuple(segs), name=name)
    header: dict[str, Any] = {
        "format": _FORMAT,
        "version": TASK_FILE_FORMAT_VERSION,
        "name": bundle.name,
        "segments": [],
    }
    arrays: dict[str, NDArray] = {}
    for i, s in enumerate(bundle.segments):
        header["segments"].append(
            {"name": s.name, "task": s.task.to_dict(), "gripper_after": s.gripper_after}
        )
        for k, v in s.policy.to_arrays().items():
            arrays[f"seg{i}/{k}"] = v
        arrays[f"seg{i}/demo_t"] = np.asarray(s.demo.t)
        arrays[f"seg{i}/demo_positions"] = np.asarray(s.demo.positions)
        arrays[f"seg{i}/demo_quaternions"] = np.asarray(s.demo.quaternions)
        if s.demo.gripper is not None:
            arrays[f"seg{i}/demo_gripper"] = np.asarray(s.demo.gripper)
        if s.labels is not None:
            arrays[f"seg{i}/labels"] = np.asarray(s.labels)
    arrays["header"] = np.array(json.dumps(header))
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(".npz")
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **arrays)  # type: ignore[arg-type]  # numpy stubs: **kwds
    return path


def load_task_file(path: str | Path, *, verify: bool = True) -> TaskBundle:
    """Read a task file; every segment's policy must pass its certificate (``verify``).

    Raises
    ------
    PolicyFileError
        Missing, truncated or malformed file, or an unsupported version.
    CertificateError
        A segment's policy fails its certificate.
    """
    path = Path(path)
    if not path.is_file():
        raise PolicyFileError(f"task file not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise PolicyFileError(f"cannot read task file {path}: {exc}") from exc
    try:
        header = json.loads(str(arrays["header"]))
    except (KeyError, json.JSONDecodeError) as exc:
        raise PolicyFileError(f"task file {path} has no valid header") from exc
    if header.get("format") != _FORMAT:
        raise PolicyFileError(f"{path} is not an {_FORMAT} (format={header.get('format')!r})")
    if int(header.get("version", -1)) != TASK_FILE_FORMAT_VERSION:
        raise PolicyFileError(f"unsupported task file version {header.get('version')} in {path}")
    segments = []
    for i, meta in enumerate(header.get("segments", [])):
        pre = f"seg{i}/"
        sub = {k[len(pre) :]: v for k, v in arrays.items() if k.startswith(pre)}
        try:
            policy = Se3Policy.from_arrays(sub)
            demo = Demonstration(
                t=sub["demo_t"],
                positions=sub["demo_positions"],
                quaternions=sub["demo_quaternions"],
                gripper=sub.get("demo_gripper"),
                name=str(meta.get("name", "")),
            )
            task = Task.from_dict(meta["task"])
            seg = TaskSegment(
                policy=policy,
                demo=demo,
                task=task,
                labels=sub.get("labels"),
                gripper_after=meta.get("gripper_after"),
                name=str(meta.get("name", "")),
            )
        except KeyError as exc:
            raise PolicyFileError(f"task file {path}, segment {i}: missing {exc}") from exc
        except PolicyFileError:
            raise
        except ValueError as exc:
            raise PolicyFileError(f"task file {path}, segment {i}: {exc}") from exc
        if verify:
            rep = policy.certify()
            if not rep.ok:
                raise CertificateError(
                    f"task file {path}, segment {i}: policy fails its certificate: {rep.summary()}"
                )
        segments.append(seg)
    if not segments:
        raise PolicyFileError(f"task file {path} has no segments")
    return TaskBundle(tuple(segments), name=str(header.get("name", "")))


def adapter_from_task_file(path: str | Path, method: str = "emp", **options: Any) -> Any:
    """Load a task file and build its adapter (picklable entry point for worker processes)."""
    return load_task_file(path).make_adapter(method, **options)


def segment_adapters_from_task_file(
    path: str | Path,
    method: str = "emp",
    *,
    min_change: tuple[float, float] | None = DEFAULT_MIN_CHANGE,
    **options: Any,
) -> SegmentAdapters:
    """Load a task file and build its :class:`~emp_core.tasks.sequencer.SegmentAdapters`
    (picklable entry point for worker processes).

    ``min_change`` ([m], [rad] or None): the segments' re-morph threshold
    (:mod:`emp_core.tasks.remorph`); ``options`` go to each segment's adapter.
    """
    bundle = load_task_file(path)
    return SegmentAdapters(
        [s.make_adapter(method, **options) for s in bundle.segments],
        bundle.segments,
        min_change=min_change,
    )
