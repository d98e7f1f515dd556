"""The closed loop without ROS: the claims of the paper, and where simulation disagrees."""

import json
import subprocess
import sys

import numpy as np
import pytest

from dmr_bringup.closed_loop import simulate
from dmr_bringup.scenario import (
    HARDER_ROBOT,
    LINKED_ROBOT,
    PAPER_TRIALS,
    REALISTIC_ROBOT,
    ROBOTS,
    MocapNoise,
    Offset,
    load_scenario,
    parse_scenario,
    shipped_scenarios,
)
from dmr_dynamics.model import JackknifeError


def position_error(result):
    e = result.metrics["e_rms_steady"]
    return e["x"] + e["y"]


def copy_bag(src, dst, keep=lambda topic, log_time: True):
    """A BagWriter at dst holding src's messages that `keep` keeps, left open for more."""
    from dmr_bringup.bag import BagWriter, read_messages

    out = BagWriter(dst)
    for topic, type_name, data, log_time in read_messages(src):
        out.add_topic(topic, type_name)
        if keep(topic, log_time):
            out.write(topic, data, log_time)
    return out


def run(name, **changes):
    return simulate(load_scenario(name).with_(**changes))


def test_three_trials_are_shipped():
    assert set(PAPER_TRIALS) <= set(shipped_scenarios())


@pytest.mark.parametrize("controller", ["robust", "smc"])
@pytest.mark.parametrize("name", PAPER_TRIALS)
def test_converges_on_the_nominal_model(name, controller):
    result = run(name, controller=controller, case="nominal", estimator="ideal", noise=MocapNoise(0, 0, 0, 0))
    steady = result.metrics["e_rms_steady"]
    assert steady["x"] < 0.01 and steady["y"] < 0.01, steady
    assert steady["theta"] < 0.02
    # it did start off the reference
    ex0 = abs(result.series["x"][0] - result.series["x_d"][0]) + abs(result.series["y"][0] - result.series["y_d"][0])
    assert ex0 > 0.05


@pytest.mark.parametrize("name", PAPER_TRIALS)
def test_robust_at_least_as_good_as_smc_under_the_papers_uncertainties(name):
    for case in ("unmodeled_dynamics", "parametric_uncertainty"):
        robust = run(name, controller="robust", case=case, estimator="ideal")
        smc = run(name, controller="smc", case=case, estimator="ideal")
        assert position_error(robust) <= 1.05 * position_error(smc) + 5e-4, (case, robust.metrics, smc.metrics)


@pytest.mark.parametrize("name", PAPER_TRIALS)
def test_robust_clearly_better_on_a_robot_unlike_its_model(name):
    errors = {c: position_error(run(name, controller=c, plant=REALISTIC_ROBOT)) for c in ("robust", "smc", "pid", "pd", "lyapunov")}
    assert errors["robust"] < 0.5 * errors["smc"], errors
    assert errors["robust"] < min(errors[c] for c in ("pid", "pd", "lyapunov")), errors


@pytest.mark.parametrize("name", PAPER_TRIALS)
def test_robust_beats_the_baselines_in_the_papers_setting(name):
    errors = {c: position_error(run(name, controller=c)) for c in ("robust", "pid", "pd", "lyapunov")}
    assert errors["robust"] < min(errors[c] for c in ("pid", "pd", "lyapunov")), errors


@pytest.mark.parametrize("name", ["trial1_sinusoid", "trial3_waypoints"])
def test_the_yaw_loop_keeps_its_margin_against_the_graphs_latency(name):
    """The realistic robot at 75 ms of actuation delay (its own 50 ms and the real-time graph's
    pose-to-frame latency), fed the true velocities: no yaw limit cycle. With the tune's kappa2
    (5.5) the leader's yaw rate swung +-1 rad/s at ~2 Hz here (w std 1.2-1.3 rad/s against
    0.07-0.30 at 50 ms), in the library as in the real-time graph."""
    calm = run(name, plant=LINKED_ROBOT, estimator="ideal", duration=40.0)
    w = calm.series["w1"][calm.series["t"] > 10.0]
    assert np.std(w) < 0.5, np.std(w)
    tuned = run(name, plant=LINKED_ROBOT, estimator="ideal", duration=40.0, controller_params={"kappa": (3.3, 5.5)})
    assert np.std(tuned.series["w1"][tuned.series["t"] > 10.0]) > 0.8


