"""Every tutorial runs end to end in quick mode (short horizons, few paths, coarse grids)."""

import runpy
from pathlib import Path

import matplotlib.pyplot as plt
import pytest

TUTORIALS = sorted((Path(__file__).parent.parent / "tutorials").glob("[0-9]*.py"))


def test_tutorials_exist():
    assert [p.stem for p in TUTORIALS] == [
        "01_frequency_design",
        "02_lmi_design",
        "03_simulation_monte_carlo",
        "04_reproduce_paper",
    ]


@pytest.mark.parametrize("path", TUTORIALS, ids=[p.stem for p in TUTORIALS])
def test_tutorial_runs_in_quick_mode(path, tmp_path, monkeypatch):
    monkeypatch.setenv("EIDMRC_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.chdir(tmp_path)  # tutorials that write files write them here
    text = path.read_text(encoding="utf-8")
    assert "# %%" in text, "tutorials are percent-format scripts"
    try:
        runpy.run_path(str(path), run_name="__main__")
    finally:
        plt.close("all")
