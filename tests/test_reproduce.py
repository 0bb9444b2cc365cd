"""The F-18 reproduction: gain sets side by side, with their margins."""

import importlib
import json
import math
import operator
import os
import threading
import time

import numpy as np
import pytest

from eidmrc_toolbox._validation import as_positive_scalar
from eidmrc_toolbox.cli import REPRODUCE_GAIN_SETS
from eidmrc_toolbox.errors import InputError
from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.gains import Gains
from eidmrc_toolbox.loop_response import loop_shape_grid
from eidmrc_toolbox.reproduce import (
    GAIN_SETS,
    _Helper,
    _PhaseClock,
    _RemoteTraceback,
    reproduce_f18,
)


def _count_calls(monkeypatch) -> dict[str, int]:
    """Count loop_shape calls, layout-engine runs and whole-figure tight-bbox fits."""
    from matplotlib.figure import Figure
    from matplotlib.layout_engine import ConstrainedLayoutEngine

    # the module, not the package's function of the same name
    loop_response = importlib.import_module("eidmrc_toolbox.loop_response")

    calls = {"loop_shape": 0, "layout": 0, "figure_tightbbox": 0}

    def counted(key, fn):
        def wrapper(*args, **kwargs):
            calls[key] += 1
            return fn(*args, **kwargs)

        return wrapper

    # reproduce imports loop_shape from its module on use
    monkeypatch.setattr(
        loop_response, "loop_shape", counted("loop_shape", loop_response.loop_shape)
    )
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
    # serial: the counters see only this process (tests/test_cli.py runs the default)
    reproduce_f18(tmp_path, gains="all", quick=True, progress=lines.append, parallel=False)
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
    assert set(phases) == {
        "design",
        "sdo",
        "simulations",
        "figures",
        "spectrum",
        "margins",
        "total",
    }
    assert all(t > 0 for t in phases.values())


needs_fork = pytest.mark.skipif(not hasattr(os, "fork"), reason="os.fork is not available")

_TIMINGS = ("wall_time_s", "timings", "solve_time", "time")  # the only keys that may differ


def _numbers(tree, path=""):
    """Every leaf of a summary but the timings, as {path: value}."""
    if isinstance(tree, dict):
        return {
            k2: v2
            for k, v in tree.items()
            if k not in _TIMINGS
            for k2, v2 in _numbers(v, f"{path}/{k}").items()
        }
    if isinstance(tree, list):
        return {
            k2: v2 for i, v in enumerate(tree) for k2, v2 in _numbers(v, f"{path}[{i}]").items()
        }
    return {path: tree}


@needs_fork
def test_the_parallel_and_the_serial_run_give_the_same_summary_and_figures(tmp_path):
    runs = {}
    for mode in ("parallel", "serial"):
        reproduce_f18(tmp_path / mode, gains="all", quick=True, parallel=mode == "parallel")
        runs[mode] = json.loads((tmp_path / mode / "summary.json").read_text())
    a, b = _numbers(runs["parallel"]), _numbers(runs["serial"])
    assert a.keys() == b.keys() and len(a) > 300
    for key, value in a.items():
        if isinstance(value, float):
            assert value == pytest.approx(b[key], rel=1e-12, abs=0), key
        else:
            assert value == b[key], key
    for fig in runs["serial"]["gain_sets"]["margin"]["figures"]:  # the same pixels, byte for byte
        assert (tmp_path / "parallel" / fig).read_bytes() == (
            tmp_path / "serial" / fig
        ).read_bytes()


@needs_fork
def test_helper_runs_tasks_in_another_process_and_forks_the_fork_tasks():
    clock = _PhaseClock()
    with _Helper(clock) as helper:
        assert helper.forked
        here = helper.submit("a", os.getpid)
        forked = [helper.submit("b", os.getpid, fork=True) for _ in range(2)]
        value = helper.submit("a", operator.add, 2, 3)
        pids = [helper.result(n) for n in (here, *forked)]
        assert helper.result(value) == 5
        helper.finish()
    assert len(set(pids)) == 3 and os.getpid() not in pids
    assert set(clock.seconds) == {"a", "b"}


@needs_fork
def test_a_failing_task_raises_its_error_here_with_the_childs_traceback(tmp_path, capfd):
    with _Helper(_PhaseClock()) as helper:
        bad = helper.submit("a", math.sqrt, -1.0)
        toolbox_error = helper.submit("a", as_positive_scalar, "dt", -1.0)
        good = helper.submit("a", operator.mul, 6, 7)
        with pytest.raises(ValueError, match="math domain error") as info:
            helper.result(bad)
        assert isinstance(info.value.__cause__, _RemoteTraceback)
        assert "Traceback" in str(info.value.__cause__)
        with pytest.raises(InputError, match="dt"):
            helper.result(toolbox_error)
        assert helper.result(good) == 42  # the helper goes on after a failed task
    err = capfd.readouterr().err
    assert "math domain error" in err  # an unexpected error's traceback, printed by the child
    assert "as_positive_scalar" not in err  # the toolbox's own errors: reported by the caller
    with pytest.raises(ValueError), _Helper(_PhaseClock()) as helper:  # finish() raises it too
        helper.submit("a", math.sqrt, -1.0, fork=True)
        helper.finish()


@needs_fork
def test_a_process_that_dies_without_a_result_is_an_error_with_its_status():
    with pytest.raises(RuntimeError, match="exit status 3"), _Helper(_PhaseClock()) as helper:
        helper.result(helper.submit("a", os._exit, 3))  # the helper itself
    with pytest.raises(RuntimeError, match="exit status 4"), _Helper(_PhaseClock()) as helper:
        helper.submit("a", os._exit, 4, fork=True)  # a child of the helper
        helper.finish()


def test_tasks_run_here_when_disabled_or_other_threads_run():
    stop = threading.Event()
    worker = threading.Thread(target=stop.wait)
    worker.start()
    try:
        with _Helper(_PhaseClock()) as helper:
            assert not helper.forked
            assert helper.result(helper.submit("a", os.getpid, fork=True)) == os.getpid()
    finally:
        stop.set()
        worker.join()
    clock = _PhaseClock()
    with _Helper(clock, enabled=False) as helper:
        n = helper.submit("a", os.getpid)
        helper.finish()
        assert helper.result(n) == os.getpid()
    assert set(clock.seconds) == {"a"}


def _live_members(group: int) -> list[int]:
    """The processes of a process group that have not ended (Linux /proc; zombies excluded)."""
    live = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[2]) == group and fields[0] != "Z":
                live.append(int(entry))
    return live


@needs_fork
@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs Linux /proc")
def test_an_interrupted_run_ends_the_helper_and_its_children():
    with pytest.raises(KeyboardInterrupt), _Helper(_PhaseClock()) as helper:
        helper.submit("a", time.sleep, 60, fork=True)
        helper.submit("a", time.sleep, 60, fork=True)
        group = helper.result(helper.submit("a", os.getpid))
        for _ in range(250):  # the helper, its forker and the forker's two children
            if len(_live_members(group)) == 4:
                break
            time.sleep(0.02)
        assert len(_live_members(group)) == 4
        raise KeyboardInterrupt
    for _ in range(50):  # SIGTERM is delivered at once; allow the children a moment to end
        if not _live_members(group):
            break
        time.sleep(0.02)
    assert _live_members(group) == []
    with pytest.raises(ProcessLookupError):  # the helper is reaped
        os.kill(group, 0)