def test_table_ii_gains_are_unstable_at_10_hz():
    """lambda = 400 at T = 0.1 s (lambda T = 40): the sampled SMC drives the robots into jack-knife.
    At 100 Hz the same SMC tracks along the path but chatters between the voltage limits."""
    quiet = {"case": "nominal", "estimator": "ideal", "noise": MocapNoise(0, 0, 0, 0)}
    for preset in ("paper", "paper_smc"):
        with pytest.raises(JackknifeError):
            run("trial1_sinusoid", controller=preset, **quiet)
    fast = run("trial1_sinusoid", controller="paper_smc", rate_hz=100.0, **quiet)
    assert fast.metrics["e_rms_steady"]["x"] < 0.02
    assert fast.metrics["voltage_std"]["right"] > 3.0  # chattering
    # printed (38) diverges even at 100 Hz: it cancels the SMC's own action
    assert run("trial1_sinusoid", controller="paper", rate_hz=100.0, **quiet).metrics["e_rms"]["x"] > 0.5


def test_printed_coupling_never_corrects_a_lateral_offset():
    base = {
        "trajectory": {"type": "line", "speed": 0.15, "polar_origin": [-2.0, 0.0]},
        "case": "nominal",
        "estimator": "ideal",
        "duration": 40.0,
        "initial_offset": {"y": 0.03},
        "controller": "smc",
    }
    signed = simulate(parse_scenario(base))
    printed = simulate(parse_scenario({**base, "controller_params": {"coupling": "paper"}}))
    late = signed.series["t"] > 30
    assert np.abs(signed.series["y"][late]).max() < 0.003
    assert np.abs(printed.series["y"][late]).min() > 0.02


def test_deterministic_for_a_seed():
    a, b = run("trial1_sinusoid", duration=10.0), run("trial1_sinusoid", duration=10.0)
    c = run("trial1_sinusoid", duration=10.0, seed=99)
    for key in ("x", "y", "u_r", "v_meas"):
        assert np.array_equal(a.series[key], b.series[key])
    assert not np.array_equal(a.series["v_meas"], c.series["v_meas"])


def test_plant_substep_is_converged():
    coarse = simulate(load_scenario("trial2_lane_change").with_(duration=20.0))
    fine = simulate(load_scenario("trial2_lane_change").with_(duration=20.0), plant_substep=0.001)
    assert np.abs(coarse.series["x"] - fine.series["x"]).max() < 1e-4
    assert np.abs(coarse.series["y"] - fine.series["y"]).max() < 1e-4


def test_metrics_and_measurement_rmse():
    result = run("trial1_sinusoid", duration=20.0, estimator="measured", initial_offset=Offset(x=-0.3))
    m, s = result.metrics, result.series
    assert set(m["e_rms"]) == {"x", "y", "theta"} and set(m["voltage_std"]) == {"right", "left"}
    assert 0.07 < m["measurement_rmse"]["v"] < 0.13 and 0.2 < m["measurement_rmse"]["w"] < 0.4
    assert m["estimation_rmse"] == m["measurement_rmse"]  # estimator: measured uses the raw measurement
    # 30 cm behind the reference, the first command is at the limit: the controller saturates its
    # torque to what 5 V gives, so the voltage lands on 5 V without the motor map clamping it
    at_limit = (np.abs(s["u_r"]) >= 5.0 - 1e-9) | (np.abs(s["u_l"]) >= 5.0 - 1e-9)
    assert at_limit[0] and m["saturation_fraction"] == pytest.approx(at_limit.mean()) and m["saturation_fraction"] < 0.2


