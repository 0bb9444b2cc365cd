"""The eidmrc command line: every sub-command on the F-18 example, and its error paths."""

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from eidmrc_toolbox.cli import EXIT_DESIGN, EXIT_INPUT, build_parser, main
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


def _fail(*args, **kwargs):
    raise RuntimeError("boom in a figure")


def test_reproduce_reports_a_failed_figure_child_with_its_traceback(tmp_path, capfd, monkeypatch):
    import eidmrc_toolbox.plots.time as time_plots

    # patched before the helper forks: its child drawing the figures fails
    monkeypatch.setattr(time_plots, "plot_control", _fail)
    out = tmp_path / "rep"
    assert main(["reproduce", "f18", "--out", str(out), "--quick", "--gains", "paper"]) == 1
    err = capfd.readouterr().err
    assert "Traceback" in err and "boom in a figure" in err  # the child's traceback
    assert "eidmrc: internal error: RuntimeError: boom in a figure" in err
    assert not out.exists() and list(tmp_path.iterdir()) == []  # nothing half-written


def test_reproduce_reports_a_failed_design_in_the_helper_in_one_line(tmp_path, capfd, monkeypatch):
    import eidmrc_toolbox.design.designer as designer
    from eidmrc_toolbox.errors import InfeasibleDesignError

    def infeasible(*args, **kwargs):
        raise InfeasibleDesignError("no certificate", status="infeasible")

    monkeypatch.setattr(designer, "design_eid_mrc", infeasible)
    out = tmp_path / "rep"
    argv = ["reproduce", "f18", "--out", str(out), "--quick", "--gains", "design"]
    assert main(argv) == EXIT_DESIGN
    err = capfd.readouterr().err
    assert err.strip() == "eidmrc: design failed: no certificate"
    assert not out.exists()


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


def test_parser_copies_match_the_modules_they_stand_for():
    from eidmrc_toolbox.cli import REPRODUCE_GAIN_SETS, SIMULATION_METHODS
    from eidmrc_toolbox.integrators import METHODS
    from eidmrc_toolbox.reproduce import GAIN_SETS

    assert SIMULATION_METHODS == list(METHODS)
    assert REPRODUCE_GAIN_SETS == list(GAIN_SETS)


