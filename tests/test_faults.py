"""The safety contract (README, "Faults"), line by line, on the whole graph: faults injected
where they happen (vicon_sim, dmr_sim's plant and link, the launcher's kill), real processes,
real topics, a real pty.

One lockstep run holds the mocap and link faults, three kills and an unplug, at times apart,
against the clean lockstep run of the same scenario and seed (every period before the first
fault is byte-identical), and a second run of it against the first; another lockstep run has
its controller die from outside (a crash, no fault). One real-time run holds an unplugged
port, a killed estimator, a killed recorder and a killed bridge, all respawned.
"""

import math
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import yaml
from dmr_common.conversions import stamp_seconds
from dmr_common.topics import (
    DIAGNOSTICS,
    LEADER_POSE,
    REFERENCE,
    TRACKED_POSES,
    TRUTH_LEADER,
    VELOCITY_ESTIMATE,
    WHEEL_TORQUE,
    WHEEL_VOLTAGE,
)
from graph_run import descendant, launch, launch_cmd

from dmr_bringup.analysis import load, series
from dmr_bringup.bag import read_messages
from dmr_bringup.scenario import load_scenario

SCENARIO = "trial1_sinusoid"  # every run here, with its faults
LINK = (10.5, 14.5)  # packet loss and corruption, 30 % each
OUTLIER = 15.0  # one leader frame 0.3 m off, heading flipped
SHORT = (16.0, 0.3)  # leader occluded for ride_through: bridged
LONG = (17.5, 1.0)  # follower occluded for 1 s: stop, then resume
CONTROLLER_KILLED = 20.0  # respawned, as the bridge; the lockstep run goes on to FAULTY_END
LOCKSTEP_BRIDGE_KILLED = 22.0
LOCKSTEP_CUT = (23.5, 0.8)  # an unplug: in lockstep a cut of the link, a frame lost a period
LOCKSTEP_ESTIMATOR_KILLED = 26.0  # its respawn converges anew: the run goes on 5 s after it
FAULTY_END = 31.0
LOCKSTEP_RESPAWN = ("--respawn", "controller,xbee_bridge,estimator", "--respawn-delay", "0")  # dmr_sim holds the period whatever it takes
FAULTS = [
    {"type": "packet_loss", "at": LINK[0], "duration": LINK[1] - LINK[0], "probability": 0.3},
    {"type": "corruption", "at": LINK[0], "duration": LINK[1] - LINK[0], "probability": 0.3},
    {"type": "outlier", "at": OUTLIER, "offset": 0.3, "flip_heading": True},
    {"type": "occlusion", "at": SHORT[0], "duration": SHORT[1], "body": "leader"},
    {"type": "occlusion", "at": LONG[0], "duration": LONG[1], "body": "follower"},
    {"type": "kill", "at": CONTROLLER_KILLED, "node": "controller"},
    {"type": "kill", "at": LOCKSTEP_BRIDGE_KILLED, "node": "xbee_bridge"},
    {"type": "unplug", "at": LOCKSTEP_CUT[0], "duration": LOCKSTEP_CUT[1]},
    {"type": "kill", "at": LOCKSTEP_ESTIMATOR_KILLED, "node": "estimator"},
]


def scenario_file(tmp_path, faults, **changes):
    data = {**load_scenario(SCENARIO).to_dict(), "duration": 20.0, **changes, "faults": faults}
    path = tmp_path / "faulty.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def diagnostics(msgs, name):
    """[(stamp, {key: value}, message)] of one status name."""
    out = []
    for t, array in msgs.get(DIAGNOSTICS.name, []):
        for s in array.status:
            if s.name.startswith(name):
                out.append((t, {kv.key: kv.value for kv in s.values}, s.message))
    return out


def launch_faulty(d, domain_offset):
    """The lockstep run of FAULTS: (its launch's result, its bag)."""
    result, bags = launch(d, scenario_file(d, FAULTS, duration=FAULTY_END), "--fast", *LOCKSTEP_RESPAWN, domain_offset=domain_offset)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result, bags[0]


@pytest.fixture(scope="module")
def faulty_run(tmp_path_factory):
    return launch_faulty(tmp_path_factory.mktemp("faulty"), 40)


@pytest.fixture(scope="module")
def faulty(faulty_run):
    return faulty_run[1]


@pytest.fixture(scope="module")
def clean(fast_runs):
    """The clean lockstep run of the same scenario and seed, one process per node."""
    return fast_runs[0][1]


