"""``emp-launch``: start a graph of nodes from a YAML file, supervise them, stop them together.

ROS 2 ``launch`` is not available as a wheel; this is our small equivalent, not a framework.
Usage::

    emp-launch config/graphs/sim_controller.yaml
    emp-launch graph.yaml --dry-run        # print the commands and environments, start nothing
    python -m emp_ros.launch graph.yaml    # same thing

Graph file (every key but ``nodes`` and a node's ``name`` and ``module``/``executable`` is
optional)::

    description: sim + controller       # free text
    env: {ROS_DOMAIN_ID: "17"}          # merged over the caller's environment (null unsets)
    on_exit: stop_all                   # stop_all (default) | keep_running
    stop_timeout: 5.0                   # [s] after SIGINT before SIGKILL
    nodes:
      - name: sim                       # log prefix [sim]; unique
        module: sim.sim_node            # run as `python -m sim.sim_node` (launcher's python)
        # executable: emp-sim           # ... or a program: venv bin/, then PATH, or a path
        parameters: [../sim.yaml, {mode: lockstep, rate_hz: 1000.0}]
        remappings: {/joint_states: /robot/joint_states}
        node_name: sim_node             # -r __node:=sim_node
        namespace: /robot               # -r __ns:=/robot
        args: []                        # program arguments, before --ros-args
        ros_args: [--log-level, info]   # extra raw ROS arguments
        env: {}                         # merged over the graph env
        cwd: .                          # working directory
        required: false                 # its exit stops the graph even with keep_running
        respawn: false                  # restart it when it exits
        respawn_delay: 1.0              # [s]
        max_respawns: null              # null = no limit

Command line of a node: ``<program> <args...> --ros-args <ros_args...> -r __node:=..
-r __ns:=.. -r from:=to... --params-file <file>... -p name:=value...`` (``--ros-args`` only
when there is a ROS argument). Parameters are applied in the order given; inline values are
written as YAML (``30.0`` stays a double, ``"17"`` a string), nested dicts become dotted names.

Substitution: ``${VAR}`` or ``${VAR:-default}`` in a string is replaced by that environment
variable -- in ``executable``, ``parameters`` (file paths and string values), ``remappings``,
``node_name``, ``namespace``, ``args``, ``ros_args`` and ``cwd`` from the node's final
environment; in ``env`` values from the caller's environment. An unset variable without a
default is an error (``task_file: ${EMP_TASK_FILE}`` makes a graph demand it).

Relative paths (parameter files, ``cwd``, an ``executable`` containing ``/``) resolve against
the folder of the graph file; ``args`` are passed verbatim. A ``module`` must be importable
from the node's ``cwd``, its ``PYTHONPATH`` or the launcher's ``sys.path``: this is checked
before anything starts, as are parameter files and executables, unknown keys and types.

Environment of a node: the caller's, with ``FASTDDS_BUILTIN_TRANSPORTS=SHM`` unless already
set (single-host DDS over shared memory; set ``FASTDDS_BUILTIN_TRANSPORTS: DEFAULT`` in the
graph or the shell for multi-host use), ``PYTHONUNBUFFERED=1``, then the graph ``env``, then the
node ``env``. ``_ROS_WHEELS_BOOTSTRAP_COMPLETE`` is removed (unless an ``env`` sets it), so each
Python child re-runs the ROS wheels' start-up hook and gets a consistent ``LD_LIBRARY_PATH``.

Supervision: every node runs in its own process group (the terminal's Ctrl-C reaches only the
launcher, which forwards it once) and gets SIGTERM if the launcher dies. Output lines are
prefixed ``[name] `` (stdout to stdout, stderr to stderr). When a node exits: it is respawned
if ``respawn`` (and respawns are left); otherwise, with ``on_exit: stop_all`` or ``required``,
all nodes are stopped. Stopping sends SIGINT to every node's process group, waits up to
``stop_timeout`` and then SIGKILLs what is left; every child is reaped. Ctrl-C / SIGINT /
SIGTERM to the launcher stops the graph; a second one SIGKILLs at once.

Exit code: 0 when every node ended cleanly (exit 0, or stopped by us with SIGINT/SIGTERM),
1 when a node failed (non-zero exit or signal on its own, failed to start, or had to be
killed), 2 for an invalid graph file or arguments (one-line message).
"""