@pytest.mark.parametrize(
    "change,message",
    [
        ({"durationn": 3}, "durationn"),
        ({"case": "windy"}, "case"),
        ({"plant": {"frictoin": 1}}, "frictoin"),
        ({"noise": {"velocity": -1}}, "noise.velocity"),
        ({"initial_offset": {"z": 1}}, "initial_offset"),
        ({"duration": "long"}, "duration"),
        ({"estimator": "kalman"}, "estimator"),
        ({"plant": {"m1": -1}}, "m1"),
        ({"plant": "mars"}, "'plant' must be a mapping or one of idealised, realistic, harder"),
        ({"transient": -5}, "'transient' must be >= 0"),
        ({"estimator_params": {"levers": "yes"}}, "estimator_params.levers' must be true or false"),
        ({"estimator_params": {"levers": True, "bias_wlak": 1}}, "bias_wlak"),
    ],
)
def test_bad_scenarios_name_the_key(change, message):
    data = {"trajectory": {"type": "line"}, **change}
    with pytest.raises(ValueError, match=message):
        parse_scenario(data)


def test_simulate_cli_writes_json(tmp_path):
    out = tmp_path / "m.json"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "dmr_bringup.cli",
            "simulate",
            "trial2_lane_change",
            "--controller",
            "smc",
            "--seed",
            "5",
            "--json",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    data = json.loads(out.read_text())
    assert data["controller"] == "smc" and data["seed"] == 5
    for key in ("e_rms", "e_ss", "voltage_std", "saturation_fraction", "measurement_rmse", "estimation_rmse"):
        assert key in data
    assert "e_rms" in result.stdout
    bad = subprocess.run([sys.executable, "-m", "dmr_bringup.cli", "simulate", "nope"], capture_output=True, text=True)
    assert bad.returncode == 2 and "trial1_sinusoid" in bad.stderr


def test_report_metrics_equal_simulate_for_the_same_run(tmp_path):
    from dmr_bringup.analysis import write_bag
    from dmr_bringup.report import report

    result = run("trial2_lane_change", duration=15.0)
    bag = write_bag(result, tmp_path / "run.mcap")
    out = report(bag, tmp_path / "report", transient=10.0)
    ours, theirs = out["metrics"], result.metrics
    for key in ("e_rms", "e_rms_steady", "e_ss", "voltage_std", "estimation_rmse", "measurement_rmse", "estimate_consistency"):
        for k, v in theirs[key].items():
            assert ours[key][k] == pytest.approx(v, rel=1e-9, abs=1e-12), (key, k)
    assert ours["saturation_fraction"] == pytest.approx(theirs["saturation_fraction"])
    assert len(out["figures"]) == 6
    coverage = theirs["estimate_consistency"]["coverage_95"]
    assert f"ellipse holds the truth {100 * coverage:.1f} % of the time" in (tmp_path / "report" / "report.md").read_text()


def test_simulate_bag_decodes_in_foxglove(tmp_path, foxglove_decode):
    from dmr_bringup.analysis import write_bag

    bag = write_bag(run("trial1_sinusoid", duration=3.0), tmp_path / "run.mcap")
    topics = foxglove_decode(bag)
    assert {"/dmr/velocity_estimate", "/dmr/ground_truth/leader", "/dmr/reference"} <= set(topics)


def _strict_json(path):
    """The file as a JSON reader other than Python's takes it: NaN and Infinity are not JSON."""
    return json.loads(path.read_text(), parse_constant=lambda word: pytest.fail(f"{path.name}: {word} is not JSON"))


def test_simulate_shorter_than_the_transient_prints_no_nan(capsys, tmp_path):
    from dmr_bringup.analysis import write_bag
    from dmr_bringup.cli import main
    from dmr_bringup.report import report

    assert main(["simulate", "trial1_sinusoid", "--duration", "5", "--json", str(tmp_path / "short.json")]) == 0
    out = capsys.readouterr().out
    assert "no steady-state figures" in out and "nan" not in out.lower() and "e_rms steady" not in out
    assert _strict_json(tmp_path / "short.json")["e_rms_steady"] == {"x": None, "y": None, "theta": None}
    # the same run's bag, reported: the same wording, and metrics.json is JSON
    report(write_bag(run("trial1_sinusoid", duration=5.0), tmp_path / "short.mcap"), tmp_path / "report", transient=10.0)
    text = (tmp_path / "report" / "report.md").read_text()
    assert "No steady-state figures" in text and "nan" not in text.lower() and "after the transient |" not in text, text
    assert _strict_json(tmp_path / "report" / "metrics.json")["e_rms"]["x"] > 0
    assert main(["simulate", "trial1_sinusoid", "--duration", "12"]) == 0
    out = capsys.readouterr().out
    assert "e_rms steady" in out and "95 % ellipse" in out and "nan" not in out.lower()


