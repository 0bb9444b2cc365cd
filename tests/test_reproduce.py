"""The F-18 reproduction: gain sets side by side, with their margins."""

import functools
import importlib
import json
import os
import threading
import time

import numpy as np
import pytest

from eidmrc_toolbox.cli import REPRODUCE_GAIN_SETS
from eidmrc_toolbox.errors import InputError
from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.gains import Gains
from eidmrc_toolbox.loop_response import loop_shape_grid
from eidmrc_toolbox.reproduce import GAIN_SETS, _Background, reproduce_f18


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
    loop_response = importlib.import_module("eidmrc_toolbox.loop_response")
    calls = _count_calls(monkeypatch)
    lines: list[str] = []
    # serial figures: the counters see only this process (tests/test_cli.py runs the default)
    reproduce_f18(tmp_path, gains="all", quick=True, progress=lines.append, parallel_figures=False)
    # nothing computed twice: one loop_shape per gain set (the designs' verification
    # computes theirs), and each of the 18 figures laid out once, never re-fitted
    assert calls == {"loop_shape": 3, "layout": 18, "figure_tightbbox": 0}
    summary = json.loads((tmp_path / "summary.json").read_text())
    sets = summary["gain_sets"]
    assert list(sets) == ["paper", "design", "margin"]
    assert any("margin-aware" in line for line in lines)
    # Issue 9 measured these independently (loop broken at the plant input, grid to 1e10):
    # the paper's gains have disk margin 0.0020, the LMI design 0.0015. The LMI design's
    # gains follow the solver's last digits (0.0014 with Clarabel 0.11.1, SciPy 1.17.1), so
    # its margin is checked on a grid that knows nothing of the loop, for the gains it got.
    assert sets["paper"]["margins"]["disk_margin"] == pytest.approx(0.0020, rel=0.05)
    design = sets["design"]["margins"]["disk_margin"]
    assert design == pytest.approx(0.0015, rel=0.15)
    ex = f18()
    wide = np.unique(np.r_[np.geomspace(1e-3, 1e10, 16000), loop_shape_grid(ex.mrc)])
    gains = Gains.from_json(sets["design"]["gains"])
    truth = loop_response.loop_shape(ex.plant, ex.mrc, ex.eid, gains, omega=wide).disk_margin
    assert design == pytest.approx(truth, rel=0.05)
    margin = sets["margin"]
    assert margin["margins"]["disk_margin"] >= 1.0  # the target
    assert margin["stability"]["stable_for_all_delays"] is True
    assert len(margin["figures"]) == 6
    for fig in margin["figures"]:
        assert (tmp_path / fig).stat().st_size > 1000
    phases = summary["wall_time_s"]
    assert set(phases) == {"design", "sdo", "simulations", "figures", "spectrum", "margins"}
    assert all(t > 0 for t in phases.values())


needs_fork = pytest.mark.skipif(not hasattr(os, "fork"), reason="os.fork is not available")


def _write_pid(path):
    path.write_text(str(os.getpid()))


@needs_fork
def test_background_tasks_run_in_child_processes(tmp_path):
    files = [tmp_path / f"{i}.txt" for i in range(3)]
    with _Background() as background:
        for f in files:
            background.run(functools.partial(_write_pid, f))
        background.wait()
    pids = {int(f.read_text()) for f in files}
    assert len(pids) == 3 and os.getpid() not in pids


@needs_fork
def test_a_failed_child_is_rerun_here_and_its_error_raised(tmp_path, capfd):
    parent, done = os.getpid(), tmp_path / "done.txt"

    def only_here():  # fails in any other process
        if os.getpid() != parent:
            raise RuntimeError("not in the child")
        _write_pid(done)

    def always_fails():
        raise ValueError("bad figure")

    with _Background() as background:
        background.run(only_here)
        background.wait()
    assert int(done.read_text()) == parent  # the re-run in this process
    assert "not in the child" in capfd.readouterr().err  # the child's traceback
    with pytest.raises(ValueError, match="bad figure"), _Background() as background:
        background.run(always_fails)
        background.wait()


def test_background_runs_in_place_when_disabled_or_other_threads_run(tmp_path):
    stop = threading.Event()
    worker = threading.Thread(target=stop.wait)
    worker.start()
    try:
        with _Background() as background:
            background.run(functools.partial(_write_pid, tmp_path / "a.txt"))
    finally:
        stop.set()
        worker.join()
    with _Background(enabled=False) as background:
        background.run(functools.partial(_write_pid, tmp_path / "b.txt"))
    assert int((tmp_path / "a.txt").read_text()) == os.getpid()
    assert int((tmp_path / "b.txt").read_text()) == os.getpid()


@needs_fork
def test_an_interrupted_run_ends_its_children():
    with pytest.raises(KeyboardInterrupt), _Background() as background:
        background.run(functools.partial(time.sleep, 60))
        (pid, _), *_ = background._children
        raise KeyboardInterrupt
    with pytest.raises(ProcessLookupError):  # ended and reaped
        os.kill(pid, 0)
