"""`recorder`: every DMR topic, raw (serialized, never decoded), into one rosbag2-style MCAP.

Small zstd chunks and a flush every `flush_period` seconds: a recorder killed with SIGKILL
leaves a file readable up to the last flush, and `./dmr bag recover FILE` rewrites it into a
complete, indexed MCAP. Log and publish time are the recorder's clock at reception (simulated
time when use_sim_time is on): rclpy does not hand a raw subscription the sender's timestamp.
"""

from __future__ import annotations

import time

from dmr_common.node import OK, DMRNode, Param, positive, status
from dmr_common.topics import TOPICS, WRITER_HISTORY

from .bag import BagWriter, qos_yaml

# once per control period in a lockstep run (the rest: once, or at 1 Hz)
PERIODIC_TOPICS = [t.name for t in TOPICS.values() if t.periodic]


class Recorder(DMRNode):
    PARAMS = [
        Param("output", "dmr.mcap", "path of the MCAP file to write"),
        Param("flush_period", 1.0, "seconds between flushes to disk (what a crash can lose)", positive, "> 0"),
        Param("chunk_size", 65536, "bytes per compressed chunk", positive, "> 0"),
        Param("exclude", [""], "topics not to record"),
        Param("topics", [""], "record only these topics (empty: every DMR topic)"),
        Param("run_config", "", "YAML of the run's node parameters, stored in the bag (metadata 'dmr_run') for replay"),
    ]

    def __init__(self):
        super().__init__("recorder")
        cfg = self.cfg
        self.bag = BagWriter(cfg["output"], chunk_size=cfg["chunk_size"])
        self.counts = {}
        if cfg["run_config"]:
            self.bag.add_metadata("dmr_run", {"nodes": cfg["run_config"]})
        only = {t for t in cfg["topics"] if t}
        for topic in TOPICS.values():
            if topic.name in cfg["exclude"] or (only and topic.name not in only):
                continue
            # raw: the bytes as they came, never decoded; as deep a queue as the writers keep, so that a burst is not dropped
            self.subscribe(topic, lambda data, t=topic: self._on_message(t, data), raw=True, depth=WRITER_HISTORY)
        self.create_timer(cfg["flush_period"], self.bag.flush, clock=self.steady_clock)
        self.get_logger().info(f"recording to {cfg['output']}")
        print(f"recorder: writing {cfg['output']}", flush=True)

    def _on_message(self, topic, data: bytes):
        if topic.name not in self.counts:
            offered = [info.qos_profile for info in self.get_publishers_info_by_topic(topic.name)]
            self.bag.add_topic(topic.name, topic.type, qos_yaml(offered))
            self.counts[topic.name] = 0
        self.bag.write(topic.name, data, self.get_clock().now().nanoseconds)
        self.counts[topic.name] += 1

    def diagnostics(self):
        return status(
            "recorder: bag",
            f"{self.bag.messages} messages",
            OK,
            hardware_id=self.cfg["output"],
            messages=self.bag.messages,
            topics=len(self.counts),
        )

    def on_shutdown(self):
        self.bag.close()
        print(
            f"recorder: {self.bag.messages} messages on {len(self.counts)} topics in {self.bag.path} ({time.strftime('%H:%M:%S')})",
            flush=True,
        )


main = Recorder.main

if __name__ == "__main__":
    raise SystemExit(main())