def test_a_run_shorter_than_one_period_is_refused_by_name():
    """Under one control period the library loop had no period to run, and failed on an empty
    array ('zero-size array to reduction operation'); now both the loop and the graph's
    parameters (the one RunSetup) refuse it naming the key."""
    from dmr_bringup.run_config import node_parameters

    short = load_scenario("trial1_sinusoid").with_(duration=0.04)
    with pytest.raises(ValueError, match=r"'duration' \(0.04 s\) is shorter than one control period \(0.1 s"):
        simulate(short)
    with pytest.raises(ValueError, match="shorter than one control period"):
        node_parameters(short, True, "/dev/null", None, None, None, None)
    assert len(simulate(short.with_(duration=0.1)).series["t"]) == 1


def test_after_a_long_stop_the_robots_catch_up_without_saturating():
    """Leader occluded 5 s: 0 V, the reference runs 0.7 m ahead; resumed, the law is shown the
    reference at most catch_up from the leader (base.ResumeRamp). On the whole error it saturated
    both wheels and swung the heading 0.7 rad past the reference."""
    s = run("trial1_sinusoid", duration=24.0, faults=[{"type": "occlusion", "at": 8.0, "duration": 5.0, "body": "leader"}]).series
    error = np.hypot(s["x"] - s["x_d"], s["y"] - s["y_d"])
    after = s["t"] >= 13.0
    assert error[after].max() > 0.6  # it did fall far behind
    assert np.all(np.abs(np.stack([s["u_r"], s["u_l"]])[:, after]) < 4.5)
    assert np.abs(np.remainder(s["th1"] - s["th1_d"] + np.pi, 2 * np.pi) - np.pi)[after].max() < 0.4
    assert error[s["t"] >= 19.0].max() < 0.07  # and caught up


def test_the_plans_end_held_after_it_is_no_tracking_error(tmp_path):
    """A real-time run stops a few periods after the plan is over; the planner holds the plan's
    end sample meanwhile and the robot drives on past it (18-40 mm in a 15 s firmware run, a
    third of its steady e_rms). Those periods are not tracking: the bag's metrics stop at the
    plan's end, as the library's do."""
    from dmr_common.topics import TOPICS
    from rclpy.serialization import deserialize_message, serialize_message

    from dmr_bringup.analysis import bag_metrics, write_bag
    from dmr_bringup.bag import read_messages

    bag = write_bag(run("trial2_lane_change", duration=12.0), tmp_path / "run.mcap")
    held = copy_bag(bag, tmp_path / "held.mcap")
    last = {topic: (data, log_time) for topic, _, data, log_time in read_messages(bag)}
    for k in range(1, 5):  # four periods more: the end sample again, the robot 15 mm further on each
        for topic, (data, log_time) in last.items():
            msg = deserialize_message(data, TOPICS[topic].msg_class)
            ns = log_time + k * 100_000_000
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            if hasattr(msg, "pose") and hasattr(msg.pose, "pose"):
                msg.pose.pose.position.x += 0.015 * k
            held.write(topic, serialize_message(msg), ns)
    held.close()
    assert bag_metrics(tmp_path / "held.mcap", transient=5.0) == bag_metrics(bag, transient=5.0)


