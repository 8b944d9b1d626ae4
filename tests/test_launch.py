"""emp-launch: graph schema checks, command/environment building, and real 2-node graphs.

The node tests start ``python -m emp_ros.launch`` on graphs of the tiny nodes in
``tests/nodes`` (talker/listener on ``chatter``), each in its own ``ROS_DOMAIN_ID``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from emp_ros.launch import GraphError, child_environment, load_graph
from emp_ros.testing import REPO_ROOT, unique_domain_id, wait_until

START_TIMEOUT_S = 30.0  # two rclpy processes starting on a loaded 2-core machine
STOP_TIMEOUT_S = 15.0


def write_graph(tmp_path: Path, data, name: str = "graph.yaml") -> Path:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
    return path


def node(name: str, module: str = "tests.nodes.talker", **extra) -> dict:
    return {"name": name, "module": module, "cwd": str(REPO_ROOT), **extra}


# ------------------------------------------------------------------ schema (no processes)
SCHEMA_CASES = [
    ({"node": []}, r"unknown key 'node'; did you mean 'nodes'\?"),
    ({"nodes": [node("a", paramters=[])]}, r"nodes\[0\] \(a\): unknown key 'paramters'; "
                                           r"did you mean 'parameters'\?"),
    ({"env": {}}, r"'nodes' must be a non-empty list"),
    ({"nodes": []}, r"'nodes' must be a non-empty list"),
    ({"nodes": [{"module": "tests.nodes.talker"}]}, r"nodes\[0\]: name must be"),
    ({"nodes": [{"name": "a"}]}, r"exactly one of 'module' or 'executable'"),
    ({"nodes": [node("a", executable="python3")]}, r"exactly one of 'module' or 'executable'"),
    ({"nodes": [node("a", module="no_such_pkg.node")]}, r"module 'no_such_pkg.node' not found"),
    ({"nodes": [node("a", module="tests.nodes.no_such_node")]},
     r"module 'tests.nodes.no_such_node' not found"),
    ({"nodes": [{"name": "a", "executable": "no-such-exe-xyz"}]},
     r"executable 'no-such-exe-xyz' not found"),
    ({"nodes": [node("a", parameters=["missing.yaml"])]},
     r"parameters file .*missing.yaml not found"),
    ({"nodes": [node("a", parameters=[3])]}, r"file paths or mappings"),
    ({"nodes": [node("a", parameters=[{"x": None}])]}, r"parameter 'x' has no value"),
    ({"nodes": [node("a"), node("a")]}, r"node names must be unique, repeated: \['a'\]"),
    ({"on_exit": "restart", "nodes": [node("a")]}, r"on_exit must be one of"),
    ({"stop_timeout": 0, "nodes": [node("a")]}, r"stop_timeout must be a number > 0"),
    ({"env": {"A": [1]}, "nodes": [node("a")]}, r"env: A must be a scalar"),
    ({"env": {"1BAD": "x"}, "nodes": [node("a")]}, r"invalid variable name '1BAD'"),
    ({"nodes": [node("a", remappings=["a:=b"])]}, r"remappings must be a mapping"),
    ({"nodes": [node("a", args="--x")]}, r"args must be a list"),
    ({"nodes": [node("a", required="yes")]}, r"required must be true or false"),
    ({"nodes": [node("a", respawn_delay=-1)]}, r"respawn_delay must be a number >= 0"),
    ({"nodes": [node("a", max_respawns=1.5)]}, r"max_respawns must be an integer >= 0"),
    ({"nodes": [node("a", cwd="no/such/dir")]}, r"cwd .* is not a directory"),
    ("nodes: [name: a\n", r"invalid YAML"),
    ("- just\n- a list\n", r"top level must be a mapping"),
]


@pytest.mark.parametrize(("data", "match"), SCHEMA_CASES)
def test_invalid_graph_is_rejected_with_a_clear_message(tmp_path, data, match):
    path = write_graph(tmp_path, data)
    with pytest.raises(GraphError, match=match) as info:
        load_graph(path)
    assert str(info.value).startswith(str(path))  # names the file
    assert isinstance(info.value, ValueError)


def test_missing_graph_file_is_rejected(tmp_path):
    with pytest.raises(GraphError, match=r"cannot read graph file"):
        load_graph(tmp_path / "absent.yaml")


def test_command_line_is_built_from_parameters_remappings_and_relative_paths(tmp_path):
    (tmp_path / "params").mkdir()
    params_file = tmp_path / "params" / "talker.yaml"
    params_file.write_text("/**:\n  ros__parameters:\n    rate_hz: 5.0\n")
    graph_dir = tmp_path / "graphs"
    graph_dir.mkdir()
    path = write_graph(graph_dir, {
        "nodes": [{
            "name": "t",
            "module": "tests.nodes.talker",
            "cwd": os.path.relpath(REPO_ROOT, graph_dir),
            "args": ["--flag", 3],
            "ros_args": ["--log-level", "warn"],
            "node_name": "talker2",
            "namespace": "/robot",
            "remappings": {"chatter": "/other"},
            "parameters": [
                "../params/talker.yaml",
                {"rate_hz": 30.0, "id": "17", "on": True, "gains": [1.0, 2.5],
                 "nested": {"k": 2}, "mode": "lockstep"},
            ],
        }],
    })
    graph = load_graph(path)
    spec = graph.nodes[0]
    assert spec.cwd == REPO_ROOT
    assert spec.command == (
        sys.executable, "-m", "tests.nodes.talker", "--flag", "3",
        "--ros-args", "--log-level", "warn", "-r", "__node:=talker2", "-r", "__ns:=/robot",
        "-r", "chatter:=/other", "--params-file", str(params_file),
        "-p", "rate_hz:=30.0", "-p", "id:='17'", "-p", "on:=true", "-p", "gains:=[1.0, 2.5]",
        "-p", "nested.k:=2", "-p", "mode:=lockstep",
    )
    assert graph.on_exit == "stop_all"
    assert graph.stop_timeout == pytest.approx(5.0)
    assert (spec.required, spec.respawn, spec.max_respawns) == (False, False, None)


def test_executable_is_found_in_the_venv_bin_first(tmp_path):
    path = write_graph(tmp_path, {"nodes": [{"name": "py", "executable": "python"}]})
    spec = load_graph(path, caller_env={"PATH": ""}).nodes[0]
    assert spec.command == (str(Path(sys.executable).parent / "python"),)
    assert "--ros-args" not in spec.command  # no ROS argument, no --ros-args


def test_child_environment_merges_and_defaults():
    caller = {"PATH": "/bin", "_ROS_WHEELS_BOOTSTRAP_COMPLETE": "1", "KEEP": "caller",
              "DROP": "x"}
    env = child_environment(caller, {"KEEP": "node", "DROP": None, "NEW": "1"})
    assert env == {"PATH": "/bin", "KEEP": "node", "NEW": "1",
                   "FASTDDS_BUILTIN_TRANSPORTS": "SHM", "PYTHONUNBUFFERED": "1",
                   "OPENBLAS_NUM_THREADS": "1"}
    # A caller's (multi-host) transport choice wins over the default; an env can set it too.
    assert child_environment({"FASTDDS_BUILTIN_TRANSPORTS": "DEFAULT"})[
        "FASTDDS_BUILTIN_TRANSPORTS"] == "DEFAULT"
    assert child_environment({}, {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"})[
        "FASTDDS_BUILTIN_TRANSPORTS"] == "UDPv4"
    # The bootstrap flag survives only when a graph sets it on purpose.
    assert child_environment(caller, {"_ROS_WHEELS_BOOTSTRAP_COMPLETE": "1"})[
        "_ROS_WHEELS_BOOTSTRAP_COMPLETE"] == "1"
    assert caller["DROP"] == "x"  # caller's mapping untouched


def test_graph_and_node_env_are_merged_in_order(tmp_path):
    path = write_graph(tmp_path, {
        "env": {"A": "graph", "B": "graph", "N": 17, "FLAG": True},
        "nodes": [node("a", env={"B": "node", "A": None})],
    })
    spec = load_graph(path).nodes[0]
    assert dict(spec.env) == {"A": None, "B": "node", "N": "17", "FLAG": "true"}


def test_environment_variables_are_substituted(tmp_path):
    (tmp_path / "p.yaml").write_text("/**:\n  ros__parameters: {}\n")
    path = write_graph(tmp_path, {
        "env": {"FROM_CALLER": "${HOME_DIR}/x", "PICK": "graph"},
        "nodes": [node("a", args=["${PICK}", "${UNSET:-fallback}"],
                       parameters=["${PDIR}/p.yaml", {"task_file": "${FROM_CALLER}/task.yaml",
                                                      "ids": ["${PICK}", 2]}],
                       env={"PICK": "node"})],
    })
    caller = {"HOME_DIR": "/data", "PDIR": str(tmp_path), "PATH": os.environ["PATH"]}
    spec = load_graph(path, caller_env=caller).nodes[0]
    assert spec.command[3:] == (
        "node", "fallback", "--ros-args", "--params-file", str(tmp_path / "p.yaml"),
        "-p", "task_file:=/data/x/task.yaml", "-p", "ids:=[node, 2]")
    assert spec.env["FROM_CALLER"] == "/data/x"
    with pytest.raises(GraphError, match=r"nodes\[0\] \(a\): environment variable PDIR is not set"):
        load_graph(path, caller_env={"HOME_DIR": "/data"})
    with pytest.raises(GraphError, match=r"graph: env: FROM_CALLER: environment variable HOME_DIR"):
        load_graph(path, caller_env={})


CONFIG_GRAPHS = sorted((REPO_ROOT / "config" / "graphs").glob("*.yaml"))


@pytest.mark.parametrize("path", CONFIG_GRAPHS, ids=[p.stem for p in CONFIG_GRAPHS])
def test_shipped_graph_files_are_valid(path):
    env = {**os.environ, "EMP_TASK_FILE": "/tmp/task.yaml"}
    graph = load_graph(path, caller_env=env)
    assert graph.on_exit == "stop_all" and graph.description
    assert {"sim", "controller"} <= {n.name for n in graph.nodes}


def test_closed_loop_graph_demands_a_task_file():
    assert {p.name for p in CONFIG_GRAPHS} >= {"sim_controller.yaml", "closed_loop.yaml"}
    env = {k: v for k, v in os.environ.items() if k != "EMP_TASK_FILE"}
    with pytest.raises(GraphError, match=r"\(policy\): environment variable EMP_TASK_FILE"):
        load_graph(REPO_ROOT / "config" / "graphs" / "closed_loop.yaml", caller_env=env)


def test_cli_reports_an_invalid_graph_in_one_line_with_exit_code_2(tmp_path):
    path = write_graph(tmp_path, {"nodes": [node("a", module="no_such_pkg.node")]})
    proc = subprocess.run([sys.executable, "-m", "emp_ros.launch", str(path)],
                          capture_output=True, text=True, timeout=60, cwd=REPO_ROOT)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("emp-launch: error: ")
    assert "no_such_pkg.node" in lines[0]


def test_dry_run_prints_commands_and_starts_nothing(tmp_path):
    path = write_graph(tmp_path, {"env": {"EMP_TEST_VAR": "graph"}, "nodes": [node("a")]})
    proc = subprocess.run([sys.executable, "-m", "emp_ros.launch", str(path), "--dry-run"],
                          capture_output=True, text=True, timeout=60, cwd=REPO_ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "[a] " in proc.stdout and "-m tests.nodes.talker" in proc.stdout
    assert "env: EMP_TEST_VAR=graph" in proc.stdout
    assert "started" not in proc.stderr


# ------------------------------------------------------------------ real graphs
class LaunchRun:
    """``python -m emp_ros.launch <graph>`` with its stdout/stderr collected line by line."""

    def __init__(self, graph: Path, env: dict[str, str] | None = None) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "emp_ros.launch", str(graph)], cwd=REPO_ROOT,
            env=os.environ.copy() if env is None else env, stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        self.out: list[str] = []
        self.err: list[str] = []
        self._threads = [
            threading.Thread(target=self._read, args=(self.proc.stdout, self.out), daemon=True),
            threading.Thread(target=self._read, args=(self.proc.stderr, self.err), daemon=True),
        ]
        for thread in self._threads:
            thread.start()

    @staticmethod
    def _read(stream, sink: list[str]) -> None:
        for line in stream:
            sink.append(line.rstrip("\n"))

    def text(self) -> str:
        return "\n".join(self.out + self.err)

    @property
    def stderr(self) -> str:
        return "\n".join(self.err)

    def wait_for(self, needle: str, timeout: float = START_TIMEOUT_S) -> bool:
        return wait_until(lambda: needle in self.text() or self.proc.poll() is not None, timeout) \
            and needle in self.text()

    def pid_of(self, name: str) -> list[int]:
        """Pids of every start of node ``name`` (from the launcher's 'started' lines)."""
        tag = f"[emp-launch] started {name} (pid "
        return [int(line[len(tag):].split(")")[0]) for line in list(self.err)
                if line.startswith(tag)]

    def wait(self, timeout: float = STOP_TIMEOUT_S) -> int:
        try:
            code = self.proc.wait(timeout)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
        for thread in self._threads:
            thread.join(5.0)
        return code

    def __enter__(self) -> LaunchRun:
        return self

    def __exit__(self, *exc) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def gone(pid: int) -> bool:
    """True if ``pid`` is neither alive nor a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] == "X"
    except FileNotFoundError:
        return True


@pytest.mark.ros
def test_two_node_graph_runs_with_prefixed_logs_and_clean_child_environment(tmp_path):
    """The launcher itself runs with the bootstrap flag but no library path: children must
    still import rclpy (the launcher strips the flag), talk over DDS, and see the merged env."""
    dom = unique_domain_id()
    path = write_graph(tmp_path, {
        "env": {"ROS_DOMAIN_ID": str(dom), "EMP_TEST_VAR": "graph"},
        "nodes": [
            node("talker", parameters=[{"rate_hz": 20.0}], env={"EMP_TEST_NODE_VAR": "node"}),
            node("listener", module="tests.nodes.listener", parameters=[{"exit_after": 5}]),
        ],
    })
    env = {k: v for k, v in os.environ.items()
           if k not in ("LD_LIBRARY_PATH", "FASTDDS_BUILTIN_TRANSPORTS")}
    env["_ROS_WHEELS_BOOTSTRAP_COMPLETE"] = "1"
    start = time.monotonic()
    with LaunchRun(path, env) as run:
        code = run.wait(START_TIMEOUT_S + STOP_TIMEOUT_S)
    elapsed = time.monotonic() - start
    assert code == 0, run.text()
    heard = [line for line in run.out if line.startswith("[listener] heard: hello ")]
    assert len(heard) == 5
    assert "[talker]   env FASTDDS_BUILTIN_TRANSPORTS=SHM" in run.out  # launcher default
    assert f"[talker]   env ROS_DOMAIN_ID={dom}" in run.out
    assert "[talker]   env EMP_TEST_VAR=graph" in run.out
    assert "[talker]   env EMP_TEST_NODE_VAR=node" in run.out
    assert not any("EMP_TEST_NODE_VAR=node" in line for line in run.out
                   if line.startswith("[listener]"))
    # Every line of node output carries its node's prefix.
    assert all(line.startswith(("[talker]   ", "[listener] ")) for line in run.out), run.out
    assert "[emp-launch] listener exited (exit code 0): stopping all nodes" in run.text()
    assert "[emp-launch] talker stopped" in run.stderr
    assert all(gone(pid) for name in ("talker", "listener") for pid in run.pid_of(name))
    print(f"2-node graph: start, 5 messages, stop in {elapsed:.2f} s")


@pytest.mark.ros
def test_leaked_bootstrap_flag_breaks_rclpy_which_the_launcher_reports(tmp_path):
    """Control for the test above: setting the flag on purpose reproduces the failure."""
    path = write_graph(tmp_path, {
        "env": {"ROS_DOMAIN_ID": str(unique_domain_id()), "_ROS_WHEELS_BOOTSTRAP_COMPLETE": "1"},
        "nodes": [node("listener", module="tests.nodes.listener")],
    })
    env = {k: v for k, v in os.environ.items() if k != "LD_LIBRARY_PATH"}
    with LaunchRun(path, env) as run:
        code = run.wait(START_TIMEOUT_S)
    assert code == 1
    assert "ImportError" in run.text() and "librcl" in run.text()
    assert "[emp-launch] listener exited (exit code 1)" in run.text()


@pytest.mark.ros
def test_failing_node_stops_the_graph_with_nonzero_code(tmp_path):
    path = write_graph(tmp_path, {
        "env": {"ROS_DOMAIN_ID": str(unique_domain_id())},
        "nodes": [
            node("talker", parameters=[{"rate_hz": 20.0}]),
            node("listener", module="tests.nodes.listener",
                 parameters=[{"exit_after": 2, "exit_code": 3}]),
        ],
    })
    with LaunchRun(path) as run:
        code = run.wait(START_TIMEOUT_S + STOP_TIMEOUT_S)
    assert code == 1, run.text()
    assert "[emp-launch] listener exited (exit code 3): stopping all nodes" in run.text()
    assert "[emp-launch] talker stopped" in run.stderr


@pytest.mark.ros
def test_killed_node_stops_all_and_sigint_ends_a_stubborn_node_with_sigkill(tmp_path):
    """SIGKILL one node: the others get SIGINT; one that ignores it is killed after stop_timeout."""
    path = write_graph(tmp_path, {
        "env": {"ROS_DOMAIN_ID": str(unique_domain_id())},
        "stop_timeout": 1.5,
        "nodes": [
            node("talker", parameters=[{"rate_hz": 20.0}]),
            node("stubborn", parameters=[{"ignore_sigint": True}], node_name="stubborn",
                 remappings={"chatter": "other"}),
            node("listener", module="tests.nodes.listener"),
        ],
    })
    with LaunchRun(path) as run:
        assert run.wait_for("[listener] heard: hello"), run.text()
        assert run.wait_for("[stubborn] talker ready"), run.text()
        [talker_pid] = run.pid_of("talker")
        os.kill(talker_pid, signal.SIGKILL)
        t_kill = time.monotonic()
        code = run.wait(STOP_TIMEOUT_S)
        stop_time = time.monotonic() - t_kill
    assert code == 1, run.text()
    assert "[emp-launch] talker exited (signal SIGKILL): stopping all nodes" in run.stderr
    assert "[emp-launch] listener stopped" in run.stderr
    assert "[emp-launch] stubborn did not stop within 1.5 s: SIGKILL" in run.stderr
    assert 1.4 < stop_time < 1.5 + 5.0
    pids = [p for name in ("talker", "stubborn", "listener") for p in run.pid_of(name)]
    assert len(pids) == 3 and all(gone(pid) for pid in pids)


@pytest.mark.ros
def test_sigint_stops_all_nodes_cleanly_with_code_0(tmp_path):
    path = write_graph(tmp_path, {
        "env": {"ROS_DOMAIN_ID": str(unique_domain_id())},
        "nodes": [node("talker"), node("listener", module="tests.nodes.listener")],
    })
    with LaunchRun(path) as run:
        assert run.wait_for("[listener] heard: hello"), run.text()
        run.proc.send_signal(signal.SIGINT)
        t_sigint = time.monotonic()
        code = run.wait(STOP_TIMEOUT_S)
        stop_time = time.monotonic() - t_sigint
    assert code == 0, run.text()
    assert "[emp-launch] stop requested: stopping all nodes" in run.stderr
    assert "[emp-launch] talker stopped" in run.stderr
    assert "[emp-launch] listener stopped" in run.stderr
    assert stop_time < 5.0
    assert all(gone(pid) for name in ("talker", "listener") for pid in run.pid_of(name))


@pytest.mark.ros
def test_second_sigint_kills_at_once(tmp_path):
    path = write_graph(tmp_path, {
        "env": {"ROS_DOMAIN_ID": str(unique_domain_id())},
        "stop_timeout": 60.0,
        "nodes": [node("stubborn", parameters=[{"ignore_sigint": True}])],
    })
    with LaunchRun(path) as run:
        assert run.wait_for("[stubborn] talker ready"), run.text()
        run.proc.send_signal(signal.SIGINT)
        assert run.wait_for("stop requested: stopping all nodes")
        run.proc.send_signal(signal.SIGINT)
        t_second = time.monotonic()
        code = run.wait(STOP_TIMEOUT_S)
        elapsed = time.monotonic() - t_second
    assert code == 1, run.text()
    assert "[emp-launch] stubborn killed on second stop request: SIGKILL" in run.stderr
    assert run.stderr.count("SIGKILL") == 2  # the announcement and one kill line
    assert elapsed < 5.0
    assert all(gone(pid) for pid in run.pid_of("stubborn"))


@pytest.mark.ros
def test_keep_running_reaps_a_dead_node_and_respawn_restarts_one(tmp_path):
    """keep_running: a killed node is reaped (no zombie) while the rest run on; a respawning
    node is restarted max_respawns times, then its exit (code 0) stops the graph cleanly...
    except that the killed node counts as a failure, so the exit code is 1."""
    path = write_graph(tmp_path, {
        "env": {"ROS_DOMAIN_ID": str(unique_domain_id())},
        "on_exit": "keep_running",
        "nodes": [
            node("talker", parameters=[{"rate_hz": 20.0}]),
            node("victim", module="tests.nodes.listener", node_name="victim"),
            node("listener", module="tests.nodes.listener", parameters=[{"exit_after": 3}],
                 respawn=True, respawn_delay=0.1, max_respawns=2, required=True),
        ],
    })
    with LaunchRun(path) as run:
        assert run.wait_for("[victim]   heard: hello"), run.text()
        [victim_pid] = run.pid_of("victim")
        os.kill(victim_pid, signal.SIGKILL)
        assert run.wait_for("victim exited (signal SIGKILL); the other nodes keep running")
        assert run.proc.poll() is None
        assert wait_until(lambda: gone(victim_pid), 2.0), "victim left as a zombie"
        code = run.wait(START_TIMEOUT_S * 2)
    assert code == 1, run.text()
    assert len(run.pid_of("listener")) == 3  # first start + 2 respawns
    assert "listener exited (exit code 0); respawning in 0.1 s (2/2)" in run.stderr
    assert "[emp-launch] listener exited (exit code 0): stopping all nodes" in run.stderr
    assert "[emp-launch] talker stopped" in run.stderr


@pytest.mark.ros
def test_shipped_sim_controller_graph_runs_and_stops_on_sigint():
    """The real simulator and controller under the launcher: both come up, the lockstep loop
    runs (the sim reports steps), SIGINT stops both (and the sim's render worker) cleanly."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(unique_domain_id()), "EMP_SCENE": "empty"}
    with LaunchRun(REPO_ROOT / "config" / "graphs" / "sim_controller.yaml", env) as run:
        assert run.wait_for("controller ready", 60.0), run.text()
        assert run.wait_for("sim ready", 60.0), run.text()
        assert run.wait_for("[sim]        [INFO]", 60.0)
        assert wait_until(lambda: "steps/s" in run.text() or run.proc.poll() is not None, 30.0), \
            run.text()
        assert run.proc.poll() is None, run.text()
        run.proc.send_signal(signal.SIGINT)
        code = run.wait(STOP_TIMEOUT_S)
    assert code == 0, run.text()
    assert "[emp-launch] sim stopped" in run.stderr
    assert "[emp-launch] controller stopped" in run.stderr
    assert all(gone(pid) for name in ("sim", "controller") for pid in run.pid_of(name))
