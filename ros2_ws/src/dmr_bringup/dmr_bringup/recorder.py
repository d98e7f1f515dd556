"""`recorder`: every DMR topic, raw (serialized, never decoded), into one rosbag2-style MCAP.

Small zstd chunks and a flush every `flush_period` seconds: a recorder killed with SIGKILL
leaves a file readable up to the last flush, and `./dmr bag recover FILE` rewrites it into a
complete, indexed MCAP. Log time is the recorder's clock at reception (simulated time when
use_sim_time is on); publish time is when the publisher sent it, on the host's clock (the
middleware's source timestamp), as rosbag2 writes them. What came in is taken in batches, every
`poll_period` of wall time (dmr_common.node.PolledInputs: one wake of the process a batch, where
it had one a message, 13 a lockstep period), each message at its place in the batch by the time
it was sent; /clock is in the batch too and sets the clock where it was sent, so that a message
is logged at the newest /clock sent before it. A crash can lose up to REORDER_WINDOW and a batch
more than the last flush.
"""

from __future__ import annotations

import time

from dmr_common.node import OK, DMRNode, Param, PolledInputs, positive, status
from dmr_common.topics import CLOCK, TOPICS, WRITER_HISTORY

from .bag import BagWriter, qos_yaml

# s a polled message waits after it was sent, for a /clock sent before it and still on its way
REORDER_WINDOW = 0.1
# once per control period in a lockstep run (the rest: once, or at 1 Hz)
PERIODIC_TOPICS = [t.name for t in TOPICS.values() if t.periodic]


class Recorder(DMRNode):
    PARAMS = [
        Param("output", "dmr.mcap", "path of the MCAP file to write"),
        Param("flush_period", 1.0, "seconds between flushes to disk (what a crash can lose)", positive, "> 0"),
        Param(
            "poll_period",
            0.02,
            "s of wall time between two batches of what came in (one wake of the recorder a batch)",
            positive,
            "> 0",
        ),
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
        self._inputs_polled = PolledInputs(self)
        self._sim_time = self.get_parameter("use_sim_time").value
        self._set_clock = None  # polled, on simulated time: /clock sets the clock in its place in the batch
        self._pending = []  # taken, not yet written (_poll)
        for topic in TOPICS.values():
            if topic.name in cfg["exclude"] or (only and topic.name not in only):
                continue
            # raw: the bytes as they came, never decoded; as deep a queue as the writers keep, so
            # that a burst (or a batch) is not dropped
            self._inputs_polled.add(topic, WRITER_HISTORY)
            if topic is CLOCK and self._sim_time:
                self._set_clock = self.clock_setter()
        self.create_timer(cfg["poll_period"], self._poll, clock=self.steady_clock)
        self.create_timer(cfg["flush_period"], self.bag.flush, clock=self.steady_clock)
        self.get_logger().info(f"recording to {cfg['output']}")
        print(f"recorder: writing {cfg['output']}", flush=True)

    def _poll(self, last=False):
        """What was sent up to REORDER_WINDOW ago, in the order it was sent (the publishers'
        source timestamps, one host clock), each logged on simulated time at the newest /clock
        sent before it, else at its reception's wall time; the rest waits for the next batch
        (`last`: nothing waits). In the order of reception, a reference answering /clock(t)
        could come in before that /clock did (dmr_sim sends it to eight readers one after the
        other) and, the /clock left for the next batch, be logged a period early."""
        self._pending += self._inputs_polled.take()
        self._pending.sort(key=lambda item: item[0]["source_timestamp"])
        cut = len(self._pending)
        if not last:
            sent_before = time.time_ns() - int(REORDER_WINDOW * 1e9)
            cut = next((i for i, item in enumerate(self._pending) if item[0]["source_timestamp"] > sent_before), cut)
        batch, self._pending = self._pending[:cut], self._pending[cut:]
        for info, topic, data in batch:
            if topic is CLOCK and self._set_clock is not None:
                self._set_clock(data)
            log_time = self.get_clock().now().nanoseconds if self._sim_time else info["received_timestamp"]
            self._on_message(topic, data, log_time, info["source_timestamp"] or log_time)

    def _on_message(self, topic, data: bytes, log_time: int, publish_time: int):
        if topic.name not in self.counts:
            offered = [info.qos_profile for info in self.get_publishers_info_by_topic(topic.name)]
            self.bag.add_topic(topic.name, topic.type, qos_yaml(offered))
            self.counts[topic.name] = 0
        self.bag.write(topic.name, data, log_time, publish_time)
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
        self._poll(last=True)
        self._inputs_polled.destroy()
        self.bag.close()
        print(
            f"recorder: {self.bag.messages} messages on {len(self.counts)} topics in {self.bag.path} ({time.strftime('%H:%M:%S')})",
            flush=True,
        )


main = Recorder.main

if __name__ == "__main__":
    raise SystemExit(main())
