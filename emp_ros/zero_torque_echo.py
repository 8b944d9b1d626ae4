"""Zero-torque echo peer of the simulator's lockstep loop (tests and benchmarks).

    python -m emp_ros.zero_torque_echo [--tagged] --ros-args ...

answers every ``joint_states`` message with seven zero torques on
``effort_controller/commands`` (tagged with the answered stamp if ``--tagged``): the raw
lockstep loop rate, without a controller's computation.
"""

from __future__ import annotations

import sys

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from .common import run_node

__all__ = ["main"]


def run(argv: list[str]) -> int:
    """Answer every joint state with zero torques (for measuring the raw lockstep loop rate)."""
    tagged = "--tagged" in argv

    qos = QoSProfile(
        depth=10,
        reliability=ReliabilityPolicy.RELIABLE,
        history=HistoryPolicy.KEEP_LAST,
        durability=DurabilityPolicy.VOLATILE,
    )

    class ZeroTorqueEcho(Node):
        def __init__(self) -> None:
            super().__init__("zero_torque_echo")
            self._msg = Float64MultiArray()
            self._msg.data = [0.0] * 7
            self._dim = MultiArrayDimension(label="stamp", size=0, stride=0)
            if tagged:
                self._msg.layout.dim = [self._dim]
            self._pub = self.create_publisher(Float64MultiArray, "effort_controller/commands", qos)
            self.create_subscription(JointState, "joint_states", self._on_state, qos)

        def _on_state(self, msg: JointState) -> None:
            if tagged:
                self._dim.size = msg.header.stamp.sec
                self._dim.stride = msg.header.stamp.nanosec
                self._msg.layout.dim = [self._dim]
            self._pub.publish(self._msg)

    return run_node(ZeroTorqueEcho, argv)


def main(argv: list[str] | None = None) -> int:
    """``python -m emp_ros.zero_torque_echo [--tagged] --ros-args ...``"""
    return run(list(sys.argv if argv is None else argv))


if __name__ == "__main__":
    sys.exit(main())
