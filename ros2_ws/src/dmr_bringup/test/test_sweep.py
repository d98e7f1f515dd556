"""`./dmr sweep`: validation before anything runs, identical rows serially and on Dask (a
LocalCluster, and a real scheduler with worker processes, one killed halfway), --resume."""

import json
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from dmr_bringup.closed_loop import simulate
from dmr_bringup.cluster import dask_client
from dmr_bringup.scenario import parse_scenario
from dmr_bringup.sweep import _latin_hypercube, execute, plan

SPEC = {
    "scenario": "trial2_lane_change",
    "controllers": ["robust", "smc"],
    "seeds": 2,
    "duration": 12.0,
    "grid": {"plant.coulomb_friction": [0.0, 0.006], "plant.actuation_delay": [0.0, 0.05]},
}


def same(rows_a, rows_b):
    strip = (
        [{k: v for k, v in r.items() if k != "wall_time"} for r in rows_a],
        [{k: v for k, v in r.items() if k != "wall_time"} for r in rows_b],
    )
    return strip[0] == strip[1]


@pytest.fixture(scope="module")
def serial_rows(tmp_path_factory):
    return execute(plan(SPEC), tmp_path_factory.mktemp("serial"), client=None, progress=False)


@pytest.mark.parametrize(
    "change,message",
    [
        ({"grd": {}}, "unknown sweep key"),
        ({"grid": {"plant.frictoin": [1.0]}}, "frictoin"),
        ({"grid": {"plant.coulomb_friction": []}}, "non-empty list"),
        ({"grid": {"noise.velocity": [-1.0]}}, "noise.velocity"),
        ({"controllers": ["robust", "mpc"]}, "controllers"),
        ({"sample": {"n": 4, "ranges": {"plant.m1": [1, 0]}}}, "exactly one of"),
        ({"grid": None, "sample": {"n": 4, "ranges": {"plant.m1": [1, 0]}}}, "low <= high"),
        ({"duration": 5.0}, "transient"),
        ({"scenario": "no_such"}, "no_such"),
    ],
)
def test_bad_specs_are_refused_by_name(change, message):
    spec = {**SPEC, **change}
    spec = {k: v for k, v in spec.items() if v is not None}
    with pytest.raises((ValueError, FileNotFoundError), match=message):
        plan(spec)


def test_latin_hypercube_uses_every_stratum_once():
    points = _latin_hypercube({"a": [0.0, 1.0], "b": [10.0, 20.0]}, 8, seed=3)
    for key, (low, high) in (("a", (0.0, 1.0)), ("b", (10.0, 20.0))):
        strata = sorted(int((p[key] - low) / (high - low) * 8) for p in points)
        assert strata == list(range(8))
    assert points == _latin_hypercube({"a": [0.0, 1.0], "b": [10.0, 20.0]}, 8, seed=3)


def test_a_cell_is_simulate_of_the_same_scenario(serial_rows):
    sweep = plan(SPEC)
    run = sweep.runs[5]
    row = next(r for r in serial_rows if r["run_id"] == run.id)
    expected = simulate(parse_scenario(run.scenario)).metrics
    assert row["status"] == "ok" and row["e_rms_steady.x"] == expected["e_rms_steady"]["x"]
    assert (
        row["estimation_rmse.w"] == expected["estimation_rmse"]["w"] and row["plant.actuation_delay"] == run.values["plant.actuation_delay"]
    )


def test_a_swept_case_brings_its_own_defaults():
    """Each point starts from the scenario as written: a swept `case` has that case's pose and
    velocity noise (the points had all kept the base scenario's, so the nominal and the
    measurement-noise cases ran the same run)."""
    runs = plan({"scenario": "trial1_sinusoid", "grid": {"case": ["nominal", "measurement_noise"]}, "duration": 12.0}).runs
    noise = {r.values["case"]: r.scenario["noise"] for r in runs}
    assert noise["nominal"] == {"position": 0.0, "heading": 0.0, "velocity": 0.0, "yaw_rate": 0.0}
    assert noise["measurement_noise"]["position"] == 0.004 and noise["measurement_noise"]["yaw_rate"] == 0.3
    assert len({r.id for r in runs}) == 2