from __future__ import annotations

import argparse
import ctypes
import difflib
import importlib.machinery
import importlib.util
import math
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import yaml

from emp_core.exceptions import EmpError

__all__ = [
    "GraphError",
    "NodeSpec",
    "Graph",
    "load_graph",
    "parse_graph",
    "child_environment",
    "Launcher",
    "main",
]

ON_EXIT_CHOICES = ("stop_all", "keep_running")
BOOTSTRAP_FLAG = "_ROS_WHEELS_BOOTSTRAP_COMPLETE"
DEFAULT_STOP_TIMEOUT_S = 5.0
POLL_PERIOD_S = 0.05
_GRAPH_KEYS = ("description", "env", "on_exit", "stop_timeout", "nodes")
_NODE_KEYS = (
    "name", "module", "executable", "parameters", "remappings", "node_name", "namespace",
    "args", "ros_args", "env", "cwd", "required", "respawn", "respawn_delay", "max_respawns",
)
_SUBSTITUTED_KEYS = ("executable", "parameters", "remappings", "node_name", "namespace", "args",
                     "ros_args", "cwd")
_SUBST_RE = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(?::-([^}]*))?\}")
_NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")
_ENV_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_MODULE_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")
_CLEAN_STOP_CODES = (0, -signal.SIGINT, -signal.SIGTERM, 128 + signal.SIGINT,
                     128 + signal.SIGTERM)


class GraphError(EmpError, ValueError):
    """A graph file is invalid: bad YAML, unknown key, wrong type, missing module or file."""


@dataclass(frozen=True)
class NodeSpec:
    """One node of a graph, resolved and checked.

    Parameters
    ----------
    name : str
        Label (log prefix).
    command : tuple of str
        Full command line.
    env : dict
        Environment overrides of the graph and the node, merged (``None`` = unset).
    cwd : Path or None
        Working directory (``None``: the launcher's).
    required, respawn : bool
    respawn_delay : float
        [s]
    max_respawns : int or None
        ``None``: no limit.
    """

    name: str
    command: tuple[str, ...]
    env: Mapping[str, str | None] = field(default_factory=dict)
    cwd: Path | None = None
    required: bool = False
    respawn: bool = False
    respawn_delay: float = 1.0
    max_respawns: int | None = None


@dataclass(frozen=True)
class Graph:
    """A checked graph file: nodes in start order and supervision policy."""

    path: Path
    nodes: tuple[NodeSpec, ...]
    on_exit: str = "stop_all"
    stop_timeout: float = DEFAULT_STOP_TIMEOUT_S
    description: str = ""


def _unknown_keys(where: str, data: Mapping[str, Any], allowed: Sequence[str]) -> None:
    for key in data:
        if key not in allowed:
            hint = difflib.get_close_matches(str(key), allowed, n=1)
            suggestion = f"; did you mean {hint[0]!r}?" if hint else ""
            raise GraphError(
                f"{where}: unknown key {key!r}{suggestion} (allowed: {', '.join(allowed)})"
            )


def _substitute(value: Any, env: Mapping[str, str], where: str) -> Any:
    """Expand ``${VAR}`` / ``${VAR:-default}`` in every string inside ``value`` (a copy)."""
    if isinstance(value, str):
        def repl(match: re.Match[str]) -> str:
            name, default = match.group(1), match.group(2)
            if name in env:
                return env[name]
            if default is not None:
                return default
            raise GraphError(f"{where}: environment variable {name} is not set "
                             f"(write ${{{name}:-default}} for a default)")

        return _SUBST_RE.sub(repl, value)
    if isinstance(value, list):
        return [_substitute(v, env, where) for v in value]
    if isinstance(value, Mapping):
        return {k: _substitute(v, env, where) for k, v in value.items()}
    return value