def test_console_entry_point_runs(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for command in ("reproduce", "design", "simulate", "check", "example-config"):
        assert command in out


# --- the installed script, bad files and atomic outputs (issue 11) ----------------------
EIDMRC = shutil.which("eidmrc", path=str(Path(sys.prefix) / "bin"))


def _run(*argv, cwd=None):
    assert EIDMRC is not None, "the eidmrc console script is not installed in this environment"
    return subprocess.run(
        [EIDMRC, *map(str, argv)], capture_output=True, text=True, check=False, cwd=cwd
    )


def _assert_one_line_error(done, code=EXIT_INPUT, fragment=""):
    assert done.returncode == code, done.stderr
    assert "Traceback" not in done.stderr
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("eidmrc"), done.stderr
    assert fragment in lines[0]


def _nested(depth):
    return "[" * depth + "1.0" + "]" * depth


_SIMPLE = (
    "[plant]\nA = {A}\nB1 = [[1.0]]\nC = [[1.0]]\n"
    "[mrc]\nperiod = {period}\ncutoff = 10.0\n[eid]\ncutoff = 5.0\n{extra}"
)


def _simple(A="[[-1.0]]", period="1.0", extra=""):
    return _SIMPLE.format(A=A, period=period, extra=extra)


@pytest.mark.parametrize(
    "content, fragment",
    [
        pytest.param(b"\xff\xfe[plant]", "not UTF-8", id="invalid-utf8"),
        pytest.param(_simple(A=_nested(5000)).encode(), "nested too deeply", id="nested-5000"),
        pytest.param(_simple(A="[[" + "9" * 400 + "]]").encode(), "too large", id="huge-int"),
        pytest.param(_simple(period='"2.0"').encode(), "period", id="period-string"),
        pytest.param(
            _simple(extra="[signals]\nreference = [{kind = [1]}]\n").encode(),
            "kind",
            id="kind-list",
        ),
        pytest.param(
            _simple(extra="[design]\nsolver_options = {max_iter = -1}\n").encode(),
            "max_iter",
            id="max_iter-negative",
        ),
    ],
)
def test_issue_11_bad_scenario_files_exit_2_in_one_line(tmp_path, capsys, content, fragment):
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    assert main(["design", str(path)]) == EXIT_INPUT
    err = capsys.readouterr().err
    assert fragment in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_issue_11_the_script_prints_no_traceback_for_bad_files(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\xff\xfe" + _simple(A=_nested(5000)).encode())
    _assert_one_line_error(_run("design", bad), fragment="not UTF-8")


@pytest.mark.parametrize(
    "content, fragment",
    [
        pytest.param(b'{"Ko": \xff}', "not UTF-8", id="invalid-utf8"),
        pytest.param(_nested(5000).encode(), "nested too deeply", id="nested-5000"),
        pytest.param(b'{"Ko": [[' + b"9" * 5000 + b"]]}", "not valid JSON", id="huge-int"),
        pytest.param(b'{"Ko": [[1e400]], "Km": [[1]], "L": [[1]]}', "finite", id="inf"),
    ],
)
def test_issue_11_bad_gains_files_exit_2(tmp_path, capsys, content, fragment):
    path = tmp_path / "g.json"
    path.write_bytes(content)
    argv = ["simulate", "--example", "f18", "--gains", str(path), "--out", str(tmp_path / "o")]
    assert main(argv) == EXIT_INPUT
    err = capsys.readouterr().err
    assert fragment in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_issue_11_output_paths_that_cannot_be_written(tmp_path, capsys):
    a_file = tmp_path / "taken"
    a_file.write_text("keep me")
    sim = ["simulate", "--example", "f18", "--gains", "paper", "--t-final", "0.1", "--dt", "1e-3"]
    _assert_one_line_error(_run(*sim, "--out", a_file), fragment="existing file")
    for argv, fragment in (
        ([*sim, "--out", str(a_file / "sub")], "is a file"),
        (["design", "--example", "f18", "--out", str(tmp_path)], "is a folder"),
        (["check", "--example", "f18", "--out", str(a_file)], "existing file"),
    ):
        assert main(argv) == EXIT_INPUT
        assert fragment in capsys.readouterr().err
    assert a_file.read_text() == "keep me"


def test_issue_11_failed_design_keeps_the_earlier_gains_file(tmp_path, capsys):
    good = tmp_path / "good.json"
    good.write_text('{"gains": "earlier result"}')
    path = tmp_path / "infeasible.toml"
    path.write_text(
        "[plant]\nA = [[1.0, 0.0], [0.0, -1.0]]\nB1 = [[0.0], [1.0]]\nC = [[1.0, 1.0]]\n"
        "[mrc]\nperiod = 1.0\ncutoff = 10.0\n[eid]\ncutoff = 5.0\n"
        '[scenario]\ntracking = "output"\n[design]\nraise_on_failure = false\n'
    )
    assert main(["design", str(path), "--out", str(good), "--force"]) == EXIT_DESIGN
    assert good.read_text() == '{"gains": "earlier result"}'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good.json", "infeasible.toml"]


def test_issue_11_unsuccessful_result_is_not_written(tmp_path, capsys, monkeypatch):
    """raise_on_failure = false: a result with success False must not replace the file."""
    import eidmrc_toolbox.design.designer as design_module

    class Failed:
        success, status = False, "infeasible"

        def summary(self):
            return {"status": "infeasible"}

    monkeypatch.setattr(design_module, "design_eid_mrc", lambda *a, **k: Failed())
    good = tmp_path / "good.json"
    good.write_text("earlier")
    assert main(["design", "--example", "f18", "--out", str(good), "--force"]) == EXIT_DESIGN
    assert good.read_text() == "earlier"
    assert "nothing written" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good.json"]


def test_issue_11_check_with_bad_gains_leaves_no_report(tmp_path, capsys):
    bad = tmp_path / "g.json"
    bad.write_text('{"Ko": [[1.0]]}')
    out = tmp_path / "chk"
    argv = ["check", "--example", "f18", "--gains", str(bad), "--quick", "--out", str(out)]
    assert main(argv) == EXIT_INPUT
    assert "must hold Ko, Km and L" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.json"]


def test_existing_results_are_replaced_only_with_force(tmp_path, capsys):
    out = tmp_path / "sim"
    out.mkdir()
    (out / "old.txt").write_text("earlier")
    argv = ["simulate", "--example", "f18", "--gains", "paper", "--t-final", "0.2"]
    argv += ["--dt", "1e-3", "--out", str(out), "--quiet"]
    assert main(argv) == EXIT_INPUT
    assert "--force" in capsys.readouterr().err
    assert (out / "old.txt").read_text() == "earlier"
    assert main([*argv, "--force"]) == 0
    assert capsys.readouterr().out == ""  # --quiet
    assert sorted(p.name for p in out.iterdir()) == [
        "control.png",
        "simulation.npz",
        "summary.json",
        "tracking.png",
        "tracking_error.png",
    ]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sim"]  # no temporary folder left


def test_a_failure_inside_a_staged_folder_loses_nothing(tmp_path):
    from eidmrc_toolbox.cli import _staged_folder

    out = tmp_path / "res"
    out.mkdir()
    (out / "a.txt").write_text("earlier")
    with pytest.raises(KeyboardInterrupt), _staged_folder(out, force=True) as stage:
        (stage / "a.txt").write_text("half")
        raise KeyboardInterrupt
    assert (out / "a.txt").read_text() == "earlier"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


def test_version_and_help_texts():
    done = _run("--version")
    assert done.returncode == 0 and done.stdout.startswith("eidmrc ")
    parser = build_parser()
    subparsers = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, sub in subparsers.choices.items():
        for action in sub._actions:
            if isinstance(action, argparse._HelpAction) or action.dest == "example":
                continue
            text = action.help or ""
            assert "default" in text or "required" in text or action.choices, (name, action.dest)
    assert (
        main(["simulate", "--example", "f18", "--gains", "paper", "--out", "o", "--dt", "x"]) == 2
    )