def test_names_and_switches_can_be_swept(tmp_path):
    """A grid over a named robot and a true / false key: the runs are those robots, and the
    summary and the figures label them as the spec wrote them (a name or a boolean had stopped
    the sweep at its summary, after every run)."""
    spec = {
        "scenario": "trial2_lane_change",
        "duration": 11.0,
        "grid": {"plant": ["idealised", "harder"], "estimator_params.levers": [False, True]},
    }
    rows = execute(plan(spec), tmp_path, client=None, progress=False)
    assert [(r["plant"], r["estimator_params.levers"], r["status"]) for r in rows] == [
        ("idealised", False, "ok"), ("idealised", True, "ok"), ("harder", False, "ok"), ("harder", True, "ok")
    ]  # fmt: skip
    assert rows[0]["e_rms_steady.xy"] != rows[2]["e_rms_steady.xy"]  # the harder robot is another robot
    summary = (tmp_path / "summary.md").read_text()
    assert "| idealised | false |" in summary and "| harder | true |" in summary, summary
    assert (tmp_path / "heatmap_robust.png").stat().st_size > 0
    one = execute(plan({**spec, "grid": {"case": ["nominal", "measurement_noise"]}}), tmp_path / "1d", client=None, progress=False)
    assert [r["case"] for r in one] == ["nominal", "measurement_noise"] and one[0]["e_rms_steady.xy"] != one[1]["e_rms_steady.xy"]
    assert "| nominal |" in (tmp_path / "1d" / "summary.md").read_text() and (tmp_path / "1d" / "lines.png").exists()


def test_local_cluster_gives_the_serial_rows(serial_rows, tmp_path):
    with dask_client(workers=2) as client:
        rows = execute(plan(SPEC), tmp_path, client, progress=False)
    assert len(rows) == 16 and same(rows, serial_rows)
    assert {"results.csv", "results.json", "summary.md", "heatmap_robust.png", "heatmap_smc_over_robust.png"} <= {
        p.name for p in tmp_path.iterdir()
    }
    assert json.loads((tmp_path / "results.json").read_text()) == rows


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _sweep_cmd(spec_file, out, *extra):
    return [sys.executable, "-m", "dmr_bringup.cli", "sweep", str(spec_file), "--out", str(out), *extra]


def test_real_scheduler_and_a_worker_killed_halfway(serial_rows, tmp_path):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    bin_dir = os.path.dirname(sys.executable)
    procs = [subprocess.Popen([f"{bin_dir}/dask", "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]  # fmt: skip
    try:
        for _ in range(2):
            procs.append(subprocess.Popen([f"{bin_dir}/dask", "worker", address, "--nworkers", "1", "--nthreads", "1", "--no-dashboard"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))  # fmt: skip
        spec_file = tmp_path / "spec.yaml"
        spec_file.write_text(yaml.safe_dump(SPEC, sort_keys=False))
        out = tmp_path / "out"
        sweep = subprocess.Popen(
            _sweep_cmd(spec_file, out, "--scheduler", address), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        log = out / "runs.jsonl"
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and (not log.exists() or len(log.read_text().splitlines()) < 4):
            time.sleep(0.05)
        procs[1].kill()  # SIGKILL: the worker and its running tasks are gone
        stdout, stderr = sweep.communicate(timeout=300)
        assert sweep.returncode == 0, stderr
        rows = json.loads((out / "results.json").read_text())
        assert same(rows, serial_rows)
    finally:
        for p in procs:
            p.kill()
            p.wait()


def test_resume_runs_only_what_is_missing(serial_rows, tmp_path):
    spec_file = tmp_path / "spec.yaml"
    spec_file.write_text(yaml.safe_dump(SPEC, sort_keys=False))
    out = tmp_path / "out"
    first = subprocess.Popen(_sweep_cmd(spec_file, out, "--workers", "1"), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    log = out / "runs.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (not log.exists() or len(log.read_text().splitlines()) < 5):
        time.sleep(0.02)
    first.send_signal(signal.SIGINT)
    _, err = first.communicate(timeout=60)
    finished = len(log.read_text().splitlines())
    assert 5 <= finished < 16 and "--resume" in err, err
    again = subprocess.run(_sweep_cmd(spec_file, out, "--workers", "1", "--resume"), capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"16 runs, {finished} done already, {16 - finished} to run" in again.stderr
    assert len(log.read_text().splitlines()) == 16
    assert same(json.loads((out / "results.json").read_text()), serial_rows)
    assert np.isfinite([r["e_rms_steady.xy"] for r in serial_rows]).all()
