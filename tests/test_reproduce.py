"""The F-18 reproduction: gain sets side by side, with their margins."""

import importlib
import json

import pytest

from eidmrc_toolbox.cli import REPRODUCE_GAIN_SETS
from eidmrc_toolbox.errors import InputError
from eidmrc_toolbox.reproduce import GAIN_SETS, reproduce_f18


def _count_calls(monkeypatch) -> dict[str, int]:
    """Count loop_shape calls, layout-engine runs and whole-figure tight-bbox fits."""
    from matplotlib.figure import Figure
    from matplotlib.layout_engine import ConstrainedLayoutEngine

    import eidmrc_toolbox.reproduce as reproduce

    # the module, not the package's function of the same name
    loop_response = importlib.import_module("eidmrc_toolbox.loop_response")

    calls = {"loop_shape": 0, "layout": 0, "figure_tightbbox": 0}

    def counted(key, fn):
        def wrapper(*args, **kwargs):
            calls[key] += 1
            return fn(*args, **kwargs)

        return wrapper

    loop_shape = counted("loop_shape", loop_response.loop_shape)
    monkeypatch.setattr(loop_response, "loop_shape", loop_shape)
    monkeypatch.setattr(reproduce, "loop_shape", loop_shape)
    monkeypatch.setattr(
        ConstrainedLayoutEngine, "execute", counted("layout", ConstrainedLayoutEngine.execute)
    )
    monkeypatch.setattr(Figure, "get_tightbbox", counted("figure_tightbbox", Figure.get_tightbbox))
    return calls


def test_cli_offers_exactly_the_reproduction_gain_sets():
    assert list(GAIN_SETS) == REPRODUCE_GAIN_SETS


def test_unknown_gain_set_is_refused(tmp_path):
    with pytest.raises(InputError, match="gains"):
        reproduce_f18(tmp_path, gains="riccati", quick=True)


def test_margin_aware_design_side_by_side_with_the_paper_gains(tmp_path, monkeypatch):
    calls = _count_calls(monkeypatch)
    lines: list[str] = []
    reproduce_f18(tmp_path, gains="all", quick=True, progress=lines.append)
    # nothing computed twice: one loop_shape per gain set (the designs' verification
    # computes theirs), and each of the 18 figures laid out once, never re-fitted
    assert calls == {"loop_shape": 3, "layout": 18, "figure_tightbbox": 0}
    summary = json.loads((tmp_path / "summary.json").read_text())
    sets = summary["gain_sets"]
    assert list(sets) == ["paper", "design", "margin"]
    assert any("margin-aware" in line for line in lines)
    # Issue 9 measured these independently (loop broken at the plant input, grid to 1e10):
    # the paper's gains have disk margin 0.0020, the LMI design 0.0015.
    assert sets["paper"]["margins"]["disk_margin"] == pytest.approx(0.0020, rel=0.05)
    assert sets["design"]["margins"]["disk_margin"] == pytest.approx(0.0015, rel=0.05)
    margin = sets["margin"]
    assert margin["margins"]["disk_margin"] >= 1.0  # the target
    assert margin["stability"]["stable_for_all_delays"] is True
    assert len(margin["figures"]) == 6
    for fig in margin["figures"]:
        assert (tmp_path / fig).stat().st_size > 1000
    phases = summary["wall_time_s"]
    assert set(phases) == {"design", "sdo", "simulations", "figures", "spectrum", "margins"}
    assert all(t > 0 for t in phases.values())
