"""Mutation testing of the safety-critical code: does a one-line break fail a test?

Reads a list of mutants (``tools/mutants.yaml``: file, original lines, replacement, test
files, description), copies the working tree (tracked and untracked, not ignored files; or
with ``--rev`` the tree of a commit, e.g. ``HEAD``: others' uncommitted edits left out) to a
temporary directory once, and for each mutant: applies it to the copy, runs its test files
there with this interpreter's pytest (``-x -q -m "not ros" -p no:cacheprovider``,
``PYTHONPATH`` = the copy, so the copy's packages are imported, not the editable install of
the checkout; checked before the first run), restores the file. A mutant is

* ``killed`` when the tests fail (any pytest exit status but 0 and 5),
* ``survived`` when they pass,
* ``timeout`` when they run longer than ``--timeout-factor`` x their unmutated time
  (+ 30 s): counted as detected (a hang is noticed),
* ``error`` when its original lines are not found exactly once in the file, or its tests do
  not pass unmutated (the list is out of date with the source, or a test is broken): printed
  loudly, never counted as killed.

Score = (killed + timeout) / (killed + timeout + survived). Writes a JSON report
(default ``benchmarks/results/mutation.json``) and prints a table. Exit status 1 when any
mutant is in error or survives without an ``equivalent:`` explanation in the list.

Usage::

    python tools/mutants.py                 # all mutants (make mutation: nice -n 10)
    python tools/mutants.py --rev HEAD      # the committed tree, not the working tree
    python tools/mutants.py --check         # only check that every snippet matches once
    python tools/mutants.py --only pose_gate.rotation_jumps_ignored sim.clamp_removed
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
DEFAULT_LIST = REPO / "tools" / "mutants.yaml"
DEFAULT_OUT = REPO / "benchmarks" / "results" / "mutation.json"
PYTEST_ARGS = ["-x", "-q", "-m", "not ros", "-p", "no:cacheprovider"]
_REQUIRED = ("id", "file", "description", "original", "replacement", "tests")


class MutantListError(ValueError):
    """The mutant list is malformed."""


@dataclass(frozen=True)
class Mutant:
    id: str
    file: str
    description: str
    original: str
    replacement: str
    tests: tuple[str, ...]
    issue: int | None = None
    equivalent: str = ""


@dataclass
class Outcome:
    mutant: Mutant
    status: str  # killed | survived | timeout | error
    seconds: float = 0.0
    detail: str = ""  # the failing test (killed), or what went wrong (error)
    line: int | None = None  # first line of the mutated lines in the file (1-based)
    extra: dict = field(default_factory=dict)


# ------------------------------------------------------------------------------ the list
def load_mutants(path: Path) -> list[Mutant]:
    data = yaml.safe_load(path.read_text())
    if not isinstance(data, list):
        raise MutantListError(f"{path}: expected a list of mutants")
    out, seen = [], set()
    for i, entry in enumerate(data):
        if not isinstance(entry, dict):
            raise MutantListError(f"{path}: entry {i} is not a mapping")
        missing = [k for k in _REQUIRED if k not in entry]
        if missing:
            raise MutantListError(f"{path}: mutant {entry.get('id', i)!r} lacks {missing}")
        unknown = set(entry) - set(_REQUIRED) - {"issue", "equivalent"}
        if unknown:
            raise MutantListError(f"{path}: mutant {entry['id']!r} has unknown keys {unknown}")
        if entry["id"] in seen:
            raise MutantListError(f"{path}: duplicate mutant id {entry['id']!r}")
        seen.add(entry["id"])
        tests = entry["tests"]
        if isinstance(tests, str) or not tests:
            raise MutantListError(f"{path}: mutant {entry['id']!r}: tests must be a non-empty list")
        out.append(
            Mutant(
                id=str(entry["id"]),
                file=str(entry["file"]),
                description=str(entry["description"]),
                original=str(entry["original"]),
                replacement=str(entry["replacement"] or ""),
                tests=tuple(str(t) for t in tests),
                issue=entry.get("issue"),
                equivalent=str(entry.get("equivalent") or ""),
            )
        )
    return out


def _split(block: str) -> list[str]:
    """Dedented lines of a snippet (trailing blank lines dropped)."""
    lines = textwrap.dedent(block).split("\n")
    while lines and not lines[-1].strip():
        lines.pop()
    return lines


def find_snippet(text: str, original: str) -> list[tuple[int, str]]:
    """Every (line index, indentation) where the dedented ``original`` lines occur in
    ``text`` at one common indentation (blank snippet lines match blank lines)."""
    want = _split(original)
    if not want or not want[0].strip():
        raise MutantListError("an original snippet must start with a non-blank line")
    lines = text.split("\n")
    hits = []
    for i in range(len(lines) - len(want) + 1):
        first = lines[i]
        if not first.endswith(want[0]):
            continue
        indent = first[: len(first) - len(want[0])]
        if indent.strip():
            continue
        ok = all(
            (not w.strip() and not lines[i + j].strip()) or lines[i + j] == indent + w
            for j, w in enumerate(want)
        )
        if ok:
            hits.append((i, indent))
    return hits


def apply_mutant(text: str, m: Mutant) -> tuple[str, int]:
    """(mutated text, 1-based line of the change); raises MutantListError unless the
    original lines occur exactly once."""
    hits = find_snippet(text, m.original)
    if len(hits) != 1:
        where = ", ".join(str(i + 1) for i, _ in hits)
        raise MutantListError(
            f"original lines of {m.id!r} found {len(hits)} times in {m.file}"
            + (f" (lines {where})" if hits else "")
            + ": update tools/mutants.yaml to the current source"
        )
    i, indent = hits[0]
    n = len(_split(m.original))
    new = [indent + r if r.strip() else "" for r in _split(m.replacement)]
    lines = text.split("\n")
    return "\n".join(lines[:i] + new + lines[i + n :]), i + 1


# ------------------------------------------------------------------------------ the copy
def tree_files(repo: Path) -> list[str]:
    """Tracked and untracked, not ignored files of the working tree (those that exist)."""
    out = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=repo, check=True, capture_output=True,
    ).stdout.decode()  # fmt: skip
    return sorted({f for f in out.split("\0") if f and (repo / f).is_file()})


def copy_tree(repo: Path, dest: Path, rev: str | None = None) -> int:
    """Copy the working tree (``rev`` None) or the tree of commit ``rev`` to ``dest``;
    returns the number of files."""
    if rev is not None:
        dest.mkdir(parents=True)
        archive = subprocess.run(
            ["git", "archive", "--format=tar", rev], cwd=repo, check=True, capture_output=True
        ).stdout
        subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
        return sum(1 for p in dest.rglob("*") if p.is_file())
    n = 0
    for rel in tree_files(repo):
        src, dst = repo / rel, dest / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        if src.is_symlink():
            dst.symlink_to(os.readlink(src))
        else:
            shutil.copy2(src, dst)
        n += 1
    return n


def _env(copy: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(copy) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    # mutated and restored files can have the same size and mtime: never trust a .pyc
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env.setdefault("MPLBACKEND", "Agg")
    env.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "SHM")
    return env


def _module_name(rel: str) -> str:
    p = Path(rel).with_suffix("")
    parts = list(p.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def check_imports(copy: Path, files: list[str]) -> None:
    """Raise unless each mutated module is imported from the copy (not the checkout)."""
    mods = sorted({_module_name(f) for f in files})
    code = (
        "import importlib, json, sys\n"
        f"mods = {mods!r}\n"
        "print(json.dumps({m: importlib.import_module(m).__file__ for m in mods}))\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], cwd=copy, env=_env(copy), capture_output=True, text=True
    )
    if res.returncode != 0:
        raise RuntimeError(f"importing the mutated modules from the copy failed:\n{res.stderr}")
    where = json.loads(res.stdout.strip().splitlines()[-1])
    wrong = {m: f for m, f in where.items() if not Path(f).resolve().is_relative_to(copy.resolve())}
    if wrong:
        raise RuntimeError(f"modules imported from outside the copy {copy}: {wrong}")


def run_pytest(copy: Path, tests: tuple[str, ...], timeout: float) -> tuple[int | None, float, str]:
    """(exit status or None on timeout, seconds, output tail)."""
    cmd = [sys.executable, "-m", "pytest", *PYTEST_ARGS, "--rootdir", str(copy), *tests]
    t0 = time.monotonic()
    proc = subprocess.Popen(
        cmd, cwd=copy, env=_env(copy), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True, start_new_session=True,
    )  # fmt: skip
    try:
        out, _ = proc.communicate(timeout=timeout)
        code: int | None = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # the test run and any node it started
        out, _ = proc.communicate()
        code = None
    return code, time.monotonic() - t0, out


def _first_failure(output: str) -> str:
    for line in output.splitlines():
        m = re.match(r"(FAILED|ERROR) (\S+)", line)
        if m:
            return f"{m.group(1)} {m.group(2)}"
    tail = [ln for ln in output.splitlines() if ln.strip()]
    return tail[-1] if tail else ""


# ------------------------------------------------------------------------------ the run
def run(
    mutants: list[Mutant], *, timeout_factor: float, rev: str | None = None, log=print
) -> tuple[list[Outcome], dict]:
    outcomes: dict[str, Outcome] = {}
    with tempfile.TemporaryDirectory(prefix="emp-mutants-") as tmp:
        copy = Path(tmp) / REPO.name
        n_files = copy_tree(REPO, copy, rev)
        what = "the working tree" if rev is None else f"commit {rev}"
        log(f"copied {n_files} files ({what} of {REPO}) to {copy}")
        originals: dict[str, str] = {}
        runnable = []
        for m in mutants:
            path = copy / m.file
            if not path.is_file():
                outcomes[m.id] = Outcome(m, "error", detail=f"{m.file} not found")
                continue
            missing = [t for t in m.tests if not (copy / t.split("::")[0]).is_file()]
            if missing:
                outcomes[m.id] = Outcome(m, "error", detail=f"test files not found: {missing}")
                continue
            text = originals.setdefault(m.file, path.read_text())
            try:
                apply_mutant(text, m)
            except MutantListError as exc:
                outcomes[m.id] = Outcome(m, "error", detail=str(exc))
                continue
            runnable.append(m)
        check_imports(copy, sorted({m.file for m in runnable}))
        log("the mutated modules are imported from the copy")

        # unmutated: every test file once, for its time (and to know it passes)
        baseline: dict[str, tuple[int | None, float]] = {}
        for t in sorted({t for m in runnable for t in m.tests}):
            code, secs, out = run_pytest(copy, (t,), timeout=1800.0)
            baseline[t] = (code, secs)
            log(f"baseline {t}: exit {code} in {secs:.1f} s")
            if code != 0:
                log(textwrap.indent(out[-3000:], "    | "))

        for k, m in enumerate(runnable, 1):
            bad = [t for t in m.tests if baseline[t][0] != 0]
            if bad:
                outcomes[m.id] = Outcome(m, "error", detail=f"tests fail unmutated: {bad}")
                continue
            path = copy / m.file
            text = originals[m.file]
            mutated, line = apply_mutant(text, m)
            limit = timeout_factor * sum(baseline[t][1] for t in m.tests) + 30.0
            path.write_text(mutated)
            try:
                code, secs, out = run_pytest(copy, m.tests, timeout=limit)
            finally:
                path.write_text(text)
            if code is None:
                o = Outcome(m, "timeout", secs, f"no result within {limit:.0f} s", line)
            elif code == 0:
                o = Outcome(m, "survived", secs, "", line)
            elif code == 5:
                o = Outcome(m, "error", secs, "no tests collected", line)
            else:
                o = Outcome(m, "killed", secs, _first_failure(out), line)
            outcomes[m.id] = o
            log(f"[{k}/{len(runnable)}] {o.status:8s} {secs:6.1f} s  {m.id}  {o.detail}")
    meta = {
        "source": "working tree" if rev is None else _git("rev-parse", rev),
        "baseline": {t: {"exit": c, "seconds": round(s, 2)} for t, (c, s) in baseline.items()},
    }
    return [outcomes[m.id] for m in mutants], meta


def summarise(outcomes: list[Outcome]) -> dict:
    counts = {s: 0 for s in ("killed", "timeout", "survived", "error")}
    for o in outcomes:
        counts[o.status] += 1
    scored = counts["killed"] + counts["timeout"] + counts["survived"]
    score = (counts["killed"] + counts["timeout"]) / scored if scored else float("nan")
    per_module: dict[str, dict[str, int]] = {}
    for o in outcomes:
        d = per_module.setdefault(o.mutant.file, {s: 0 for s in counts})
        d[o.status] += 1
    return {"total": len(outcomes), **counts, "score": score, "per_file": per_module}


def _git(*args: str) -> str:
    r = subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True)
    return r.stdout.strip()


def report(outcomes: list[Outcome], meta: dict, out_path: Path | None) -> dict:
    summary = summarise(outcomes)
    doc = {
        "what": "mutation testing of the safety-critical modules (tools/mutants.py)",
        "command": "make mutation",
        "commit": _git("rev-parse", "HEAD"),
        "dirty_files": [ln[3:] for ln in _git("status", "--porcelain").splitlines()],
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "python": platform.python_version(),
        "pytest_args": PYTEST_ARGS,
        "summary": summary,
        "survivors": [
            {"id": o.mutant.id, "file": o.mutant.file, "description": o.mutant.description,
             "equivalent": o.mutant.equivalent}
            for o in outcomes if o.status == "survived"
        ],  # fmt: skip
        "errors": [
            {"id": o.mutant.id, "file": o.mutant.file, "detail": o.detail}
            for o in outcomes if o.status == "error"
        ],  # fmt: skip
        "mutants": [
            {
                "id": o.mutant.id, "file": o.mutant.file, "line": o.line,
                "description": o.mutant.description, "issue": o.mutant.issue,
                "tests": list(o.mutant.tests), "status": o.status,
                "seconds": round(o.seconds, 2), "detail": o.detail,
                "equivalent": o.mutant.equivalent,
            }
            for o in outcomes
        ],  # fmt: skip
        **meta,
    }
    if out_path is not None:
        out_path.parent.mkdir(parents=True, exist_ok=True)
        out_path.write_text(json.dumps(doc, indent=1) + "\n")
    return doc


def print_table(outcomes: list[Outcome], summary: dict) -> None:
    w = max(len(o.mutant.id) for o in outcomes)
    print(f"\n{'mutant':{w}s}  {'status':8s}  {'s':>6s}  killed by / note")
    print("-" * (w + 60))
    for o in outcomes:
        note = o.detail
        if o.status == "survived":
            note = ("EQUIVALENT: " + o.mutant.equivalent) if o.mutant.equivalent else "NOT KILLED"
        flag = " (issue 18)" if o.mutant.issue else ""
        print(f"{o.mutant.id:{w}s}  {o.status:8s}  {o.seconds:6.1f}  {note}{flag}")
    print("-" * (w + 60))
    print("per file (killed + timeout / scored):")
    for f, d in sorted(summary["per_file"].items()):
        det, sc = d["killed"] + d["timeout"], d["killed"] + d["timeout"] + d["survived"]
        err = f", {d['error']} in error" if d["error"] else ""
        print(f"  {f:32s} {det:3d} / {sc:<3d}{err}")
    s = summary
    print(
        f"\n{s['killed']} killed, {s['timeout']} timeout, {s['survived']} survived, "
        f"{s['error']} error of {s['total']}: score {100.0 * s['score']:.1f} %"
    )
    errors = [o for o in outcomes if o.status == "error"]
    if errors:
        print(f"\n!!! {len(errors)} MUTANT(S) IN ERROR (not run, not counted):")
        for o in errors:
            print(f"!!!   {o.mutant.id}: {o.detail}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--list", type=Path, default=DEFAULT_LIST, help="mutant list (YAML)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="JSON report")
    ap.add_argument("--only", nargs="+", metavar="ID", help="run only these mutants")
    ap.add_argument("--check", action="store_true", help="only check the snippets; run nothing")
    ap.add_argument("--rev", help="mutate the tree of this commit (default: the working tree)")
    ap.add_argument("--timeout-factor", type=float, default=4.0)
    args = ap.parse_args(argv)

    mutants = load_mutants(args.list)
    if args.only:
        unknown = set(args.only) - {m.id for m in mutants}
        if unknown:
            ap.error(f"unknown mutant ids: {sorted(unknown)}")
        mutants = [m for m in mutants if m.id in args.only]
    if args.check:
        bad = 0
        for m in mutants:
            try:
                text = (
                    (REPO / m.file).read_text()
                    if args.rev is None
                    else _git("show", f"{args.rev}:{m.file}") + "\n"
                )
                apply_mutant(text, m)
            except (MutantListError, OSError) as exc:
                bad += 1
                print(f"!!! {m.id}: {exc}")
        print(f"{len(mutants) - bad} of {len(mutants)} mutants match the source")
        return 1 if bad else 0
    outcomes, meta = run(mutants, timeout_factor=args.timeout_factor, rev=args.rev)
    # a partial run (--only) does not overwrite the full report unless asked to
    out = args.out if not args.only or args.out != DEFAULT_OUT else None
    doc = report(outcomes, meta, out)
    print_table(outcomes, doc["summary"])
    if out is not None:
        print(f"report: {out}")
    unexplained = [o for o in outcomes if o.status == "survived" and not o.mutant.equivalent]
    return 1 if unexplained or doc["errors"] else 0


if __name__ == "__main__":
    sys.exit(main())