def _env_dict(where: str, value: Any, caller_env: Mapping[str, str]) -> dict[str, str | None]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise GraphError(f"{where}: env must be a mapping NAME: value, got {type(value).__name__}")
    env: dict[str, str | None] = {}
    for key, item in value.items():
        if not isinstance(key, str) or not _ENV_RE.match(key):
            raise GraphError(f"{where}: env: invalid variable name {key!r}")
        if item is None:
            env[key] = None
        elif isinstance(item, bool):
            env[key] = "true" if item else "false"
        elif isinstance(item, str | int | float):
            env[key] = _substitute(str(item), caller_env, f"{where}: env: {key}")
        else:
            raise GraphError(f"{where}: env: {key} must be a scalar, got {type(item).__name__}")
    return env


def _yaml_value(value: Any) -> str:
    text = yaml.safe_dump(value, default_flow_style=True, width=math.inf).strip()
    if text.endswith("\n..."):
        text = text[: -len("\n...")].strip()
    elif text.endswith("..."):
        text = text[: -len("...")].strip()
    return text


def _flatten(prefix: str, value: Mapping[str, Any], out: list[tuple[str, Any]]) -> None:
    for key, item in value.items():
        if not isinstance(key, str) or not key:
            raise GraphError(f"parameter names must be non-empty strings, got {key!r}")
        name = f"{prefix}.{key}" if prefix else key
        if isinstance(item, Mapping):
            _flatten(name, item, out)
        else:
            out.append((name, item))


def _find_module(module: str, search: Sequence[str]) -> bool:
    """Whether ``module`` is importable from ``search`` (+ installed finders), without importing."""
    parts = module.split(".")
    spec = importlib.machinery.PathFinder.find_spec(parts[0], list(search))
    if spec is None:
        try:
            spec = importlib.util.find_spec(parts[0])
        except (ImportError, ValueError):
            spec = None
    for depth in range(1, len(parts)):
        if spec is None or not spec.submodule_search_locations:
            return False
        spec = importlib.machinery.PathFinder.find_spec(
            ".".join(parts[: depth + 1]), list(spec.submodule_search_locations)
        )
    return spec is not None


def _resolve_path(base: Path, value: Any, where: str, what: str) -> Path:
    if not isinstance(value, str) or not value:
        raise GraphError(f"{where}: {what} must be a non-empty path string, got {value!r}")
    path = Path(value).expanduser()
    return path if path.is_absolute() else (base / path).resolve()


def _bool(where: str, data: Mapping[str, Any], key: str, default: bool) -> bool:
    value = data.get(key, default)
    if not isinstance(value, bool):
        raise GraphError(f"{where}: {key} must be true or false, got {value!r}")
    return value


