"""The EMP paper's Table II in simulation: book placing, cube pouring, pick and place (issue 8).

Every trial of the requested tasks x cells (ID, OOD) x methods (emp, baseline, dmp), each task
learned from ONE scripted demonstration (:mod:`benchmarks.table2.demos`), in the layouts of
:mod:`benchmarks.table2.tasks`, run by the ``inproc`` backend (:mod:`benchmarks.table2.trial`,
default) or through the real ROS nodes (``--backend ros``, EMP and baseline only:
:mod:`benchmarks.table2.ros`); then the table, the trial records and the plots.

Run::

    python -m benchmarks.table2 [--trials 10] [--tasks book cube_pouring pick_and_place]
        [--methods emp baseline dmp] [--cells ID OOD] [--quick] [--jobs 2] [--seed 0]
        [--demo-source script|camera]

writes ``benchmarks/results/table2.json`` (``{task: {"ID"|"OOD": {method: {"success": n,
"trials": n}}}}``; cells run before are kept, the cells run now replaced),
``table2_trials.json`` (every trial: layout, success, reasons, time) and
``table2_<task>.png`` (executed TCP paths, top view); ``--backend ros`` writes the same as
``table2_ros*``; ``--quick`` writes only ``table2_trials_quick.json`` (and ``table2.json``
when there is none). ``--demo-source camera`` learns every task from its ONE scripted
demonstration recorded through the simulated camera and the tag tracker
(:mod:`benchmarks.table2.camera`) instead of the script's TCP trajectory, and writes
``table2_camera*`` (``--backend ros``: ``table2_ros_camera*``; the policy node's task file
is then learned from the camera-derived demonstration) plus ``table2_camera_demos.json`` (per
task: the camera-derived demonstration's deviation from the placed TCP, the tracked object
poses' errors, the learned segments and keyposes against the script-derived ones).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from benchmarks.table2.camera import camera_report
from benchmarks.table2.common import CELLS, DEMO_SOURCES, METHODS, PAPER, trial_seed
from benchmarks.table2.ros import run_trial_ros
from benchmarks.table2.tasks import OOD_RANGES, TASKS, get_task
from benchmarks.table2.trial import learned, learned_camera, run_trial

__all__ = ["TRACE_STORE_EVERY", "Progress", "format_table", "main"]


def _job(args):
    task, cell, method, trial, seed, backend, demo_source = args
    _, _, nominal = learned(task, 0, demo_source)
    s = trial_seed(seed, task, cell, trial)
    layout = get_task(task).layout(cell, np.random.default_rng(s), nominal)
    if backend == "ros":
        out = run_trial_ros(task, layout, method, seed=s, cell=cell, trial=trial,
                            demo_source=demo_source)
    else:
        out = run_trial(task, layout, method, seed=s, cell=cell, trial=trial,
                        demo_source=demo_source)
    return asdict(out)


TRACE_STORE_EVERY = 5  # keep every 5th 50 Hz trace sample (10 Hz) in *_traces.npz


def _trace_key(r: dict) -> str:
    return f"{r['task']}|{r['cell']}|{r['method']}|{r['trial']}"


def _update_traces(path: Path, rows: list[dict]) -> dict[str, NDArray[np.float64]]:
    """Merge this run's TCP traces (50 Hz, decimated to 10 Hz, float32) into ``path``
    (an ``.npz`` keyed ``task|cell|method|trial``) and return every trace on record: the
    plots then show the cells of earlier runs too (a run of one method or cell would
    otherwise redraw the task's figure with that method or cell alone)."""
    traces: dict[str, NDArray[np.float64]] = {}
    if path.is_file():
        try:
            with np.load(path) as z:
                traces = {k: np.asarray(z[k], dtype=float) for k in z.files}
        except (OSError, ValueError) as exc:  # unreadable: start afresh, say so
            print(f"[table2] ignoring unreadable {path.name}: {exc}", flush=True)
    for r in rows:
        tr = np.asarray(r.get("trace") or np.zeros((0, 3)), dtype=float).reshape(-1, 3)
        if len(tr):
            tr = np.vstack([tr[::TRACE_STORE_EVERY], tr[-1:]])
        traces[_trace_key(r)] = tr
    np.savez_compressed(path, **{k: v.astype(np.float32) for k, v in traces.items()})
    return traces


def _plot(path: Path, task: str, demo, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
    cells = [c for c in CELLS if any(r["cell"] == c for r in rows)]
    fig, axes = plt.subplots(len(cells), len(methods) + 1,
                             figsize=(4.2 * (len(methods) + 1), 4.2 * len(cells)), squeeze=False)
    X = np.asarray(demo.positions)
    for i, c in enumerate(cells):
        ax = axes[i, 0]
        ax.plot(X[:, 1], X[:, 0], "k-", lw=1.2)
        ax.set_title(f"{task}: the demonstration")
        for j, m in enumerate(methods, start=1):
            ax = axes[i, j]
            sel = [r for r in rows if r["method"] == m and r["cell"] == c]
            for r in sel:
                tr = np.asarray(r["trace"])
                if len(tr):
                    ax.plot(tr[:, 1], tr[:, 0], lw=0.9,
                            color="tab:blue" if r["success"] else "tab:red")
                for name, p in r["layout"].items():
                    if not name.startswith("cube_") or task == "pick_and_place":
                        ax.plot(p[1], p[0], ".", color="grey", ms=4)
            n_ok = sum(r["success"] for r in sel)
            ax.set_title(f"{m} {c}: {n_ok}/{len(sel)} (blue ok, red failed)")
    for ax in axes.ravel():
        ax.set_xlabel("y [m]")
        ax.set_ylabel("x [m]")
        ax.invert_xaxis()
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    fig.suptitle(f"Table II in simulation, {task}: TCP paths, top view (grey: object positions)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _git_commit() -> str:
    """HEAD commit (and "+dirty") of the working tree the harness runs from, "" if unknown."""
    import subprocess

    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""
    return head + ("+dirty" if dirty else "")


def format_table(table: dict) -> str:
    """The measured table beside the paper's OOD numbers (text)."""
    lines = [f"{'task':<16}{'cell':<5}" + "".join(f"{m:>12}" for m in METHODS)
             + f"{'paper EMP':>12}{'paper base':>12}"]
    for task, cells in table.items():
        for cell, methods in cells.items():
            row = f"{task:<16}{cell:<5}"
            for m in METHODS:
                v = methods.get(m)
                cell_txt = "-" if v is None else f"{v['success']}/{v['trials']}"
                row += f"{cell_txt:>12}"
            if cell == "OOD" and task in PAPER:
                row += f"{PAPER[task]['emp']:>9}/10{PAPER[task]['baseline']:>9}/10"
            lines.append(row)
    return "\n".join(lines)


def _camera_reports(out: Path, tasks) -> dict:
    """Record, extract and learn each task from the camera; print and write
    ``table2_camera_demos.json`` (:func:`benchmarks.table2.camera.camera_report`, against
    the script-derived learning)."""
    reports = {}
    for task in tasks:
        t0 = time.perf_counter()
        c = learned_camera(task, 0)[3]
        reports[task] = camera_report(c, learned(task, 0, "script")[0])
        reports[task]["wall_s"] = round(time.perf_counter() - t0, 1)
        r = reports[task]
        print(f"[camera demo {task}] tracked TCP {r['tracked_tcp_mm']} mm, demo {r['demo_mm']} mm, "
              f"{r['n_segments']} segments, keyposes "
              f"{[(x.get('keypose_mm'), x.get('keypose_deg')) for x in r['segments']]} (mm, deg)",
              flush=True)
    (out / "table2_camera_demos.json").write_text(json.dumps(reports, indent=1))
    return reports


def _duration(s: float) -> str:
    """``1h02m``, ``4m05s``, ``12s``."""
    s = max(0.0, float(s))
    h, rem = divmod(int(round(s)), 3600)
    m, sec = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else (f"{m}m{sec:02d}s" if m else f"{sec}s")


class Progress:
    """One plain line per finished trial on stderr: ``i/N``, elapsed time and an ETA.

    The ETA is (elapsed / done) x (left), the mean wall time per finished trial so far (with
    parallel jobs, per trial of the pool). Plain lines, no carriage returns: they stay readable
    in logs and CI output.
    """

    def __init__(self, total: int, label: str = "table2", stream=None,
                 clock=time.perf_counter) -> None:
        self.total, self.label, self.done = int(total), label, 0
        self.stream = sys.stderr if stream is None else stream
        self._clock = clock
        self._t0 = clock()

    def line(self, what: str = "") -> str:
        """The progress line after ``self.done`` trials."""
        elapsed = self._clock() - self._t0
        left = self.total - self.done
        eta = elapsed / self.done * left if self.done else float("nan")
        pct = 100.0 * self.done / self.total if self.total else 100.0
        eta_s = "?" if eta != eta else _duration(eta)
        return (f"[{self.label} {self.done}/{self.total} {pct:3.0f}%] elapsed "
                f"{_duration(elapsed)}, ETA {eta_s}" + (f" -- {what}" if what else ""))

    def step(self, what: str = "") -> None:
        """Count one finished trial and print the line."""
        self.done += 1
        print(self.line(what), file=self.stream, flush=True)


def main(argv: list[str] | None = None) -> int:
    if "--live" in (sys.argv[1:] if argv is None else argv):  # camera in the loop (issue 15)
        from benchmarks.table2.live import main as live_main

        return live_main(argv)
    ap = argparse.ArgumentParser(prog="python -m benchmarks.table2",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    ap.add_argument("--cells", nargs="+", default=list(CELLS), choices=list(CELLS))
    ap.add_argument("--quick", action="store_true", help="1 trial per cell (CI smoke)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--backend", choices=("inproc", "ros"), default="inproc")
    ap.add_argument("--out", default="benchmarks/results")
    ap.add_argument("--demo-source", choices=DEMO_SOURCES, default="script",
                    help="script: the scripted TCP trajectory taken directly; camera: the same "
                         "script recorded through the simulated camera and the tag tracker "
                         "(writes table2_camera* / table2_ros_camera*)")
    args = ap.parse_args(argv)
    trials = 1 if args.quick else args.trials
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    jobs = [(task, cell, m, i, args.seed, args.backend, args.demo_source)
            for task in args.tasks for cell in args.cells for m in args.methods
            for i in range(trials)]
    if args.backend == "ros":
        args.jobs = 1  # the ROS graph uses both cores on its own
    rows: list[dict] = []
    print(f"[table2] {len(jobs)} trials ({len(args.tasks)} tasks x {len(args.cells)} cells x "
          f"{len(args.methods)} methods x {trials}), {args.jobs} job(s)", file=sys.stderr,
          flush=True)

    def report(r):
        rows.append(r)
        progress.step(f"{r['task']} {r['cell']} {r['method']} #{r['trial']} "
                      f"{'ok' if r['success'] else 'FAIL'}")
        print(f"[{r['task']} {r['cell']} {r['method']} #{r['trial']}] "
              f"{'ok' if r['success'] else 'FAIL'} t={r['time_s']} s wall={r['wall_s']} s "
              f"segments {r['segments_done']}/{r['n_segments']} {'; '.join(r['reasons'])}",
              flush=True)

    if args.demo_source == "camera":
        _camera_reports(out, args.tasks)  # records + learns once; forked workers inherit it
    # after the camera recording: the ETA counts trials only
    progress = Progress(len(jobs), label="table2" if args.backend == "inproc" else "table2 ros")
    if args.jobs > 1:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            for r in pool.map(_job, jobs):
                report(r)
    else:
        for j in jobs:
            report(_job(j))
    table: dict = {}
    for r in rows:
        cell = table.setdefault(r["task"], {}).setdefault(r["cell"], {})
        c = cell.setdefault(r["method"], {"success": 0, "trials": 0})
        c["trials"] += 1
        c["success"] += int(r["success"])
    stem = "table2" if args.backend == "inproc" else "table2_ros"
    if args.demo_source == "camera":
        stem += "_camera"
    path = out / f"{stem}.json"
    if path.is_file() and not args.quick:  # merge with cells run before
        old = json.loads(path.read_text())
        for task, cells in table.items():
            for cell, methods in cells.items():
                old.setdefault(task, {}).setdefault(cell, {}).update(methods)
        table = old
    if not args.quick or not path.is_file():
        path.write_text(json.dumps(table, indent=2, sort_keys=True))
    trials_path = out / (f"{stem}_trials_quick.json" if args.quick else f"{stem}_trials.json")
    meta = {"seed": args.seed, "backend": args.backend, "demo_source": args.demo_source,
            "ood_ranges": OOD_RANGES,
            "wall_s": round(time.perf_counter() - t0, 1), "commit": _git_commit(),
            "tasks_run": args.tasks, "methods_run": args.methods, "cells_run": args.cells}
    new_rows = [{k: v for k, v in r.items() if k != "trace"} for r in rows]
    if trials_path.is_file() and not args.quick:  # keep the trials of the cells not rerun
        done = {(r["task"], r["cell"], r["method"]) for r in new_rows}
        old_rows = [r for r in json.loads(trials_path.read_text()).get("trials", [])
                    if (r["task"], r["cell"], r["method"]) not in done]
        new_rows = old_rows + new_rows
    trials_path.write_text(json.dumps({"meta": meta, "trials": new_rows}, indent=1))
    if not args.quick:
        traces = _update_traces(out / f"{stem}_traces.npz", rows)
        for task in args.tasks:
            # every trial on record for the task (earlier runs' cells too), with its trace
            plot_rows = [dict(r, trace=traces.get(_trace_key(r), np.zeros((0, 3))))
                         for r in new_rows if r["task"] == task]
            _plot(out / f"{stem}_{task}.png", task, learned(task, 0, args.demo_source)[1],
                  plot_rows)
    print(format_table(table))
    print(f"wall {meta['wall_s']} s")
    return 0
