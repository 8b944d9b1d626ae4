"""``emp-extract-node``: the node variant of ``emp-extract`` (demonstration bag -> task file).

Run: ``emp-extract-node --ros-args -p bag:=demo1`` (extracts at start), or without ``bag`` and
send requests. Topics:

subscribes  ``/emp/extract/request``  std_msgs/String: a bag path, or JSON
                                      ``{"bag": ..., "output": ...}``
publishes   ``/emp/extract/result``   std_msgs/String (transient-local): JSON ``{"ok": bool,
                                      "bag", "task_file", "report", "summary", "end_object",
                                      "end_keypose", "start", "timings_s", "error"}``
            ``/emp/status``           diagnostic_msgs/DiagnosticArray (``emp_extract``)

One extraction at a time, in a worker thread (the node keeps answering); a request that
arrives while one runs is refused (result ``ok: false``, error "busy"). Parameters:
``bag`` (""), ``output`` ("": ``<bag>_task.npz`` beside the bag), ``gripper_topic``,
``gripper_state_topic``, ``object_prefix``, ``base_frame``, ``end_object`` ("": automatic),
``start_object`` ("": automatic, or ``robot``), ``n_components`` (0: automatic), ``plot``
(true). The work is :mod:`emp_ros.extract` / :mod:`emp_perception.extract`.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from std_msgs.msg import String

from emp_core.robot.fr3 import BASE_FRAME

from .common import latched_qos, run_node

__all__ = ["ExtractNode", "make_extract_node_class", "main", "PARAMETERS", "run_extraction"]

PARAMETERS = {
    "bag": "",
    "output": "",
    "gripper_topic": "/demo_gripper/pose",
    "gripper_state_topic": "/demo_gripper/joint_states",
    "object_prefix": "/objects",
    "base_frame": BASE_FRAME,
    "end_object": "",
    "start_object": "",
    "n_components": 0,
    "plot": True,
}


def run_extraction(bag: str, output: str, params: dict) -> dict:
    """Bag -> task file; returns the result mapping (``ok`` False with ``error`` on failure)."""
    import numpy as np

    from emp_core.exceptions import EmpError
    from emp_core.io.bag import BagError
    from emp_perception.extract import (
        ExtractionSettings,
        extract_demonstration,
        fit_task,
        write_outputs,
    )

    from .extract import read_demo_bag

    out = output or str(Path(bag).with_name(Path(bag).name + "_task.npz"))
    result: dict = {"ok": False, "bag": bag, "task_file": None, "error": ""}
    try:
        kw = {k: params[k] for k in ("end_object", "start_object") if params.get(k)}
        settings = ExtractionSettings(**kw)
        t0 = time.perf_counter()
        rec = read_demo_bag(
            bag,
            gripper_topic=params["gripper_topic"],
            gripper_state_topic=params["gripper_state_topic"] or None,
            object_prefix=params["object_prefix"],
            base_frame=params["base_frame"],
            closed_below=settings.closed_below,
        )
        read_s = time.perf_counter() - t0
        ex = extract_demonstration(rec, settings)
        ex.timings_s["read"] = read_s
        t1 = time.perf_counter()
        seg = fit_task(ex, n_components=int(params["n_components"]) or None)
        ex.timings_s["fit"] = time.perf_counter() - t1
        files = write_outputs(out, ex, seg, plot=bool(params["plot"]))
    except (EmpError, BagError, OSError, ValueError) as exc:
        result["error"] = str(exc)
        return result
    result.update(
        ok=True,
        task_file=str(files["task"]),
        report=str(files["report"]),
        summary=str(files["summary"]) if "summary" in files else None,
        end_object=ex.end_object,
        end_keypose=np.asarray(ex.end_keypose).tolist(),
        start=ex.start_object,
        n_components=int(seg.policy.n_components),
        timings_s={k: float(v) for k, v in ex.timings_s.items()},
    )
    return result


class ExtractNode(Node):
    """See the module docstring: extracts task files from demonstration bags on request."""

    def __init__(self) -> None:
        super().__init__("emp_extract")
        for name, default in PARAMETERS.items():
            self.declare_parameter(name, default)
        self.params = {n: self.get_parameter(n).value for n in PARAMETERS}
        self.result_pub = self.create_publisher(String, "emp/extract/result", latched_qos(1))
        self.status_pub = self.create_publisher(DiagnosticArray, "emp/status", latched_qos(1))
        self.create_subscription(String, "emp/extract/request", self._on_request, 10)
        self._busy = threading.Lock()
        self._done = 0
        self._failed = 0
        self._status(DiagnosticStatus.OK, "idle")
        if self.params["bag"]:
            self._start(str(self.params["bag"]), str(self.params["output"]))

    def _on_request(self, msg) -> None:
        text = msg.data.strip()
        bag, output = text, ""
        if text.startswith("{"):
            try:
                d = json.loads(text)
                bag, output = str(d["bag"]), str(d.get("output", ""))
            except (ValueError, KeyError, TypeError) as exc:
                self._publish({"ok": False, "bag": text, "error": f"bad request: {exc}"})
                return
        self._start(bag, output)

    def _start(self, bag: str, output: str) -> None:
        if not self._busy.acquire(blocking=False):
            self._publish({"ok": False, "bag": bag, "error": "busy: an extraction is running"})
            return
        self._status(DiagnosticStatus.OK, f"extracting {bag}")
        threading.Thread(target=self._work, args=(bag, output), daemon=True).start()

    def _work(self, bag: str, output: str) -> None:
        try:
            res = run_extraction(bag, output, self.params)
        finally:
            self._busy.release()
        self._publish(res)

    def _publish(self, res: dict) -> None:
        if res.get("ok"):
            self._done += 1
            self.get_logger().info(
                f"{res['bag']} -> {res['task_file']} (end object {res['end_object']})"
            )
            self._status(DiagnosticStatus.OK, f"wrote {res['task_file']}", res)
        else:
            self._failed += 1
            self.get_logger().error(f"{res.get('bag')}: {res.get('error')}")
            self._status(DiagnosticStatus.ERROR, f"{res.get('bag')}: {res.get('error')}", res)
        self.result_pub.publish(String(data=json.dumps(res)))

    def _status(self, level, message: str, res: dict | None = None) -> None:
        values = {"extractions": str(self._done), "failures": str(self._failed)}
        if res:
            values.update(
                {
                    k: json.dumps(v) if not isinstance(v, str) else v
                    for k, v in res.items()
                    if k in ("bag", "task_file", "end_object", "start", "error")
                }
            )
        s = DiagnosticStatus(
            level=level, name="emp_extract", message=message, hardware_id="emp"
        )
        s.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [s]
        self.status_pub.publish(arr)


def make_extract_node_class() -> type[ExtractNode]:
    """:class:`ExtractNode` (the factory of the time its rclpy imports were deferred)."""
    return ExtractNode


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``emp-extract-node``; accepts standard ``--ros-args``."""
    return run_node(ExtractNode, argv, usage=__doc__.strip())


if __name__ == "__main__":
    sys.exit(main())