def _parse_node(index: int, data: Any, base: Path, graph_env: Mapping[str, str | None],
                caller_env: Mapping[str, str]) -> NodeSpec:
    where = f"nodes[{index}]"
    if not isinstance(data, Mapping):
        raise GraphError(f"{where}: must be a mapping, got {type(data).__name__}")
    name = data.get("name")
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise GraphError(f"{where}: name must be a string of letters, digits, '_', '.', '-', "
                         f"got {name!r}")
    where = f"nodes[{index}] ({name})"
    _unknown_keys(where, data, _NODE_KEYS)

    env = dict(graph_env)
    env.update(_env_dict(where, data.get("env"), caller_env))
    merged = child_environment(caller_env, env)
    data = {k: (_substitute(v, merged, where) if k in _SUBSTITUTED_KEYS else v)
            for k, v in data.items()}
    cwd = _resolve_path(base, data["cwd"], where, "cwd") if "cwd" in data else None
    if cwd is not None and not cwd.is_dir():
        raise GraphError(f"{where}: cwd {cwd} is not a directory")

    has_module, has_exe = "module" in data, "executable" in data
    if has_module == has_exe:
        raise GraphError(f"{where}: give exactly one of 'module' or 'executable'")
    if has_module:
        module = data["module"]
        if not isinstance(module, str) or not _MODULE_RE.match(module):
            raise GraphError(f"{where}: module must be a dotted module name, got {module!r}")
        search = [str(cwd or Path.cwd())]
        search += [p for p in merged.get("PYTHONPATH", "").split(os.pathsep) if p]
        search += [p for p in sys.path if p]
        if not _find_module(module, search):
            raise GraphError(f"{where}: module {module!r} not found (searched the node's cwd, "
                             "PYTHONPATH and the launcher's sys.path)")
        command = [sys.executable, "-m", module]
    else:
        exe = data["executable"]
        if not isinstance(exe, str) or not exe:
            raise GraphError(f"{where}: executable must be a non-empty string, got {exe!r}")
        if "/" in exe:
            path = _resolve_path(base, exe, where, "executable")
            found = str(path) if path.is_file() and os.access(path, os.X_OK) else None
        else:
            search_path = os.pathsep.join(
                [str(Path(sys.executable).parent), caller_env.get("PATH", "")]
            )
            found = shutil.which(exe, path=search_path)
        if found is None:
            raise GraphError(f"{where}: executable {exe!r} not found (or not executable)")
        command = [found]

    args = data.get("args", [])
    if not isinstance(args, list) or not all(isinstance(a, str | int | float) for a in args):
        raise GraphError(f"{where}: args must be a list of strings, got {args!r}")
    command += [str(a) for a in args]

    ros: list[str] = []
    extra = data.get("ros_args", [])
    if not isinstance(extra, list) or not all(isinstance(a, str) for a in extra):
        raise GraphError(f"{where}: ros_args must be a list of strings, got {extra!r}")
    ros += extra
    for key, flag in (("node_name", "__node"), ("namespace", "__ns")):
        if key in data:
            value = data[key]
            if not isinstance(value, str) or not value:
                raise GraphError(f"{where}: {key} must be a non-empty string, got {value!r}")
            ros += ["-r", f"{flag}:={value}"]
    remappings = data.get("remappings", {})
    if not isinstance(remappings, Mapping):
        raise GraphError(f"{where}: remappings must be a mapping from: to, got {remappings!r}")
    for src, dst in remappings.items():
        if not isinstance(src, str) or not isinstance(dst, str) or not src or not dst:
            raise GraphError(f"{where}: remapping {src!r}: {dst!r} must map a name to a name")
        ros += ["-r", f"{src}:={dst}"]
    parameters = data.get("parameters", [])
    if isinstance(parameters, str | Mapping):
        parameters = [parameters]
    if not isinstance(parameters, list):
        raise GraphError(f"{where}: parameters must be a list of files and mappings")
    for item in parameters:
        if isinstance(item, str):
            path = _resolve_path(base, item, where, "parameters file")
            if not path.is_file():
                raise GraphError(f"{where}: parameters file {path} not found")
            ros += ["--params-file", str(path)]
        elif isinstance(item, Mapping):
            flat: list[tuple[str, Any]] = []
            _flatten("", item, flat)
            for pname, value in flat:
                if value is None:
                    raise GraphError(f"{where}: parameter {pname!r} has no value")
                ros += ["-p", f"{pname}:={_yaml_value(value)}"]
        else:
            raise GraphError(f"{where}: parameters entries must be file paths or mappings, "
                             f"got {item!r}")
    if ros:
        command += ["--ros-args", *ros]

    delay = data.get("respawn_delay", 1.0)
    if isinstance(delay, bool) or not isinstance(delay, int | float) or not delay >= 0.0:
        raise GraphError(f"{where}: respawn_delay must be a number >= 0 [s], got {delay!r}")
    max_respawns = data.get("max_respawns")
    if max_respawns is not None and (
        isinstance(max_respawns, bool) or not isinstance(max_respawns, int) or max_respawns < 0
    ):
        raise GraphError(f"{where}: max_respawns must be an integer >= 0 or null, "
                         f"got {max_respawns!r}")
    return NodeSpec(
        name=name,
        command=tuple(command),
        env=env,
        cwd=cwd,
        required=_bool(where, data, "required", False),
        respawn=_bool(where, data, "respawn", False),
        respawn_delay=float(delay),
        max_respawns=max_respawns,
    )