def voltage_steps(s):
    u = np.stack([s["u_r"], s["u_l"]])
    return s["t"][1:], np.abs(np.diff(u, axis=1)).sum(axis=0)


def ordinary_step(clean):
    """The largest command step of the clean run over the faults' part of it."""
    t, steps = voltage_steps(clean)
    return steps[(t >= 10.5) & (t < 20)].max()


def window(s, lo, hi):
    return (s["t"] >= lo - 1e-6) & (s["t"] < hi - 1e-6)


def e_rms(s, mask):
    return float(np.sqrt(np.mean((s["x"] - s["x_d"])[mask] ** 2 + (s["y"] - s["y_d"])[mask] ** 2)))


def test_before_the_first_fault_the_run_is_the_clean_run(faulty, clean):
    clean = series(clean)
    s = series(faulty)
    before = window(s, 0.0, LINK[0])
    assert before.sum() >= 100 and np.array_equal(s["u_r"][before], clean["u_r"][window(clean, 0.0, LINK[0])])


def test_packet_loss_and_corruption_cost_at_most_twice_the_clean_tracking_error(faulty, clean):
    clean, s = series(clean), series(faulty)
    during, during_clean = window(s, LINK[0], LINK[1] + 0.5), window(clean, LINK[0], LINK[1] + 0.5)
    assert e_rms(s, during) <= 2.0 * e_rms(clean, during_clean) + 0.002, (e_rms(s, during), e_rms(clean, during_clean))
    sim = diagnostics(load(faulty), "dmr_sim")[-1][1]
    assert int(sim["frames_lost"]) > 5 and int(sim["frames_corrupted"]) > 5
    assert sim["corrupted_frames_applied"] == "0"  # a corrupted frame never applies a voltage


def test_an_outlier_frame_never_reaches_the_torque(faulty, clean):
    msgs = load(faulty)
    raw = dict(msgs[LEADER_POSE.name])
    tracked = dict(msgs[TRACKED_POSES.name])
    truth = dict(msgs[TRUTH_LEADER.name])
    at = min(t for t in raw if t >= OUTLIER - 1e-6)
    off = np.hypot(raw[at].pose.position.x - truth[at].pose.pose.position.x, raw[at].pose.position.y - truth[at].pose.pose.position.y)
    used = tracked[at].poses[0].position
    assert off > 0.25 and np.hypot(used.x - truth[at].pose.pose.position.x, used.y - truth[at].pose.pose.position.y) < 0.02
    s, clean = series(faulty), series(clean)
    t, steps = voltage_steps(s)
    ordinary = ordinary_step(clean)
    near = (t >= OUTLIER) & (t < OUTLIER + 0.5)
    assert steps[near].max() <= ordinary, (steps[near], ordinary)


def test_a_short_occlusion_is_ridden_through_and_a_long_one_stops_then_resumes(faulty, clean):
    msgs = load(faulty)
    tracked = dict(msgs[TRACKED_POSES.name])
    s = series(faulty)
    short = [t for t in tracked if SHORT[0] - 1e-6 <= t < SHORT[0] + SHORT[1] - 1e-6]
    assert len(short) == 3 and all(len(tracked[t].poses) == 2 for t in short)
    u = np.abs(s["u_r"]) + np.abs(s["u_l"])
    assert np.all(u[window(s, SHORT[0], SHORT[0] + SHORT[1])] > 0)
    # the long one: tracking until ride_through (0.3 s), 0 V within one period of it, back after
    limit = LONG[0] + 0.3
    stopped = window(s, limit + 0.1, LONG[0] + LONG[1])
    assert np.all(u[window(s, LONG[0], limit)] > 0) and np.all(u[stopped] == 0)
    back = window(s, LONG[0] + LONG[1], 20.0)
    assert np.all(u[back][-5:] > 0), u[back]
    t, steps = voltage_steps(s)
    # no jump at the resume: from 0 V to the law's command at once would be a step of several volts;
    # ramped, the steps are those of ordinary tracking (within a quarter: the catch-up is tracking too)
    assert steps[(t >= LONG[0] + LONG[1]) & (t < CONTROLLER_KILLED)].max() <= 1.25 * ordinary_step(series(clean))


RECORDER_KILLED = 18.0  # 4 s before the bridge (under load a respawned recorder's readers matched some writers 2-4 s late)
BRIDGE_KILLED = 22.0
RUN_END = 34.0  # a respawned bridge drives again ~5 s after its kill here (the estimator waits for its voltage)
RESUMED_WITHIN = 7.0  # s from the estimator's kill (at 8 s) to tracking again


