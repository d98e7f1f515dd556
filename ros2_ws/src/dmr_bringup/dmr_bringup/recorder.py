"""`recorder`: every DMR topic, raw (serialized, never decoded), into one rosbag2-style MCAP.

Small zstd chunks and a flush every `flush_period` seconds: a recorder killed with SIGKILL
leaves a file readable up to the last flush, and `./dmr bag recover FILE` rewrites it into a
complete, indexed MCAP. Log and publish time are the recorder's clock at reception (simulated
time when use_sim_time is on): rclpy does not hand a raw subscription the sender's timestamp.
"""

from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from dmr_dynamics.node_utils import Param, declare_params, diagnostic, positive, publish_diagnostics, run_node

from .bag import BagWriter, get_message, qos_yaml

# topic -> type, as in ../shared/DESIGN.md
TOPICS = {
    "/vrpn_mocap/leader/pose": "geometry_msgs/msg/PoseStamped",
    "/vrpn_mocap/follower/pose": "geometry_msgs/msg/PoseStamped",
    "/vrpn_mocap/leader/twist": "geometry_msgs/msg/TwistStamped",
    "/dmr/reference": "trajectory_msgs/msg/MultiDOFJointTrajectory",
    "/dmr/trajectory": "trajectory_msgs/msg/MultiDOFJointTrajectory",
    "/dmr/velocity_estimate": "geometry_msgs/msg/TwistWithCovarianceStamped",
    "/dmr/wheel_torque_cmd": "sensor_msgs/msg/JointState",
    "/dmr/wheel_voltage_cmd": "sensor_msgs/msg/JointState",
    "/dmr/ground_truth/leader": "nav_msgs/msg/Odometry",
    "/dmr/ground_truth/follower": "nav_msgs/msg/Odometry",
    "/clock": "rosgraph_msgs/msg/Clock",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/dmr/start": "std_msgs/msg/Empty",
}
LATCHED = {"/dmr/trajectory", "/dmr/start"}
# once per control period in a lockstep run (the rest: once, or at 1 Hz)
PERIODIC_TOPICS = [t for t in TOPICS if t not in LATCHED | {"/diagnostics"}]

PARAMS = [
    Param("output", "dmr.mcap", "path of the MCAP file to write"),
    Param("flush_period", 1.0, "seconds between flushes to disk (what a crash can lose)", positive, "> 0"),
    Param("chunk_size", 65536, "bytes per compressed chunk", positive, "> 0"),
    Param("exclude", [""], "topics not to record"),
    Param("topics", [""], "record only these topics (empty: every DMR topic)"),
    Param("run_config", "", "YAML of the run's node parameters, stored in the bag (metadata 'dmr_run') for replay"),
]


class Recorder(Node):
    def __init__(self):
        super().__init__("recorder")
        cfg = declare_params(self, PARAMS)
        self.bag = BagWriter(cfg["output"], chunk_size=cfg["chunk_size"])
        self.counts = {}
        self._types = {}
        if cfg["run_config"]:
            self.bag.add_metadata("dmr_run", {"nodes": cfg["run_config"]})
        only = {t for t in cfg["topics"] if t}
        for topic, type_name in TOPICS.items():
            if topic in cfg["exclude"] or (only and topic not in only):
                continue
            msg_type = get_message(type_name)
            self._types[topic] = msg_type
            qos = QoSProfile(
                depth=200,
                reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.TRANSIENT_LOCAL if topic in LATCHED else DurabilityPolicy.VOLATILE,
            )
            self.create_subscription(msg_type, topic, lambda data, t=topic, n=type_name: self._on_message(t, n, data), qos, raw=True)
        self.create_timer(cfg["flush_period"], self.bag.flush, clock=self._steady())
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_timer(
            1.0,
            lambda: publish_diagnostics(
                self,
                self.diag_pub,
                diagnostic(
                    "recorder: bag",
                    f"{self.bag.messages} messages",
                    DiagnosticStatus.OK,
                    hardware_id=cfg["output"],
                    messages=self.bag.messages,
                    topics=len(self.counts),
                ),
            ),
            clock=self._steady(),
        )
        self.get_logger().info(f"recording to {cfg['output']}")
        print(f"recorder: writing {cfg['output']}", flush=True)

    @staticmethod
    def _steady():
        from rclpy.clock import Clock, ClockType

        return Clock(clock_type=ClockType.STEADY_TIME)

    def _on_message(self, topic, type_name, data: bytes):
        if topic not in self.counts:
            offered = [info.qos_profile for info in self.get_publishers_info_by_topic(topic)]
            self.bag.add_topic(topic, type_name, qos_yaml(offered))
            self.counts[topic] = 0
        self.bag.write(topic, data, self.get_clock().now().nanoseconds)
        self.counts[topic] += 1

    def close(self):
        self.bag.close()
        print(
            f"recorder: {self.bag.messages} messages on {len(self.counts)} topics in {self.bag.path} ({time.strftime('%H:%M:%S')})",
            flush=True,
        )


def main(args=None) -> int:
    return run_node(Recorder, args, on_exit=Recorder.close)


if __name__ == "__main__":
    raise SystemExit(main())