def parse_graph(data: Any, base_dir: Path, source: str = "<graph>",
                caller_env: Mapping[str, str] | None = None) -> Graph:
    """Check a graph given as parsed YAML and resolve it.

    Parameters
    ----------
    data : mapping
        The parsed YAML document.
    base_dir : Path
        Folder against which relative paths resolve.
    source : str
        File name used in error messages.
    caller_env : mapping, optional
        The environment the graph will be launched from (default ``os.environ``).

    Raises
    ------
    GraphError
        With ``source``, the node and the key concerned.
    """
    caller_env = os.environ if caller_env is None else caller_env
    try:
        if not isinstance(data, Mapping):
            raise GraphError(f"the top level must be a mapping with a 'nodes' list, "
                             f"got {type(data).__name__}")
        _unknown_keys("graph", data, _GRAPH_KEYS)
        on_exit = data.get("on_exit", "stop_all")
        if on_exit not in ON_EXIT_CHOICES:
            raise GraphError(f"on_exit must be one of {ON_EXIT_CHOICES}, got {on_exit!r}")
        timeout = data.get("stop_timeout", DEFAULT_STOP_TIMEOUT_S)
        if isinstance(timeout, bool) or not isinstance(timeout, int | float) or not timeout > 0:
            raise GraphError(f"stop_timeout must be a number > 0 [s], got {timeout!r}")
        description = data.get("description", "")
        if not isinstance(description, str):
            raise GraphError("description must be a string")
        graph_env = _env_dict("graph", data.get("env"), caller_env)
        nodes = data.get("nodes")
        if not isinstance(nodes, list) or not nodes:
            raise GraphError("'nodes' must be a non-empty list")
        specs = [_parse_node(i, item, base_dir, graph_env, caller_env)
                 for i, item in enumerate(nodes)]
        names = [s.name for s in specs]
        if dupes := sorted({n for n in names if names.count(n) > 1}):
            raise GraphError(f"node names must be unique, repeated: {dupes}")
    except GraphError as exc:
        raise GraphError(f"{source}: {exc}") from None
    return Graph(path=Path(source), nodes=tuple(specs), on_exit=on_exit,
                 stop_timeout=float(timeout), description=description)


def load_graph(path: str | Path, caller_env: Mapping[str, str] | None = None) -> Graph:
    """Read and check a graph file; relative paths inside resolve against its folder.

    Raises
    ------
    GraphError
        Missing file, invalid YAML, or an invalid graph (see :func:`parse_graph`).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise GraphError(f"{path}: cannot read graph file ({exc.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        detail = " ".join(str(exc).split())
        raise GraphError(f"{path}: invalid YAML ({detail})") from None
    return parse_graph(data, path.resolve().parent, str(path), caller_env)


def child_environment(caller_env: Mapping[str, str],
                      overrides: Mapping[str, str | None] = ()) -> dict[str, str]:
    """The environment of a launched node.

    ``caller_env`` without ``_ROS_WHEELS_BOOTSTRAP_COMPLETE``, with
    ``FASTDDS_BUILTIN_TRANSPORTS=SHM`` and ``PYTHONUNBUFFERED=1`` unless set, then
    ``overrides`` (graph env merged with node env; ``None`` removes a variable).
    """
    env = {k: v for k, v in caller_env.items() if k != BOOTSTRAP_FLAG}
    env.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "SHM")
    # one BLAS thread per node: the nodes solve many tiny problems, and threaded OpenBLAS
    # on a loaded 2-core machine made single solves up to 100x slower
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env.setdefault("PYTHONUNBUFFERED", "1")
    for key, value in dict(overrides).items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value
    return env


def _signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return str(signum)


def _parent_death_signal() -> Any:
    """A ``preexec_fn`` asking Linux to SIGTERM the child when the launcher dies (or None)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    pr_set_pdeathsig = 1

    def preexec() -> None:
        prctl(pr_set_pdeathsig, int(signal.SIGTERM), 0, 0, 0)

    return preexec


class _Child:
    """A running (or finished) node process and its output pumps."""

    def __init__(self, spec: NodeSpec) -> None:
        self.spec = spec
        self.proc: subprocess.Popen[bytes] | None = None
        self.pumps: list[threading.Thread] = []
        self.respawns = 0
        self.respawn_at: float | None = None
        self.returncode: int | None = None

    @property
    def running(self) -> bool:
        return self.proc is not None and self.returncode is None


