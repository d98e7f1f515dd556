"""The whole graph: real node processes, real topics over Fast DDS, a real pty, MCAP on disk."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from dmr_common.topics import (
    LEADER_POSE,
    REFERENCE,
    TOPICS,
    TRACKED_POSES,
    TRUTH_LEADER,
    VELOCITY_ESTIMATE,
    WHEEL_TORQUE,
    WHEEL_VOLTAGE,
)
from graph_run import DOMAIN, descendant, launch, launch_cmd, thread_policies

from dmr_bringup.analysis import bag_metrics, load, send_times, series
from dmr_bringup.bag import read_messages
from dmr_bringup.closed_loop import simulate
from dmr_bringup.graph import nodes_for, outputs
from dmr_bringup.recorder import PERIODIC_TOPICS
from dmr_bringup.scenario import load_scenario

GRAPH_PROCESSES = 1 + len(nodes_for(False, record=True, view=False))  # a launch_cmd run's launcher and node processes


def kill_mid_run(tmp_path, domain_offset, module, after):
    """Start a 30 s launch, SIGKILL the node running `module` `after` seconds in; (exit code, output, bag)."""
    proc = subprocess.Popen(
        launch_cmd(tmp_path, domain_offset, "--duration", "30"), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    out = []
    for line in proc.stdout:
        out.append(line)
        if line.startswith("dmr: started"):
            break
    assert out and out[-1].startswith("dmr: started"), "".join(out)[-3000:]
    time.sleep(after)
    assert proc.poll() is None, "".join(out) + proc.stdout.read()[-3000:]
    policies = thread_policies(proc.pid)
    assert len(policies) == GRAPH_PROCESSES and set().union(*policies.values()) == {os.SCHED_OTHER}, policies  # real time: no SCHED_BATCH
    os.kill(descendant(proc.pid, module), signal.SIGKILL)
    rest, _ = proc.communicate(timeout=120)
    return proc.returncode, "".join(out) + rest, sorted(Path(tmp_path).glob("*.mcap"))[0]


def test_fast_graph_closes_the_loop_like_the_library(fast_runs):
    result, bag = fast_runs[0]
    graph = bag_metrics(bag, transient=10.0)["e_rms"]
    library = simulate(load_scenario("trial1_sinusoid").with_(duration=20.0)).metrics["e_rms"]
    for k in ("x", "y", "theta"):
        assert graph[k] <= 1.3 * library[k] + 0.005, (graph, library)
    assert graph["x"] < 0.05 and graph["y"] < 0.05
    assert "e_rms x" in result.stdout and str(bag) in result.stdout


def test_bag_holds_every_topic_with_plausible_counts(fast_runs):
    _, bag = fast_runs[0]
    counts = {}
    for topic, type_name, _, _ in read_messages(bag):
        assert type_name == TOPICS[topic].type
        counts[topic] = counts.get(topic, 0) + 1
    from dmr_bringup.graph import outputs

    for topic in set(PERIODIC_TOPICS) - set(outputs("viewer")):  # these runs have no viewer (tests/test_viewer.py's has)
        assert 190 <= counts.get(topic, 0) <= 215, (topic, counts)  # 20 s at 10 Hz
    assert not set(outputs("viewer")) & set(counts)
    assert counts["/dmr/trajectory"] == 1 and counts["/diagnostics"] >= 5
    assert not list(bag.parent.glob(".run_*"))  # a clean run leaves only its bag


def test_fast_mode_is_deterministic_in_one_process_or_many(fast_runs):
    """The second run composed every node in one process: the same bytes on every data topic, as
    a node keeps its name, parameters and topics there (and lockstep repeats)."""
    (_, one_each), (composed, in_one) = fast_runs
    assert "[composed] " in composed.stdout and "[controller] " not in composed.stdout
    for topic in (TRUTH_LEADER, VELOCITY_ESTIMATE, WHEEL_TORQUE, WHEEL_VOLTAGE):
        a, b = ([data for _, _, data, _ in read_messages(bag, [topic.name])] for bag in (one_each, in_one))
        assert len(a) > 150 and a == b, topic.name


def test_lockstep_is_the_same_run_while_both_cores_are_busy(fast_runs, tmp_path):
    """Two processes keep both cores busy (a busy loop each, at the graph's own priority) while
    a 5 s lockstep run of the same scenario and seed starts and runs: its every period, period 0
    first, is the 20 s run's to the byte (fast_runs, without them), on every data topic. The plan
    of a shorter run is the same over its time (the follower's heading integrates on the same
    0.01 s grid, and its spline is local)."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        result, bags = launch(tmp_path, "--fast", "--duration", "5", domain_offset=9)
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    for topic in (TRUTH_LEADER, VELOCITY_ESTIMATE, WHEEL_TORQUE, WHEEL_VOLTAGE, REFERENCE):
        loaded = [data for _, _, data, _ in read_messages(bags[0], [topic.name])]
        quiet = [data for _, _, data, _ in read_messages(fast_runs[0][1], [topic.name])]
        assert len(loaded) == 51 and loaded == quiet[:51], topic.name  # periods 0..50, none lost, none different


def test_ctrl_c_in_lockstep_stops_a_graph_that_ran_under_sched_batch_with_every_period_in_the_bag(tmp_path):
    """--fast: the launcher and every thread of its nodes under SCHED_BATCH (launcher.lockstep_policy).
    Ctrl-C to the launcher mid-run: it stops its nodes (SIGINT each), exits 0, and the bag holds
    every period up to the last, on every step of the loop (a KeyboardInterrupt inside the
    recorder's poll had dropped the batch it was writing)."""
    proc = subprocess.Popen(
        launch_cmd(tmp_path, 11, "--fast", "--duration", "600"), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    out = []
    for line in proc.stdout:
        out.append(line)
        if line.startswith("dmr: started"):
            break
    time.sleep(1.0)
    policies = thread_policies(proc.pid)
    launcher = os.sched_getscheduler(proc.pid)  # its main thread: the threads numpy started at import keep theirs
    proc.send_signal(signal.SIGINT)
    rest, _ = proc.communicate(timeout=60)
    text = "".join(out) + rest
    assert proc.returncode == 0 and "dmr: interrupted" in text and "Exception" not in text, text[-3000:]
    nodes = [threads for pid, threads in policies.items() if pid != proc.pid]
    assert launcher == os.SCHED_BATCH and len(nodes) == GRAPH_PROCESSES - 1 and set().union(*nodes) == {os.SCHED_BATCH}, policies
    (bag,) = tmp_path.glob("*.mcap")
    loop = [t.name for t in (VELOCITY_ESTIMATE, WHEEL_TORQUE, WHEEL_VOLTAGE)]  # each answers the one before
    periods = {t: sorted(stamps) for t, stamps in send_times(bag, loop).items()}
    assert len(periods[loop[0]]) > 20, periods
    for k, topic in enumerate(loop):  # period 0 on, none missing; the stop may have cut the last one short
        stamps = periods[topic]
        assert stamps == [j * 100_000_000 for j in range(len(stamps))], (topic, stamps[-5:])
        assert k == 0 or len(stamps) >= len(periods[loop[k - 1]]) - 1, (topic, {t: len(v) for t, v in periods.items()})
    # (the truth may run ahead: dmr_sim steps on while the bridge, stopped first, is gone)


def test_lockstep_has_one_voltage_and_one_reference_per_period(fast_runs):
    """The estimator steps on the voltage stamped with each period: one each (the bridge's opening
    frame, published with the clock before /clock, read as a second period 0 and made a replay of
    the estimates differ from the first step on, when a reader had matched that early). Likewise
    the planner's reference: it answered dmr_sim's /clock(0) at start-up and again at period 0,
    once discovery was fast enough to match before it (a faulty run's bag then had two)."""
    for _, bag in fast_runs:
        msgs = load(bag)
        for topic in (WHEEL_VOLTAGE.name, REFERENCE.name):
            stamps = [round(t, 3) for t, _ in msgs[topic]]
            assert len(stamps) > 150 and len(stamps) == len(set(stamps)), (topic, sorted(t for t in set(stamps) if stamps.count(t) > 1))


def test_lockstep_logs_each_answer_to_a_clock_at_that_clock(fast_runs):
    """The recorder logs a message at the newest /clock sent before it (in batches, ordered by
    the publishers' send times): what answers a period's /clock, from the truth to the torque,
    is logged at that period, never at the one before (as a reference that overtook the /clock
    at the recorder once was)."""
    from rclpy.serialization import deserialize_message

    answers = (TRUTH_LEADER, LEADER_POSE, REFERENCE, TRACKED_POSES, VELOCITY_ESTIMATE, WHEEL_TORQUE)
    for _, bag in fast_runs:
        for topic in answers:
            offsets = set()
            for _, _, data, log_time in read_messages(bag, [topic.name]):
                stamp = deserialize_message(data, topic.msg_class).header.stamp
                offsets.add(log_time - (stamp.sec * 1_000_000_000 + stamp.nanosec))
            assert offsets == {0}, (topic.name, sorted(offsets)[:5])


def test_bag_publish_time_is_when_each_node_sent_it(fast_runs):
    """As rosbag2 writes them: log time is the recorder's clock at reception (simulated time in
    lockstep), publish time the publisher's send on the host clock (the middleware's source
    timestamp; before, it repeated the log time). So each period's sends follow the loop, process
    to process: the truth, the mocap pose, the estimate, the torque, the voltage of the frame."""
    loop = [t.name for t in (TRUTH_LEADER, LEADER_POSE, VELOCITY_ESTIMATE, WHEEL_TORQUE, WHEEL_VOLTAGE)]
    for _, bag in fast_runs:
        started = bag.stat().st_mtime_ns - 600 * 10**9  # the run ended at the bag's last write, minutes after its start at most
        for topic, _, _, log_time, publish_time in read_messages(bag, loop, publish_time=True):
            assert log_time < 100 * 10**9 < started < publish_time <= bag.stat().st_mtime_ns, (topic, log_time, publish_time)
        sent = send_times(bag, loop)
        periods = sorted(set.intersection(*(set(times) for times in sent.values())))
        assert len(periods) > 150
        for period in periods:
            times = [sent[topic][period] for topic in loop]
            assert times == sorted(times) and len(set(times)) == len(times), (period, times)


def test_bag_opens_with_independent_readers(fast_runs):
    _, bag = fast_runs[0]
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(bag, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        n = 0
        for schema, channel, _, decoded in reader.iter_decoded_messages():
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            assert "offered_qos_profiles" in channel.metadata
            if channel.topic == "/dmr/wheel_torque_cmd":
                assert list(decoded.name) == ["right_wheel", "left_wheel"]
            n += 1
    from rosbags.highlevel import AnyReader

    with AnyReader([Path(bag)]) as reader:
        m = 0
        for connection, _, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            assert connection.msgtype == TOPICS[connection.topic].type
            if connection.topic == "/vrpn_mocap/leader/pose":
                assert msg.header.frame_id == "world"
            m += 1
    assert n == m > 2000


def test_graph_bag_decodes_in_foxglove(fast_runs, foxglove_decode):
    _, bag = fast_runs[0]
    topics = foxglove_decode(bag)
    from dmr_bringup.graph import outputs

    # every topic of the graph, /dmr/start included (the viewer's: tests/test_viewer.py's bag)
    assert set(topics) == set(TOPICS) - set(outputs("viewer"))


def test_real_time_mode_runs_at_10_hz_on_the_link(tmp_path):
    result, bags = launch(tmp_path, "trial2_lane_change", "--duration", "6", domain_offset=2)  # the scenario as a positional
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "dmr: started trial2_lane_change" in result.stdout and "trial2_lane_change" in bags[0].name
    # the controller stops with the bridge: stopped after it, it read the bridge's stop as a link down
    assert "no wheel voltage from the bridge" not in result.stdout, result.stdout[-3000:]
    messages = load(bags[0])
    planned, started = messages["/dmr/trajectory"][0][0], messages["/dmr/reference"][0][0]
    assert 0 < started - planned < 30.0  # stamped when planned (before the reference starts), on the run's clock
    # the planner's first sample goes out at /dmr/start, the plan's t = 0 (it waited for its
    # timer's next tick, after its first log line: the poses before that got no torque)
    first = messages["/dmr/reference"][0][1].points[0].time_from_start
    assert first.sec == first.nanosec == 0, first
    last = {}  # stamps of the last 4 s per topic
    for topic in ("/vrpn_mocap/leader/pose", "/dmr/velocity_estimate", "/dmr/wheel_voltage_cmd"):
        times = np.array([t for t, _ in messages[topic]])
        last[topic] = times[times > times[-1] - 4.0]
    rates = {topic: (len(times) - 1) / (times[-1] - times[0]) for topic, times in last.items()}
    assert all(9.5 <= r <= 10.5 for r in rates.values()), rates  # not 5 (the estimator on every other pose)
    # the mocap's frames on a 10 Hz schedule: timing each period from the frame it took made every
    # interval a period or more (about half 0.11 s: 9.2 Hz). On the schedule a late frame's long
    # interval is followed by a short one, so the median stays at the period however loaded the
    # host (counting intervals over 0.105 s failed a CI run in a loaded phase: 21 % of them)
    intervals = np.diff(last["/vrpn_mocap/leader/pose"])
    assert np.median(intervals) < 0.103, intervals


def test_a_composed_real_time_run_starts_on_the_wall_clock_of_its_start(tmp_path):
    """Every node in one process, whose executor spins only after every constructor (the
    estimator's loads numba's kernel, ~1.5 s): with the plant's clock anchored at dmr_sim's
    construction, 12 of 15 such runs of trial 1 folded the robots in their first second (exit 3);
    it counts from /dmr/start now."""
    cmd = launch_cmd(tmp_path, 7, "trial1_sinusoid", "--duration", "8", "--compose", view=True)  # the viewer's start too
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    assert result.returncode == 0 and "[composed] " in result.stdout, result.stdout[-3000:] + result.stderr[-3000:]
    s = series(sorted(tmp_path.glob("*.mcap"))[0])
    assert np.abs(s["w1"]).max() < 2.0, np.abs(s["w1"]).max()  # no spin at the start (the folds reached 3.5-5 rad/s)


def test_killing_the_estimator_stops_the_robot_and_fails_the_launch(tmp_path):
    code, text, bag = kill_mid_run(tmp_path, 3, "dmr_estimator.estimator_node", after=4.0)
    assert code != 0 and "node estimator died" in text, text[-3000:]
    (kept,) = tmp_path.glob(".run_*")  # a failed run keeps its parameter files, and says where
    assert f"kept in {kept}" in text and (kept / "estimator.yaml").exists()
    volts = load(bag)["/dmr/wheel_voltage_cmd"]  # the bag is readable to the end
    assert volts[-1][1].effort[0] == 0.0 and volts[-1][1].effort[1] == 0.0  # the bridge sent 0 V
    assert any(abs(m.effort[0]) > 0.1 for _, m in volts)  # it had been driving


def test_sigkill_of_the_recorder_leaves_a_recoverable_bag(tmp_path, foxglove_decode):
    code, _, bag = kill_mid_run(tmp_path, 4, "dmr_bringup.recorder", after=6.0)
    assert code != 0
    with pytest.raises(ValueError, match="bag recover"):
        list(read_messages(bag))
    result = subprocess.run(
        [sys.executable, "-m", "dmr_bringup.cli", "bag", "recover", str(bag)], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0, result.stderr
    recovered = bag.with_name(bag.stem + ".recovered.mcap")
    poses = [t for topic, _, _, t in read_messages(recovered) if topic == "/vrpn_mocap/leader/pose"]
    assert len(poses) >= 40  # ~6 s at 10 Hz, less what the last flush held back
    assert foxglove_decode(recovered)["/vrpn_mocap/leader/pose"]["count"] == len(poses)


def test_a_positional_scenario_is_never_ignored(tmp_path):
    result, bags = launch(tmp_path, "no_such_scenario", "--duration", "2", domain_offset=5, timeout=60)
    assert result.returncode == 2 and "no_such_scenario" in result.stderr and not bags
    result, bags = launch(tmp_path, "trial2_lane_change", "--scenario", "trial1_sinusoid", domain_offset=5, timeout=60)
    assert result.returncode == 2 and "two scenarios" in result.stderr and not bags


def test_another_modes_options_are_refused_by_name(tmp_path):
    """--nodes, --set and --rate are launch replay's, --port hardware's, --fast and --respawn a
    simulation's: a run given another mode's stops at once, naming them (it had run, ignoring
    them: hardware --fast ran on the wall clock)."""
    result, bags = launch(
        tmp_path, "--fast", "--set", "dmr_sim.frame_timeout:=1.0", "--rate", "2", "--port", "/dev/null", domain_offset=5, timeout=60
    )
    assert result.returncode == 2 and "--set, --rate, --port: not for sim" in result.stderr and not bags, result.stderr
    cmd = [sys.executable, "-m", "dmr_bringup.cli", "launch", "hardware", "--port", "/dev/null", "--fast", "--record", str(tmp_path)]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "--fast: not for hardware" in result.stderr and not list(tmp_path.glob("*.mcap")), result.stderr
    replay = ["launch", "replay", str(tmp_path / "run.mcap"), "--nodes", "estimator", "--fast", "--respawn", "estimator"]  # refused unread
    cmd = [sys.executable, "-m", "dmr_bringup.cli", *replay]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "--fast, --respawn: not for replay" in result.stderr, result.stderr


def test_an_unknown_lockstep_policy_is_refused_by_name(tmp_path, monkeypatch):
    monkeypatch.setenv("DMR_FAST_SCHED", "idle")
    result, bags = launch(tmp_path, "--fast", domain_offset=5, timeout=60)
    assert result.returncode == 2 and "DMR_FAST_SCHED='idle': one of batch, normal" in result.stderr and not bags


def test_compose_refuses_a_node_that_must_die_alone(tmp_path):
    """A composed node dies with its process: --compose and a respawn or kill of the same node is a
    start-up error, before any node runs; so is a node the run does not have."""
    result, bags = launch(tmp_path, "--compose", "--respawn", "estimator", domain_offset=5, timeout=60)
    assert result.returncode == 2 and "--compose: estimator is killed by a fault or respawned" in result.stderr and not bags
    result, bags = launch(tmp_path, "--compose", "controller,viewer", domain_offset=5, timeout=60)  # launch() runs without a viewer
    assert result.returncode == 2 and "--compose: viewer not in this run" in result.stderr and not bags


def test_lockstep_refuses_to_kill_or_respawn_its_clock(tmp_path):
    """dmr_sim is the lockstep's clock and plant: a kill fault of it, or its respawn, in --fast
    is a start-up error before any node runs (started again, it would start the run at t = 0)."""
    faulty = tmp_path / "kill_sim.yaml"
    faulty.write_text(
        json.dumps({**load_scenario("trial1_sinusoid").to_dict(), "faults": [{"type": "kill", "at": 2.0, "node": "dmr_sim"}]})
    )
    for args in (("--scenario", str(faulty)), ("--respawn", "dmr_sim")):
        result, bags = launch(tmp_path, "--fast", *args, domain_offset=5, timeout=60)
        assert result.returncode == 2 and "--fast: dmr_sim is killed by a fault or respawned" in result.stderr, result.stderr
        assert not bags and "[dmr_sim]" not in result.stdout


def test_running_graph_matches_its_description(tmp_path, ros, wait_for):
    """Every node's actual publishers and subscriptions (the DMR topics; /clock aside: every
    sim-time node subscribes it) are those dmr_bringup.graph says."""
    from dmr_common.topics import CLOCK

    from dmr_bringup.graph import NODES

    cmd = [sys.executable, "-m", "dmr_bringup.cli", "launch", "sim", "--duration", "20", "--record", str(tmp_path),
           "--domain-id", os.environ["ROS_DOMAIN_ID"], "--view-port", "0"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        for line in proc.stdout:
            if line.startswith("dmr: started"):
                break
        ours = set(TOPICS) - {CLOCK.name}

        def actual(query, name):
            # the viewer takes its periodic inputs on a node of its own, `viewer_inputs` (viewer_node)
            names = [name, *(helper for helper in ros.get_node_names() if helper == f"{name}_inputs")]
            return {t for node in names for t, _ in query(node, "/")} & ours

        def matches():
            try:
                return all(
                    actual(ros.get_publisher_names_and_types_by_node, n.name) == {t.name for t in n.publishes} & ours
                    and actual(ros.get_subscriber_names_and_types_by_node, n.name) == {t.name for t in n.subscribes} & ours
                    for n in NODES
                )
            except Exception:  # a node not discovered yet
                return False

        assert wait_for(matches, 15, spin=ros), {
            n.name: (
                sorted(actual(ros.get_publisher_names_and_types_by_node, n.name)),
                sorted(actual(ros.get_subscriber_names_and_types_by_node, n.name)),
            )
            for n in NODES
        }
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=60)


def test_bad_scenario_stops_before_any_node(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(json.dumps({"trajectory": {"type": "lemniscate", "polar_origin": [-3, 0]}, "duration": 60}))
    result, bags = launch(tmp_path, "--scenario", str(bad), domain_offset=5, timeout=60)
    assert result.returncode == 2 and "Assumption 2" in result.stderr
    assert not bags


def test_report_of_a_bag_and_of_one_without_ground_truth(fast_runs, tmp_path):
    from dmr_bringup.bag import BagWriter
    from dmr_bringup.report import report

    _, bag = fast_runs[0]
    full = report(bag, tmp_path / "full")
    assert len(full["figures"]) == 6
    for name in full["figures"]:
        assert (tmp_path / "full" / name).stat().st_size > 10_000
    assert full["metrics"] == bag_metrics(bag)  # all topics decoded, and only analysis.METRIC_TOPICS
    assert "estimation_rmse" in full["metrics"]
    assert full["metrics"]["link"]["frames_sent"] > 150 and full["metrics"]["link"]["parse_errors"] == 0
    # as a hardware run records it: no ground truth
    stripped = tmp_path / "hardware.mcap"
    writer = BagWriter(stripped)
    for topic, type_name, data, log_time in read_messages(bag):
        if not topic.startswith("/dmr/ground_truth"):
            writer.add_topic(topic, type_name)
            writer.write(topic, data, log_time)
    writer.close()
    bare = report(stripped, tmp_path / "bare")
    assert bare["metrics"]["e_rms"]["x"] > 0 and bare["metrics"]["voltage_std"]["right"] > 0
    assert "estimation_rmse" not in bare["metrics"] and "voltages.png" in bare["figures"]
    assert (tmp_path / "bare" / "report.md").read_text().count("![") == len(bare["figures"])


def test_replay_into_a_fresh_estimator_reproduces_the_estimates(fast_runs, foxglove_decode):
    _, bag = fast_runs[0]
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "dmr_bringup.cli",
            "launch",
            "replay",
            str(bag),
            "--nodes",
            "estimator",
            "--rate",
            "4",
            "--domain-id",
            str(DOMAIN + 6),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    new = sorted(bag.parent.glob("*.replay_estimator_*.mcap"))[-1]

    def estimates(path):
        return {
            round(t, 3): (m.twist.twist.linear.x, m.twist.twist.angular.z, tuple(m.twist.covariance))
            for t, m in load(path)["/dmr/velocity_estimate"]
        }

    old, again = estimates(bag), estimates(new)
    common = set(old) & set(again)
    assert len(old) > 150 and len(common) >= len(old) - 1  # every period again (the last may be cut off)
    differ = sorted(k for k in common if again[k] != old[k])
    # bit for bit, same seed, same inputs; on failure: where it starts, and what the replay said
    assert not differ, (len(differ), differ[:3], result.stdout[-1500:], result.stderr[-1500:])
    assert {t for t, *_ in read_messages(new)} == set(outputs("estimator"))  # its outputs, and nothing else
    assert set(foxglove_decode(new)) == set(outputs("estimator"))
    assert not list(bag.parent.glob(".replay_*"))


def test_launch_replay_needs_a_dmr_bag(tmp_path, fast_runs):
    from dmr_bringup.bag import BagWriter

    plain = tmp_path / "plain.mcap"
    BagWriter(plain).close()
    _, bag = fast_runs[0]
    for path, nodes, message in ((plain, "estimator", "no run configuration"), (bag, "planner", "--nodes takes")):
        cmd = [sys.executable, "-m", "dmr_bringup.cli", "launch", "replay", str(path), "--nodes", nodes]
        result = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        assert result.returncode == 2 and message in result.stderr, result.stderr
