"""The live view, held against a real client: a WebSocket client (Python `websockets`, with the
subprotocol foxglove-sdk speaks) on a running `./dmr launch sim --fast`, checked against the bag
of the same run; and a client that subscribes to everything and never reads, which must not
change the run."""

import asyncio
import base64
import json
import re
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from graph_run import launch_cmd

from dmr_bringup.bag import message_definition, read_messages

websockets = pytest.importorskip("websockets")
SUBPROTOCOL = "foxglove.sdk.v1"


def _protobuf_class(schema_b64: str, name: str):
    """The message class of `name` from the FileDescriptorSet a protobuf channel advertises."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


async def _clients(address: str):
    """A reading client (leader pose and scene) and a stalled one (everything, never read)."""
    async with (
        websockets.connect(address, subprotocols=[SUBPROTOCOL]) as reader,
        websockets.connect(address, subprotocols=[SUBPROTOCOL], max_queue=1) as stalled,
    ):
        info = json.loads(await reader.recv())
        channels = {}
        while not {"/vrpn_mocap/leader/pose", "/dmr/scene", "/dmr/markers"} <= set(channels):
            msg = json.loads(await reader.recv())
            if msg["op"] == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
        wanted = {1: "/vrpn_mocap/leader/pose", 2: "/dmr/scene"}
        subscribe = [{"id": i, "channelId": channels[t]["id"]} for i, t in wanted.items()]
        await reader.send(json.dumps({"op": "subscribe", "subscriptions": subscribe}))
        everything = [{"id": i, "channelId": c["id"]} for i, c in enumerate(channels.values())]
        await stalled.send(json.dumps({"op": "subscribe", "subscriptions": everything}))
        received = {t: [] for t in wanted.values()}
        try:
            while True:
                msg = await asyncio.wait_for(reader.recv(), 120)
                if isinstance(msg, bytes) and msg[0] == 1:  # MessageData: opcode, subscription, log time, payload
                    _, sub, log_time = struct.unpack_from("<BIQ", msg)
                    received[wanted[sub]].append((log_time, msg[13:]))
        except websockets.ConnectionClosed:
            pass  # the run ended and the viewer stopped
        return info, channels, received


def _run_with_clients(cmd, address_pattern):
    """Run `cmd`, the clients on the address its output names; (address, what the clients saw)."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    try:
        for line in proc.stdout:
            lines.append(line)
            found = re.search(address_pattern, line)
            if found:
                break
        assert found, "".join(lines[-30:])
        seen = asyncio.run(_clients(found.group(1)))
        lines += proc.stdout.readlines()
    finally:
        proc.wait(timeout=120)
    assert proc.returncode == 0, "".join(lines[-40:])
    return found.group(1), seen


def test_a_real_client_sees_the_bag_and_a_stalled_one_changes_nothing(tmp_path, fast_runs, foxglove_decode):
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import deserialize_message

    address, (info, channels, received) = _run_with_clients(
        launch_cmd(tmp_path, 7, "--fast", "--duration", "20", view=True), r"viewer: serving (ws://\S+)"
    )
    assert address.startswith("ws://127.0.0.1:")  # only this machine unless --view-host says otherwise
    bag = sorted(Path(tmp_path).glob("*.mcap"))[0]

    # what Foxglove is told: the ROS 2 schema text the bag holds, CDR on the wire
    assert info["op"] == "serverInfo"
    pose_channel = channels["/vrpn_mocap/leader/pose"]
    assert (pose_channel["encoding"], pose_channel["schemaEncoding"]) == ("cdr", "ros2msg")
    assert pose_channel["schemaName"] == "geometry_msgs/msg/PoseStamped"
    assert pose_channel["schema"] == message_definition("geometry_msgs/msg/PoseStamped")

    # the leader poses: the bag's own bytes, none invented (the client joined after the start,
    # so it may have missed the first ones)
    recorded = [data for _, _, data, _ in read_messages(bag, ["/vrpn_mocap/leader/pose"])]
    poses = [payload for _, payload in received["/vrpn_mocap/leader/pose"]]
    assert len(poses) > 100 and set(poses) <= set(recorded)
    assert poses == recorded[len(recorded) - len(poses) :]  # in order, to the end
    by_stamp = {}
    for data in recorded:
        msg = deserialize_message(data, PoseStamped)
        by_stamp[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = msg.pose.position

    # the scene: decoded with the schema it came with; the leader drawn where the bag has it
    SceneUpdate = _protobuf_class(channels["/dmr/scene"]["schema"], "foxglove.SceneUpdate")
    scenes = [SceneUpdate.FromString(payload) for _, payload in received["/dmr/scene"]]
    assert len(scenes) > 100
    checked = 0
    for scene in scenes:
        entities = {e.id: e for e in scene.entities}
        assert {"plan", "polar_origin"} <= set(entities)
        leader = entities.get("leader")
        if leader is None:
            continue
        stamp = (leader.timestamp.seconds, leader.timestamp.nanos)
        body = leader.cubes[0].pose.position
        if stamp in by_stamp:
            assert (body.x, body.y) == pytest.approx((by_stamp[stamp].x, by_stamp[stamp].y), abs=1e-9)
            assert {"follower", "hitch"} <= set(entities) and len(leader.cubes) == 3  # body and two wheels
            checked += 1
    assert checked > 100

    # the stalled client changed nothing: the same estimates, bit for bit, as a run without viewer
    # and clients
    def estimates(path):
        return [data for _, _, data, _ in read_messages(path, ["/dmr/velocity_estimate"])]

    assert estimates(bag) == estimates(fast_runs[0][1])
    # and the scene is in the bag, for Foxglove and RViz without the viewer
    # (decoded by Foxglove's own parsers, as every topic of the bag)
    decoded = foxglove_decode(bag)
    assert {"/dmr/markers", "/dmr/path", "/dmr/tracking_error"} <= set(decoded)
    # one scene per markers_period (0.2 s) of the leader's stamps: every other pose at 10 Hz
    assert decoded["/dmr/markers"]["count"] == (len(recorded) + 1) // 2


def test_replay_with_view_serves_the_bag_and_draws_it_anew(tmp_path, fast_runs):
    from graph_run import DOMAIN

    bag = fast_runs[1][1]
    cmd = [sys.executable, "-m", "dmr_bringup.cli", "replay", str(bag), "--view", "--view-port", "0", "--rate", "4",
           "--domain-id", str(DOMAIN + 8)]  # fmt: skip
    _, (_, channels, received) = _run_with_clients(cmd, r"live view on (ws://\S+)")
    recorded = [data for _, _, data, _ in read_messages(bag, ["/vrpn_mocap/leader/pose"])]
    poses = [payload for _, payload in received["/vrpn_mocap/leader/pose"]]
    assert len(poses) > 100 and set(poses) <= set(recorded)
    assert len(received["/dmr/scene"]) >= len(poses) - 2  # a scene per pose, drawn by the replay's viewer
    assert channels["/dmr/markers"]["schemaName"] == "visualization_msgs/msg/MarkerArray"
