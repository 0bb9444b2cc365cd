"""``eidmrc ensemble`` and ``eidmrc study``: outputs, resume, bad input (exit status 2)."""

from __future__ import annotations

import json

import numpy as np

from eidmrc_toolbox.cli import main
from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.studies import run_ensemble

STUDY = """
[study]
kind = "robustness"
example = "f18"
gains = "paper"
seed = 1
n_samples = 4
block_size = 2
windows = [[0.5, 1.5]]
t_final = 1.5
dt = 1e-3

[uncertainty]
A = 0.02
period = 0.05
"""

ENSEMBLE = [
    "ensemble",
    "--example",
    "f18",
    "--gains",
    "paper",
    "--paths",
    "5",
    "--block-size",
    "2",
    "--dt",
    "1e-3",
    "--t-final",
    "1.5",
    "--seed",
    "3",
    "--windows",
    "0.5,1.5",
]


def test_study_writes_summary_plot_and_resumes(tmp_path):
    file = tmp_path / "study.toml"
    file.write_text(STUDY)
    out = tmp_path / "out"
    assert main(["study", str(file), "--out", str(out)]) == 0
    first = json.loads((out / "summary.json").read_text())
    assert first["n_samples"] == 4 and first["probability_stable"] == 1.0
    assert (out / "robustness.png").stat().st_size > 0
    (out / "blocks" / "block_00001.npz").unlink()
    assert main(["study", str(file), "--out", str(out)]) == 2  # refuses to overwrite
    assert main(["study", str(file), "--out", str(out), "--resume"]) == 0
    assert json.loads((out / "summary.json").read_text()) == first


def test_ensemble_command_equals_the_api(tmp_path):
    out = tmp_path / "ens"
    assert main([*ENSEMBLE, "--out", str(out)]) == 0
    ex = f18()
    st = run_ensemble(
        ex,
        ex.paper_gains,
        n_paths=5,
        block_size=2,
        dt=1e-3,
        t_final=1.5,
        seed=3,
        windows=[(0.5, 1.5)],
    )
    with np.load(out / "statistics.npz") as data:
        assert np.array_equal(data["mean_e"], st.mean["e"])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["windows"][0]["rms_mean"] == st.window_table("e")[0]["rms_mean"]


def test_bad_study_files_exit_2(tmp_path, capsys):
    cases = {
        "unknown key": STUDY.replace("seed = 1", "sead = 1"),
        "bad kind": STUDY.replace('"robustness"', '"bode"'),
        "bad uncertainty": STUDY.replace("A = 0.02", "B7 = 0.02"),
        "negative": STUDY.replace("A = 0.02", "A = -0.02"),
        "not toml": "[study\n",
    }
    for i, text in enumerate(cases.values()):
        file = tmp_path / f"s{i}.toml"
        file.write_text(text)
        assert main(["study", str(file), "--out", str(tmp_path / f"o{i}")]) == 2
    assert "error" in capsys.readouterr().err
    assert main([*ENSEMBLE[:-2], "--windows", "a,b", "--out", str(tmp_path / "w")]) == 2