def test_hardware_runs_the_filter_with_the_model_mismatch_levers():
    """`./dmr launch hardware` gives the estimator MODEL_MISMATCH_LEVERS (a real robot is never its
    model: the paper's filter is overconfident on robots unlike it); a simulation keeps the paper's
    Algorithm 1; a scenario's own estimator_params win over the levers."""
    from dmr_bringup.run_config import Hardware, node_parameters
    from dmr_estimator.particle_filter import MODEL_MISMATCH_LEVERS, PFConfig

    def pf(scenario, hardware):
        params = node_parameters(scenario, False, "/dev/null", None, Hardware("/dev/ttyUSB0") if hardware else None, None, None)
        return {k.removeprefix("pf."): v for k, v in params["estimator"].items() if k.startswith("pf.")}

    scenario = load_scenario("trial2_lane_change")
    on_robot, in_sim = pf(scenario, True), pf(scenario, False)
    assert all(on_robot[k] == v for k, v in MODEL_MISMATCH_LEVERS.items())
    assert all(in_sim[k] == getattr(PFConfig(), k) for k in MODEL_MISMATCH_LEVERS)
    assert in_sim["sigma_position"] == on_robot["sigma_position"]  # the noise model is the scenario's either way
    own = pf(scenario.with_(estimator_params={"bias_walk": 0.0005}), True)
    assert own["bias_walk"] == 0.0005 and own["carry_pose"] is True
    # the scenario's own say: `levers: true` in a simulation, `levers: false` on the robot
    asked = parse_scenario({**scenario.to_dict(), "estimator_params": {"levers": True, "bias_walk": 0.0005}})
    assert pf(asked, False) == {**pf(scenario, True), "bias_walk": 0.0005}
    refused = parse_scenario({**scenario.to_dict(), "estimator_params": {"levers": False}})
    assert pf(refused, True) == in_sim


def test_a_scenario_reads_back_its_own_mapping():
    """Scenario.to_dict() is what parse_scenario reads (a worker's input, a sweep's base): with
    faults too, which it gives as a tuple (refused as not a list)."""
    data = {**load_scenario("trial1_sinusoid").to_dict(), "faults": [{"type": "stall", "at": 20.0, "duration": 1.0}]}
    scenario = parse_scenario(data)
    assert isinstance(scenario.to_dict()["faults"], tuple) and parse_scenario(scenario.to_dict()) == scenario


def test_a_scenario_names_its_robot():
    """`plant: harder` is the robot the estimator's benchmark calls so: its parameters and its
    effects both (a sweep's `plant.*` keys then change that robot)."""
    base = load_scenario("trial1_sinusoid").to_dict()
    for name, plant in ROBOTS.items():
        assert parse_scenario({**base, "plant": name}).plant == plant
    harder = parse_scenario({**base, "plant": "harder"})
    true, nominal = harder.params()
    assert true.m2 == HARDER_ROBOT["m2"] != nominal.m2
    assert harder.effects().tau_d == HARDER_ROBOT["tau_d"] > 0


def test_a_bag_that_misses_one_estimate_still_has_the_estimates_metrics(tmp_path):
    """A graph's bag may lack an estimate for a period: the first, when the planner's first
    reference came before the filter's first estimate (in two of thirteen real-time bags of session
    16). The estimate's metrics then cover the periods that have one, instead of the estimate
    being left out of the report altogether (as it is for a bag without truth, from hardware)."""
    from dmr_common import topics as T

    from dmr_bringup.analysis import bag_metrics, write_bag
    from dmr_bringup.bag import read_messages

    bag = write_bag(run("trial1_sinusoid", duration=14.0), tmp_path / "run.mcap")
    first = min(t for topic, _, _, t in read_messages(bag) if topic == T.VELOCITY_ESTIMATE.name)
    copy_bag(bag, tmp_path / "holed.mcap", keep=lambda topic, log_time: (topic, log_time) != (T.VELOCITY_ESTIMATE.name, first)).close()
    full, holed = bag_metrics(bag), bag_metrics(tmp_path / "holed.mcap")

    def estimates(path):
        return sum(topic == T.VELOCITY_ESTIMATE.name for topic, *_ in read_messages(path))

    assert estimates(tmp_path / "holed.mcap") == estimates(bag) - 1
    assert "estimation_rmse" in holed and "estimate_consistency" in holed, holed
    assert holed["estimation_rmse"] == full["estimation_rmse"]  # the first period is in the transient
    assert holed["estimate_consistency"] == full["estimate_consistency"]
