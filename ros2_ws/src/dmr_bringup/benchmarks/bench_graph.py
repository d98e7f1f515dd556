"""The full ROS graph: `./dmr bench graph`.

1. --fast speed: a 60 s scenario in lockstep, as a multiple of real time.
2. Latency in real time: from a pose's stamp to the command frame answering it leaving for the
   serial port (the bridge stamps what it sent with the stamp of the measurement it answers;
   the recorder logs its arrival), p50 and p99.
3. Recorder drops at the graph's full rate: messages per periodic topic against the periods run.
4. The live view's cost: the same --fast run without the viewer (--no-view), with it, with a
   WebSocket client reading every channel, and with one that subscribes to every channel and
   never reads; wall time against the run without the viewer (goal: within 10 %).
"""

import asyncio
import json
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from dmr_bringup.analysis import load
from dmr_bringup.bag import read_messages
from dmr_bringup.recorder import PERIODIC_TOPICS


def launch(out, *args, client=None):
    """One run; `client`: "reading" or "stalled", a WebSocket client on the viewer meanwhile."""
    cmd = [sys.executable, "-m", "dmr_bringup.cli", "launch", "sim", "--record", str(out), "--domain-id", "97", "--view-port", "0", *args]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    for line in proc.stdout:
        lines.append(line)
        found = re.search(r"viewer: serving (ws://\S+)", line)
        if found and client:
            threading.Thread(target=asyncio.run, args=(_client(found.group(1), client),), daemon=True).start()
    proc.wait()
    out_text = "".join(lines)
    if proc.returncode != 0:
        raise SystemExit(f"launch failed:\n{out_text[-3000:]}")
    wall = float(re.search(r"done after ([0-9.]+) s wall", out_text).group(1))
    return wall, sorted(Path(out).glob("*.mcap"))[0]


async def _client(address, kind):
    import websockets

    async with websockets.connect(address, subprotocols=["foxglove.sdk.v1"], max_queue=1 if kind == "stalled" else 64) as ws:
        await ws.recv()  # serverInfo
        channels = {}
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and len(channels) < 19:
            msg = await asyncio.wait_for(ws.recv(), 10)
            if isinstance(msg, str) and json.loads(msg)["op"] == "advertise":
                channels.update({c["id"]: c for c in json.loads(msg)["channels"]})
        subscribe = [{"id": i, "channelId": c} for i, c in enumerate(channels)]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subscribe}))
        try:
            while True:
                if kind == "stalled":
                    await asyncio.sleep(3600)
                await ws.recv()
        except websockets.ConnectionClosed:
            pass


def main(argv=None):
    with tempfile.TemporaryDirectory() as tmp:
        if "--view-only" not in (argv or []):
            latency_and_drops(tmp)
        walls = {}
        for name, args, client in (
            ("no viewer", ("--no-view",), None),
            ("viewer", (), None),
            ("viewer + reading client", (), "reading"),
            ("viewer + stalled client", (), "stalled"),
        ):
            walls[name], _ = launch(Path(tmp) / name.replace(" ", "_"), "--fast", "--duration", "60", *args, client=client)
        base = walls["no viewer"]
        print("live view cost, --fast 60 s scenario (wall s, ratio to no viewer):")
        for name, wall in walls.items():
            print(f"  {name:26s} {wall:6.1f} s  {wall / base:5.2f}x")
    return 0


def latency_and_drops(tmp):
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


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
