"""Every command that takes a file, fed the files users mistype: one clear line naming the file
and what is wrong, a non-zero exit, no traceback. In-process through the CLI's own entry point."""

import pytest
import yaml

from dmr_bringup.analysis import write_bag
from dmr_bringup.cli import main
from dmr_bringup.closed_loop import simulate
from dmr_bringup.scenario import SCENARIO_DIR, load_scenario

BAG_COMMANDS = {
    "report": lambda f: ["report", f],
    "bag info": lambda f: ["bag", "info", f],
    "bag recover": lambda f: ["bag", "recover", f],
    "replay": lambda f: ["replay", f],
    "launch replay": lambda f: ["launch", "replay", f, "--nodes", "estimator"],
}
SCENARIO_COMMANDS = {
    "simulate": lambda f: ["simulate", f],
    "launch sim": lambda f: ["launch", "sim", f, "--no-record"],
    "launch sim --scenario": lambda f: ["launch", "sim", "--scenario", f, "--no-record"],
}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    bag = write_bag(simulate(load_scenario("trial1_sinusoid").with_(duration=2.0)), d / "good.mcap")
    yaml_text = (SCENARIO_DIR / "trial1_sinusoid.yaml").read_bytes()
    made = {
        "empty": b"",
        "three bytes": b"abc",
        "binary": bytes(range(256)) * 8,
        "truncated bag": bag.read_bytes()[:3000],
        "truncated scenario": yaml_text[: yaml_text.index(b"{") + 8],
        "latin-1 scenario": "name: caf\u00e9\n".encode("latin-1"),
        "nan scenario": b"trajectory: {type: line, speed: .nan, polar_origin: [-2.0, 0.0]}\n",
    }
    paths = {}
    for name, data in made.items():
        paths[name] = d / (name.replace(" ", "_") + (".yaml" if "scenario" in name else ".mcap"))
        paths[name].write_bytes(data)
    paths["a scenario"] = SCENARIO_DIR / "trial1_sinusoid.yaml"
    paths["a bag"] = bag
    return paths


def one_clear_line(capsys, argv, path):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code != 0, argv
    assert len(err.splitlines()) == 1 and str(path) in err and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("command", BAG_COMMANDS)
@pytest.mark.parametrize("kind,says", [("empty", "empty file"), ("three bytes", "not an MCAP file"), ("binary", "not an MCAP file"),
                                       ("a scenario", "not an MCAP file"), ("truncated bag", "")])  # fmt: skip
def test_bag_commands_on_bad_files(files, capsys, command, kind, says):
    if command == "bag recover" and kind == "truncated bag":
        pytest.skip("a truncated bag is what recover is for")
    err = one_clear_line(capsys, BAG_COMMANDS[command](str(files[kind])), files[kind])
    assert says in err


@pytest.mark.parametrize("command", SCENARIO_COMMANDS)
@pytest.mark.parametrize("kind,says", [("empty", "empty file"), ("binary", "not a UTF-8 text file"), ("a bag", "not a UTF-8 text file"),
                                       ("truncated scenario", "not valid YAML"), ("latin-1 scenario", "not a UTF-8 text file"),
                                       ("nan scenario", "'trajectory.speed' must be finite")])  # fmt: skip
def test_scenario_commands_on_bad_files(files, capsys, command, kind, says):
    path = files[kind].with_suffix(".yaml") if kind in ("empty", "binary", "a bag") else files[kind]
    if path != files[kind]:
        path.write_bytes(files[kind].read_bytes())
    err = one_clear_line(capsys, SCENARIO_COMMANDS[command](str(path)), path)
    assert says in err


@pytest.mark.parametrize("argv", [["simulate", "trial1_sinusoid"], ["launch", "sim", "trial1_sinusoid", "--fast", "--no-record"]])
def test_a_negative_seed_is_refused_by_name(capsys, argv):
    """Before any node starts (the graph's nodes had died with numpy's traceback)."""
    assert main([*argv, "--seed", "-1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("scenario key 'seed' must be >= 0, got -1") and len(err.splitlines()) == 1, err


@pytest.mark.parametrize("option", ["--json", "--bag"])
def test_simulate_refuses_an_output_it_cannot_write_before_the_run(capsys, tmp_path, option):
    """An output in a folder that is not there: one clear line and no run (it had run, then
    failed on the write with a traceback, the run lost)."""
    path = tmp_path / "no such folder" / "out"
    assert main(["simulate", "trial1_sinusoid", option, str(path)]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert err == f"dmr simulate: {option} {path}: no folder {path.parent} to write it in", err
    assert captured.out == ""  # nothing ran


def test_report_refuses_a_negative_transient(files, capsys):
    assert main(["report", str(files["a bag"]), "--transient", "-3"]) == 2
    assert capsys.readouterr().err.strip() == "dmr report: --transient must be >= 0 s, got -3"


def test_sweep_refuses_an_out_that_is_a_file(tmp_path, capsys):
    """--out naming a file: one clear line before any cluster starts (a traceback after the plan)."""
    from dmr_bringup.sweep import main as sweep

    spec = tmp_path / "spec.yaml"
    spec.write_text("scenario: trial1_sinusoid\nduration: 12\ngrid: {plant.m1: [0.5]}\n")
    taken = tmp_path / "a file"
    taken.write_text("")
    assert sweep([str(spec), "--out", str(taken)]) == 2
    assert capsys.readouterr().err.strip() == f"dmr sweep: --out {taken}: cannot make the folder (File exists)"


def test_bench_paper_refuses_an_out_that_is_a_file(tmp_path, capsys):
    """Before its 35 s of runs (it ran them, then failed to make the folder with a traceback)."""
    from dmr_bringup.benchmark import main as bench_paper

    taken = tmp_path / "a file"
    taken.write_text("")
    assert bench_paper(["--out", str(taken), "--seeds", "1"]) == 2
    assert capsys.readouterr().err.strip() == f"dmr bench paper: --out {taken}: cannot make the folder (File exists)"


@pytest.mark.parametrize("estimator", ["ideal", "measured"])
def test_the_graph_refuses_an_estimator_it_does_not_run(capsys, tmp_path, estimator):
    """The graph's velocities are the estimator node's: a scenario asking for the library loop's
    ideal or measured velocities had run the particle filter without a word."""
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump({**yaml.safe_load((SCENARIO_DIR / "trial1_sinusoid.yaml").read_text()), "estimator": estimator}))
    assert main(["launch", "sim", str(path), "--fast", "--no-record"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith(f"the graph runs the particle filter (the estimator node); {estimator!r} is the library loop's (./dmr simulate)")
