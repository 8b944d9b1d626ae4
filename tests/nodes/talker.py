"""Test talker: publishes ``std_msgs/String`` "hello <n>" on ``chatter`` at ``rate_hz``.

Prints its environment checks at start-up (``env FASTDDS_BUILTIN_TRANSPORTS=...``) so launcher
tests can read them from the prefixed output. With ``ignore_sigint:=true`` it ignores SIGINT
and SIGTERM (a node that does not stop: the launcher must SIGKILL it).
"""

from __future__ import annotations

import os
import signal
import sys

from emp_ros.common import run_node

ENV_KEYS = ("FASTDDS_BUILTIN_TRANSPORTS", "ROS_DOMAIN_ID", "EMP_TEST_VAR", "EMP_TEST_NODE_VAR",
            "_ROS_WHEELS_BOOTSTRAP_COMPLETE")


def make_node():
    from rclpy.node import Node
    from std_msgs.msg import String

    class Talker(Node):
        def __init__(self) -> None:
            super().__init__("talker")
            rate = self.declare_parameter("rate_hz", 20.0).value
            if self.declare_parameter("ignore_sigint", False).value:
                signal.signal(signal.SIGINT, signal.SIG_IGN)
                signal.signal(signal.SIGTERM, signal.SIG_IGN)
            self._pub = self.create_publisher(String, "chatter", 10)
            self._n = 0
            self.create_timer(1.0 / rate, self._tick)
            for key in ENV_KEYS:
                print(f"env {key}={os.environ.get(key, '<unset>')}", flush=True)
            print(f"talker ready pid={os.getpid()}", flush=True)

        def _tick(self) -> None:
            self._n += 1
            self._pub.publish(String(data=f"hello {self._n}"))

    return Talker()


def main() -> int:
    return run_node(make_node)


if __name__ == "__main__":
    sys.exit(main())