class Launcher:
    """Start, supervise and stop the nodes of a :class:`Graph`.

    Parameters
    ----------
    graph : Graph
    caller_env : mapping, optional
        Base environment (default ``os.environ``).
    stdout, stderr : text streams, optional
        Where prefixed node output and the launcher's messages go (default ``sys.stdout`` /
        ``sys.stderr``).

    :meth:`run` blocks until the graph is done and returns the exit code; :meth:`request_stop`
    (thread- and signal-safe) makes it stop the graph.
    """

    def __init__(self, graph: Graph, caller_env: Mapping[str, str] | None = None,
                 stdout: IO[str] | None = None, stderr: IO[str] | None = None) -> None:
        self.graph = graph
        self._caller_env = dict(os.environ if caller_env is None else caller_env)
        self._out = stdout or sys.stdout
        self._err = stderr or sys.stderr
        self._lock = threading.Lock()
        self._children = [_Child(spec) for spec in graph.nodes]
        self._stop_requests = 0
        self._stopping = False
        self._killed = False
        self._stop_deadline = 0.0
        self._failed = False
        self._width = max(len(s.name) for s in graph.nodes)
        self._preexec = _parent_death_signal()

    def _say(self, text: str) -> None:
        self._write(self._err, f"[emp-launch] {text}\n")

    def _write(self, stream: IO[str], text: str) -> None:
        with self._lock:
            try:
                stream.write(text)
                stream.flush()
            except (OSError, ValueError):
                pass  # output closed: keep supervising

    def _pump(self, pipe: IO[bytes], stream: IO[str], prefix: str) -> None:
        with pipe:
            for raw in iter(pipe.readline, b""):
                line = raw.decode("utf-8", errors="replace").rstrip("\r\n")
                self._write(stream, f"{prefix}{line}\n")

    def _start(self, child: _Child) -> bool:
        spec = child.spec
        env = child_environment(self._caller_env, spec.env)
        try:
            proc = subprocess.Popen(
                list(spec.command), env=env, cwd=spec.cwd, stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, process_group=0,
                preexec_fn=self._preexec,
            )
        except OSError as exc:
            self._say(f"{spec.name}: failed to start {shlex.join(spec.command)}: {exc}")
            child.returncode = -1
            return False
        child.proc, child.returncode, child.respawn_at = proc, None, None
        prefix = f"[{spec.name}]".ljust(self._width + 2) + " "
        child.pumps = [
            threading.Thread(target=self._pump, args=(proc.stdout, self._out, prefix), daemon=True),
            threading.Thread(target=self._pump, args=(proc.stderr, self._err, prefix), daemon=True),
        ]
        for pump in child.pumps:
            pump.start()
        self._say(f"started {spec.name} (pid {proc.pid}): {shlex.join(spec.command)}")
        return True

    def request_stop(self) -> None:
        """Ask the launcher to stop the graph; a second request kills the nodes at once."""
        self._stop_requests += 1

    def _signal_all(self, signum: int) -> None:
        for child in self._children:
            if child.running:
                try:
                    os.killpg(child.proc.pid, signum)
                except (ProcessLookupError, PermissionError):
                    pass

    def _begin_stop(self, reason: str) -> None:
        if self._stopping:
            return
        self._stopping = True
        self._stop_deadline = time.monotonic() + self.graph.stop_timeout
        for child in self._children:
            child.respawn_at = None
        if any(c.running for c in self._children):
            self._say(f"{reason}: stopping all nodes (SIGINT, SIGKILL after "
                      f"{self.graph.stop_timeout:g} s)")
        else:
            self._say(reason)
        self._signal_all(signal.SIGINT)

    def _kill_remaining(self, why: str) -> None:
        self._killed = True
        for child in self._children:
            if child.running:
                self._say(f"{child.spec.name} {why}: SIGKILL")
                self._failed = True
        self._signal_all(signal.SIGKILL)

    def _on_exit(self, child: _Child, code: int) -> None:
        child.returncode = code
        spec = child.spec
        if self._stopping:
            clean = code in _CLEAN_STOP_CODES
            if not clean and code != -signal.SIGKILL:
                self._failed = True
            level = "stopped" if clean else "stopped with exit code"
            self._say(f"{spec.name} {level}{'' if clean else f' {code}'}")
            return
        how = f"exit code {code}" if code >= 0 else f"signal {_signal_name(-code)}"
        if spec.respawn and (spec.max_respawns is None or child.respawns < spec.max_respawns):
            child.respawns += 1
            child.respawn_at = time.monotonic() + spec.respawn_delay
            limit = "" if spec.max_respawns is None else f"/{spec.max_respawns}"
            self._say(f"{spec.name} exited ({how}); respawning in {spec.respawn_delay:g} s "
                      f"({child.respawns}{limit})")
            return
        if code != 0:
            self._failed = True
        if spec.required or self.graph.on_exit == "stop_all":
            self._begin_stop(f"{spec.name} exited ({how})")
        else:
            self._say(f"{spec.name} exited ({how}); the other nodes keep running")

    def run(self) -> int:
        """Start every node, supervise until the graph is done, reap all; return the exit code."""
        for child in self._children:
            if self._stop_requests:
                break
            if not self._start(child):
                self._failed = True
                self._begin_stop(f"{child.spec.name} failed to start")
                break
        while True:
            if self._stop_requests and not self._stopping:
                self._begin_stop("stop requested")
            if self._stop_requests >= 2 and not self._killed:
                self._kill_remaining("killed on second stop request")
            for child in self._children:
                if child.running:
                    code = child.proc.poll()
                    if code is not None:
                        self._on_exit(child, code)
            now = time.monotonic()
            if not self._stopping:
                for child in self._children:
                    if child.respawn_at is not None and now >= child.respawn_at:
                        if not self._start(child):
                            self._failed = True
                            self._begin_stop(f"{child.spec.name} failed to respawn")
            running = any(c.running for c in self._children)
            pending = any(c.respawn_at is not None for c in self._children)
            if self._stopping and running and not self._killed and now > self._stop_deadline:
                self._kill_remaining(f"did not stop within {self.graph.stop_timeout:g} s")
            if not running and (self._stopping or not pending):
                break
            time.sleep(POLL_PERIOD_S)
        self._reap()
        code = 1 if self._failed else 0
        self._say(f"all nodes stopped; exit code {code}")
        return code

    def _reap(self) -> None:
        for child in self._children:
            if child.proc is None:
                continue
            child.proc.wait()
            try:  # stragglers left in the node's process group (its own children)
                os.killpg(child.proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            for pump in child.pumps:
                pump.join(timeout=1.0)


def _describe(graph: Graph, caller_env: Mapping[str, str]) -> str:
    lines = [f"graph {graph.path}: {len(graph.nodes)} nodes, on_exit={graph.on_exit}, "
             f"stop_timeout={graph.stop_timeout:g} s"]
    for spec in graph.nodes:
        env = child_environment(caller_env, spec.env)
        changed = {k: v for k, v in env.items() if caller_env.get(k) != v}
        removed = sorted(k for k in caller_env if k not in env)
        flags = [f for f, on in (("required", spec.required), ("respawn", spec.respawn)) if on]
        lines.append(f"[{spec.name}] {shlex.join(spec.command)}")
        if spec.cwd is not None:
            lines.append(f"    cwd: {spec.cwd}")
        for key, value in sorted(changed.items()):
            lines.append(f"    env: {key}={value}")
        for key in removed:
            lines.append(f"    env: unset {key}")
        if flags:
            lines.append(f"    {', '.join(flags)}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point of ``emp-launch``; returns the exit code."""
    parser = argparse.ArgumentParser(
        prog="emp-launch",
        description="Start a graph of nodes from a YAML file; stop them all together.",
    )
    parser.add_argument("graph", type=Path, help="graph YAML file (see the module docstring)")
    parser.add_argument("--dry-run", action="store_true",
                        help="print the resolved commands and environments, start nothing")
    args = parser.parse_args(None if argv is None else list(argv))
    try:
        graph = load_graph(args.graph)
    except GraphError as exc:
        print(f"emp-launch: error: {exc}", file=sys.stderr)
        return 2
    if args.dry_run:
        print(_describe(graph, os.environ))
        return 0
    launcher = Launcher(graph)

    def on_signal(_signum: int, _frame: Any) -> None:
        launcher.request_stop()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        return launcher.run()
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


if __name__ == "__main__":
    sys.exit(main())
