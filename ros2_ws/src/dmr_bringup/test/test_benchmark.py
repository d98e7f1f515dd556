"""The benchmark's arithmetic against the paper's own numbers, and a small matrix end to end."""

import os

import pytest

from dmr_bringup import benchmark as B


def test_footnote_1_on_the_papers_table_iii():
    for case, printed in B.PAPER_IMPROVEMENT_III.items():
        robust = [ss for _, ss in B.PAPER_TABLE_III[case]["robust"]]
        smc = [ss for _, ss in B.PAPER_TABLE_III[case]["smc"]]
        # 22.2 and 28.7 come out to the rounding; 5.1 comes out 5.3 (a misprinted entry, presumably)
        assert B.improvement(robust, smc) == pytest.approx(printed, abs=0.25 if case == "measurement_noise" else 0.1)


def test_footnote_1_on_the_papers_table_iv():
    ours = [ss for _, ss, _ in B.PAPER_TABLE_IV["robust"]]
    pid = [ss for _, ss, _ in B.PAPER_TABLE_IV["pid"]]
    per_trial = [B.average_ss(p) - B.average_ss(o) for o, p in zip(ours, pid)]
    assert per_trial == pytest.approx(list(B.PAPER_IMPROVEMENT_IV_PID), abs=0.15)  # 26.2, 25.1, 31.7 computed


def test_a_small_matrix_runs_and_tabulates(tmp_path):
    results, elapsed = B.run(seeds=1, duration=12.0, workers=2, progress=False)
    assert len(results) == len(B.PAPER_CASES) * len(B.PAPER_TRIALS) * len(B.COMPARED_CONTROLLERS)
    table = B.summarise(results)
    text = B.markdown(table, elapsed, 1)
    assert "Table III" in text and "Table IV" in text and "[(6, 6.8, 0.07)]" in text
    assert table["unmodeled_dynamics"]["trial2_lane_change"]["robust"]["e_rms"][0] < 5.0  # cm


def test_graph_cell_agrees_with_the_library():
    domain = int(os.environ["DMR_TEST_GRAPH_DOMAIN"]) + 45  # see conftest.py
    cell = B.graph_comparison("trial2_lane_change", "unmodeled_dynamics", "robust", duration=12.0, domain_id=domain)
    for k in ("x", "y", "theta"):
        assert abs(cell["graph"][k] - cell["library"][k]) <= 0.3 * cell["library"][k] + 0.005, cell
