"""The full ROS graph: `./dmr bench graph`.

1. --fast speed: a 60 s scenario in lockstep, as a multiple of real time.
2. Latency in real time: from a pose's stamp to the command frame answering it leaving for the
   serial port (the bridge stamps what it sent with the stamp of the measurement it answers;
   the recorder logs its arrival), p50 and p99.
3. Recorder drops at the graph's full rate: messages per periodic topic against the periods run.
"""

import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from dmr_bringup.analysis import load
from dmr_bringup.bag import read_messages
from dmr_bringup.recorder import PERIODIC_TOPICS


def launch(out, *args):
    cmd = [sys.executable, "-m", "dmr_bringup.cli", "launch", "sim", "--record", str(out), "--domain-id", "97", *args]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    if result.returncode != 0:
        raise SystemExit(f"launch failed:\n{result.stdout[-2000:]}\n{result.stderr[-2000:]}")
    wall = float(re.search(r"done after ([0-9.]+) s wall", result.stdout).group(1))
    return wall, sorted(Path(out).glob("*.mcap"))[0]


def main(argv=None):
    with tempfile.TemporaryDirectory() as tmp:
        wall, bag = launch(Path(tmp) / "fast", "--fast", "--duration", "60")
        print(f"--fast, 60 s scenario: {wall:.1f} s wall, {60.0 / wall:.1f}x real time")
        counts = {}
        for topic, _, _, _ in read_messages(bag):
            counts[topic] = counts.get(topic, 0) + 1
        expected = 601
        drops = {t: expected - counts.get(t, 0) for t in PERIODIC_TOPICS}
        print(f"recorder, lockstep: periods {expected}, missing per topic: {drops}")

        wall, bag = launch(Path(tmp) / "rt", "--duration", "20")
        msgs = load(bag)
        arrivals = {}
        for topic, _, _data, log_time in read_messages(bag, topics=["/dmr/wheel_voltage_cmd"]):
            arrivals.setdefault(topic, []).append(log_time * 1e-9)
        volts = msgs["/dmr/wheel_voltage_cmd"]
        poses = {round(t, 6) for t, _ in msgs["/vrpn_mocap/leader/pose"]}
        latency = [log - stamp for (stamp, _), log in zip(volts, arrivals["/dmr/wheel_voltage_cmd"]) if round(stamp, 6) in poses]
        latency = np.array(latency) * 1e3
        print(
            f"real time, pose stamp -> command frame sent: n {len(latency)}, p50 {np.percentile(latency, 50):.1f} ms, "
            f"p99 {np.percentile(latency, 99):.1f} ms"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
