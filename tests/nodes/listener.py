"""Test listener: prints "heard: <data>" for each ``std_msgs/String`` on ``chatter``.

With ``exit_after:=N`` (> 0) it exits with ``exit_code`` after N messages.
"""

from __future__ import annotations

import os
import sys

from emp_ros.common import run_node


def make_node():
    from rclpy.node import Node
    from std_msgs.msg import String

    class Listener(Node):
        def __init__(self) -> None:
            super().__init__("listener")
            self._exit_after = self.declare_parameter("exit_after", 0).value
            self._exit_code = self.declare_parameter("exit_code", 0).value
            self._heard = 0
            self.create_subscription(String, "chatter", self._on_msg, 10)
            print(f"listener ready pid={os.getpid()}", flush=True)

        def _on_msg(self, msg: String) -> None:
            self._heard += 1
            print(f"heard: {msg.data}", flush=True)
            if self._exit_after and self._heard >= self._exit_after:
                print(f"listener exiting with code {self._exit_code}", flush=True)
                raise SystemExit(self._exit_code)

    return Listener()


def main() -> int:
    return run_node(make_node)


if __name__ == "__main__":
    sys.exit(main())
