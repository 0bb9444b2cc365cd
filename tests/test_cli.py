"""The eidmrc command line: every sub-command on the F-18 example, and its error paths."""

import json
import subprocess
import sys

import numpy as np
import pytest

from eidmrc_toolbox.cli import EXIT_DESIGN, EXIT_INPUT, main
from eidmrc_toolbox.config import load_config


@pytest.fixture
def f18_file(tmp_path, capsys):
    assert main(["example-config", "f18"]) == 0
    path = tmp_path / "f18.toml"
    path.write_text(capsys.readouterr().out)
    return path


def test_example_config_round_trips(f18_file, f18_example):
    cfg = load_config(f18_file)
    np.testing.assert_array_equal(cfg.scenario.plant.B1, f18_example.plant.B1)
    assert cfg.design["gamma"] == 1e-6


def test_design_from_file_writes_verified_gains(f18_file, tmp_path):
    out = tmp_path / "gains.json"
    assert main(["design", str(f18_file), "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["design"]["status"] == "verified"
    assert data["design"]["verification"]["passed"] is True
    assert np.array(data["gains"]["Ko"]).shape == (2, 2)
    assert np.array(data["gains"]["L"]).shape == (2, 2)


def test_simulate_and_check_with_paper_gains(tmp_path):
    sim = tmp_path / "sim"
    assert (
        main(
            [
                "simulate",
                "--example",
                "f18",
                "--gains",
                "paper",
                "--out",
                str(sim),
                "--t-final",
                "1",
                "--dt",
                "1e-3",
                "--seed",
                "3",
            ]
        )
        == 0
    )
    arrays = np.load(sim / "simulation.npz")
    assert arrays["x"].shape == (1001, 1, 2)
    np.testing.assert_allclose(arrays["t"][[0, -1]], [0.0, 1.0])
    summary = json.loads((sim / "summary.json").read_text())
    assert summary["eid"] is True and len(summary["tracking_error"]) == 6
    assert (sim / "tracking.png").stat().st_size > 1000

    chk = tmp_path / "chk"
    assert (
        main(["check", "--example", "f18", "--gains", "paper", "--quick", "--out", str(chk)]) == 0
    )
    stab = json.loads((chk / "stability.json").read_text())
    # The paper's gains: rightmost root of the observer/EID block at -1.0495 (no delay).
    assert stab["spectral_abscissa"] == pytest.approx(-1.0495, abs=1e-3)
    assert stab["stable_for_all_delays"] is True
    assert (chk / "frequency_report.json").exists()


def test_simulate_reads_gains_written_by_design(tmp_path, f18_example):
    gains = tmp_path / "g.json"
    gains.write_text(json.dumps({"gains": f18_example.paper_gains.as_dict()}))
    out = tmp_path / "sim"
    assert (
        main(
            [
                "simulate",
                "--example",
                "f18",
                "--gains",
                str(gains),
                "--out",
                str(out),
                "--t-final",
                "0.5",
                "--dt",
                "1e-3",
                "--no-eid",
            ]
        )
        == 0
    )
    assert json.loads((out / "summary.json").read_text())["eid"] is False


def test_reproduce_quick_writes_figures_and_summary(tmp_path):
    out = tmp_path / "rep"
    assert main(["reproduce", "f18", "--out", str(out), "--quick", "--gains", "paper"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    paper = summary["gain_sets"]["paper"]
    assert len(paper["figures"]) == 6
    for fig in paper["figures"]:
        assert (out / fig).stat().st_size > 1000
    # Before the disturbance (t < 15 s) the loop tracks to a few hundredths, EID or not.
    rms = np.array(paper["tracking_error"]["with_eid"][0]["rms"])
    assert np.all(rms < 0.05)
    assert paper["stability"]["stable_for_all_delays"] is True
    # Fig. 7 in input coordinates: the SDO's nearly rank-one gain misses the second channel.
    sdo, eid = summary["sdo"]["estimation_rms"], paper["estimation_rms"]["eid_w_hat"]
    assert eid[1] < 0.1 * sdo[1]
    assert set(paper["state_effect_rms"]) == {"eid_ye", "eid_w_hat"}


@pytest.mark.parametrize(
    "argv_tail, text",
    [
        (["design"], "either a scenario file or --example"),
        (["simulate", "--example", "f18", "--gains", "nope.json", "--out", "o"], "cannot read"),
        (["simulate", "--example", "f18", "--gains", "paper", "--out", "o", "--dt", "-1"], "dt"),
        (["reproduce", "f18", "--out", "o", "--dt", "0"], "dt"),
    ],
)
def test_bad_input_exits_2_with_a_message(argv_tail, text, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv_tail) == EXIT_INPUT
    assert text in capsys.readouterr().err


def test_malformed_file_exits_2(f18_file, capsys):
    f18_file.write_text(f18_file.read_text().replace("[mrc]", "[mrc]\nperiodd = 3"))
    assert main(["design", str(f18_file)]) == EXIT_INPUT
    assert "unknown key" in capsys.readouterr().err


def test_infeasible_design_exits_3(tmp_path, capsys):
    # An unstable mode no input reaches: no gains can stabilise it.
    path = tmp_path / "bad.toml"
    path.write_text(
        "[plant]\nA = [[1.0, 0.0], [0.0, -1.0]]\nB1 = [[0.0], [1.0]]\nC = [[1.0, 1.0]]\n"
        "[mrc]\nperiod = 1.0\ncutoff = 10.0\n[eid]\ncutoff = 5.0\n"
        '[scenario]\ntracking = "output"\n'
    )
    assert main(["design", str(path)]) == EXIT_DESIGN
    assert "design failed" in capsys.readouterr().err


def test_console_entry_point_runs():
    done = subprocess.run(
        [sys.executable, "-m", "eidmrc_toolbox.cli", "--help"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0
    for command in ("reproduce", "design", "simulate", "check", "example-config"):
        assert command in done.stdout