def run_start(msgs):
    """The wall-clock stamp of the run's t = 0 (a reference's stamp less its time from start)."""
    stamp, ref = msgs[REFERENCE.name][0]
    return stamp - stamp_seconds(ref.points[0].time_from_start)


def test_a_killed_controller_or_bridge_in_lockstep_stops_the_robot_for_its_period_and_comes_back(faulty_run):
    """A dead node's period, and only that one, runs at 0 V: dmr_sim holds it until the launcher
    has killed, runs it when the launcher says the respawned node is matched both ways, and the
    next period starts after that (before, the dead period waited out dmr_sim's 10 s
    frame_timeout, and a respawn slower than that cost a second one). The bridge, the old one or
    the respawned one, records that period's 0 V when /clock moves on without a frame of its
    own, so the estimator, which steps on the previous period's voltage, is not left waiting
    for it (after a bridge kill it was: 10 periods of frame_timeout, 100 s)."""
    result, bag = faulty_run
    assert "no command frame" not in result.stdout and "no word from the launcher" not in result.stdout, result.stdout[-3000:]
    s = series(bag)
    u = np.abs(s["u_r"]) + np.abs(s["u_l"])
    for node, killed in (("controller", CONTROLLER_KILLED), ("xbee_bridge", LOCKSTEP_BRIDGE_KILLED)):
        assert f"node {node} respawned" in result.stdout and f"dmr: {node} matched again" in result.stdout
        assert u[window(s, killed - 1.0, killed)].min() > 0, node  # driving up to the kill
        assert u[window(s, killed, killed + 0.1)].tolist() == [0.0], node  # the kill's own period
        assert (u[window(s, killed, killed + 1.0)] == 0.0).sum() == 1, node  # the respawned one drives the next
    assert np.all(u[window(s, FAULTY_END - 2.0, FAULTY_END)] > 0)  # controlling again
    error = np.hypot(s["x"] - s["x_d"], s["y"] - s["y_d"])
    assert error[window(s, FAULTY_END - 1.0, FAULTY_END)].max() < 0.05


def test_a_killed_estimator_in_lockstep_misses_its_period_alone(faulty_run):
    """The dead estimator publishes nothing for its kill's period; the respawned one steps from
    the next period on (its filter converges anew meanwhile: not tracking, so zero torque)."""
    result, bag = faulty_run
    assert "node estimator respawned" in result.stdout and "dmr: estimator matched again" in result.stdout
    stamps = np.round([t for t, _ in load(bag)[VELOCITY_ESTIMATE.name]], 1)
    periods = np.round(np.arange(LOCKSTEP_ESTIMATOR_KILLED - 1.0, FAULTY_END, 0.1), 1)
    assert sorted(set(periods) - set(stamps)) == [LOCKSTEP_ESTIMATOR_KILLED]


def test_an_unplug_in_lockstep_cuts_the_link_for_its_duration(faulty_run):
    """In lockstep an unplug loses every frame for its duration, each still answering its period
    (the robot's watchdog stops it), and the port stays: its disappearance and the bridge's
    reopen ran on the wall clock, and the period after the port came back lost its frame or not
    as they raced (a frame_timeout of 10 s when it did, and two runs that differed)."""
    result, bag = faulty_run
    assert "unplugging the robot's serial port" not in result.stdout
    sim = {round(t): values for t, values, _ in diagnostics(load(bag), "dmr_sim")}  # at 1 Hz of simulated time
    before, after = sim[math.floor(LOCKSTEP_CUT[0])], sim[math.ceil(sum(LOCKSTEP_CUT))]
    frames = round(LOCKSTEP_CUT[1] * load_scenario(SCENARIO).rate_hz)  # one a period
    assert int(after["frames_lost"]) - int(before["frames_lost"]) == frames
    assert int(after["watchdog_stops"]) - int(before["watchdog_stops"]) == 1
    assert sim[math.ceil(LOCKSTEP_CUT[0])]["unplugged"] == "True" and after["unplugged"] == "False"


def test_a_kill_in_lockstep_is_the_same_run_every_time(faulty_run, tmp_path):
    """The faulty run again: every fault, the kills and respawns and the unplug included, gives the
    same bytes on every data topic (the kill lands on its period, and the dead are dead for that
    one period, whatever the respawn took)."""
    _, again = launch_faulty(tmp_path, 42)
    for topic in (TRUTH_LEADER, VELOCITY_ESTIMATE, WHEEL_TORQUE, WHEEL_VOLTAGE):
        a, b = ([data for _, _, data, _ in read_messages(bag, [topic.name])] for bag in (faulty_run[1], again))
        assert len(a) == len(b) > 200 and a == b, topic.name


def test_a_death_in_lockstep_holds_the_run_until_the_respawn_is_back(tmp_path, wait_for):
    """A node that dies without a kill fault (SIGKILL from outside, as a crash): the launcher tells
    dmr_sim as for a kill, from the period it is in, and again when the respawned node is matched
    both ways. The period it left unanswered runs at 0 V then, not after dmr_sim's 10 s
    frame_timeout (before: "no command frame", and a second timeout when the respawn was slow)."""
    proc = subprocess.Popen(
        launch_cmd(tmp_path, 43, "--fast", "--duration", "600", *LOCKSTEP_RESPAWN),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    try:
        assert wait_for(lambda: any(line.startswith("dmr: started") for line in lines), 60), "".join(lines)[-3000:]
        time.sleep(1.0)
        os.kill(descendant(proc.pid, "dmr_controller.controller_node"), signal.SIGKILL)
        back = wait_for(lambda: any("matched again" in line for line in lines), 60)
        time.sleep(1.0)  # the respawned controller drives on
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
        reader.join(timeout=10)
    text = "".join(lines)
    assert back and proc.returncode == 0, text[-3000:]
    assert "node controller died" in text and "dmr: controller matched again" in text and "after its death" in text, text[-3000:]
    assert "no command frame" not in text and "no word from the launcher" not in text, text[-3000:]
    (bag,) = tmp_path.glob("*.mcap")
    msgs = load(bag)
    torques = sorted(round(t, 1) for t, _ in msgs[WHEEL_TORQUE.name])
    missed = sorted(set(np.round(np.arange(torques[0], torques[-1], 0.1), 1)) - set(torques))
    assert len(missed) <= 1 and len(torques) > 30, missed  # the death's period, when it had not answered it yet
    assert not missed or torques[-1] > missed[0] + 0.5, (missed, torques[-1])  # and the respawned one answers the next
    volts = {round(t, 1): m.effort for t, m in msgs[WHEEL_VOLTAGE.name]}
    assert all(tuple(volts[t]) == (0.0, 0.0) for t in missed), [volts.get(t) for t in missed]


@pytest.fixture(scope="module")
def realtime(tmp_path_factory):
    d = tmp_path_factory.mktemp("realtime_faults")
    faults = [
        {"type": "unplug", "at": 4.0, "duration": 1.5},
        {"type": "kill", "at": 8.0, "node": "estimator"},
        {"type": "kill", "at": RECORDER_KILLED, "node": "recorder"},
        {"type": "kill", "at": BRIDGE_KILLED, "node": "xbee_bridge"},
    ]
    respawn = "estimator,recorder,xbee_bridge"
    result, bags = launch(d, scenario_file(d, faults, duration=RUN_END), "--respawn", respawn, domain_offset=41)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    killed, respawned = bags  # BAG.mcap, BAG.respawn1.mcap
    recover = subprocess.run([sys.executable, "-m", "dmr_bringup.cli", "bag", "recover", str(killed)], capture_output=True, text=True)
    assert recover.returncode == 0, recover.stderr
    return result, killed.with_name(f"{killed.stem}.recovered.mcap"), respawned


def test_unplug_stops_the_robot_and_the_bridge_reconnects(realtime):
    _, bag, _ = realtime
    msgs = load(bag)
    sim = diagnostics(msgs, "dmr_sim")
    assert any(d["unplugged"] == "True" for _, d, _ in sim)
    assert int(sim[-1][1]["watchdog_stops"]) >= 1  # the robot stopped itself: no valid frame for 0.5 s
    assert int(diagnostics(msgs, "xbee_bridge")[-1][1]["reconnects"]) >= 1
    s = series(bag)
    u = np.abs(s["u_r"]) + np.abs(s["u_l"])
    assert np.all(u[window(s, 6.5, 8.0)] > 0)  # commanding again, and catching up:
    error = np.hypot(s["x"] - s["x_d"], s["y"] - s["y_d"])
    assert error[window(s, 7.5, 8.0)].mean() < error[window(s, 4.0, 7.5)].max()


def test_a_killed_estimator_stops_the_robot_and_comes_back(realtime):
    result, bag, _ = realtime
    msgs = load(bag)
    events = diagnostics(msgs, "launcher: supervisor")
    assert [m.split(" (")[0] for _, _, m in events] == ["fault: node estimator killed", "node estimator died", "node estimator respawned"]
    killed, respawned = events[0][0], events[2][0]
    volts = msgs[WHEEL_VOLTAGE.name]
    first_zero = next(t for t, m in volts if t > killed and not any(m.effort))
    assert first_zero - killed <= 0.5  # 0 V at the robot within 0.5 s
    for topic in (TRUTH_LEADER, LEADER_POSE):  # the live nodes went on, the dead one's publishers too
        stamps = [t for t, _ in msgs[topic.name] if killed - 1 < t < respawned + 1]
        assert np.max(np.diff(stamps)) < 0.3, (topic.name, np.max(np.diff(stamps)))
    # back by itself: a respawn delay (1 s), a process start, a re-convergence
    resumed = next(t for t, m in volts if t > respawned and any(m.effort))
    assert resumed - killed < RESUMED_WITHIN, resumed - killed
    s = series(bag, msgs)
    start = run_start(msgs)
    tracking = window(s, resumed - start + 1.0, RECORDER_KILLED - 0.3)
    assert tracking.sum() >= 15 and np.all(np.abs(s["u_r"][tracking]) + np.abs(s["u_l"][tracking]) > 0)
    error = np.hypot(s["x"] - s["x_d"], s["y"] - s["y_d"])  # grown while the robots stood, then caught up:
    stood = window(s, killed - start, resumed - start)
    after = error[window(s, resumed - start + 2.0, RECORDER_KILLED - 0.3)]
    # never as far behind as at the stand's worst, and below half of that by the window's end (its
    # mean, 0.433 against 0.432, failed a CI run in a loaded phase: the respawn came late and the
    # window held 0.5 s of the catch-up; once caught up the error wanders at the tracking floor)
    assert after.max() < error[stood].max() and after[-1] < 0.5 * error[stood].max(), (after, error[stood].max())


def test_a_killed_recorder_goes_on_in_a_new_file_and_the_old_one_recovers(realtime):
    result, recovered, respawned = realtime
    before, after = load(recovered), load(respawned)
    start = run_start(before)
    assert max(t for t, _ in before[TRUTH_LEADER.name]) - start > RECORDER_KILLED - 1.0  # the killed file, recovered, up to the kill
    later = [t - start for t, _ in after.get(TRUTH_LEADER.name, [])]
    assert len(later) > 50 and min(later) > RECORDER_KILLED  # and the new file from its respawn on
    assert {WHEEL_VOLTAGE.name, TRACKED_POSES.name} <= set(after)
    assert "after a recorder respawn" in result.stdout
    assert "node estimator respawned" in result.stdout


def test_a_killed_bridge_stops_the_robot_and_comes_back(realtime):
    """Its frames stop: the robot's watchdog stops it within 0.5 s; respawned, the bridge opens the
    port again and the loop drives the robot again (the respawned recorder's file)."""
    result, recovered, respawned = realtime
    msgs, first = load(respawned), load(recovered)
    start = run_start(first)
    # the launcher's own account (a respawned recorder's reader of /diagnostics can match late)
    told = [line[5:].split(" (")[0] for line in result.stdout.splitlines() if line.startswith(("dmr: fault: node xbee", "dmr: node xbee"))]
    assert told == ["fault: node xbee_bridge killed", "node xbee_bridge died", "node xbee_bridge respawned"], told
    stops_before = int(diagnostics(first, "dmr_sim")[-1][1]["watchdog_stops"])  # the unplug's, before the recorder's kill
    assert int(diagnostics(msgs, "dmr_sim")[-1][1]["watchdog_stops"]) > stops_before  # the robot stopped itself
    # the dead bridge publishes no voltage: what follows its kill is the respawned one's
    volts = [(t - start, m) for t, m in msgs[WHEEL_VOLTAGE.name] if t - start > BRIDGE_KILLED]
    driving = [t for t, m in volts if any(m.effort)]
    assert len(driving) >= 20 and driving[-1] > RUN_END - 1.0, (driving[:3], driving[-3:])
    s = series(respawned, msgs)
    error = np.hypot(s["x"] - s["x_d"], s["y"] - s["y_d"])  # grown while the robot stood, then caught up
    assert error[window(s, RUN_END - 1.0, RUN_END)].mean() < 0.5 * error[window(s, BRIDGE_KILLED, RUN_END)].max()
