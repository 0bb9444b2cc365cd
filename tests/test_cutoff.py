"""Cutoff selection: bisection on the scale of wm with one compiled (DPP) problem."""

import numpy as np
import pytest

from eidmrc_toolbox import InfeasibleDesignError, InputError
from eidmrc_toolbox.design.cutoff import select_cutoff, sweep_cutoff
from eidmrc_toolbox.design.designer import design_eid_mrc
from eidmrc_toolbox.design.options import DesignOptions
from eidmrc_toolbox.design.problem import build_problem

KW = dict(gain_bound=100.0, decay_rate=1e-3)


@pytest.fixture(scope="module")
def selection(f18_example):
    ex = f18_example
    return select_cutoff(ex.plant, ex.mrc, ex.eid, scales=(0.01, 1.0), tol=0.02, **KW)


def test_selected_cutoff_is_verified_and_bracketed(selection, f18_example):
    sel, ex = selection, f18_example
    assert sel.design.success
    lo, hi = sel.bracket
    assert lo == sel.scale and hi / lo <= 1.02 + 1e-12
    np.testing.assert_allclose(sel.mrc.wm, sel.scale * ex.mrc.wm)
    norms = [np.linalg.norm(K, 2) for K in (sel.design.Ko, sel.design.Km, sel.design.L)]
    assert max(norms) <= 100.0 * (1 + 1e-6)
    by_scale = {p.scale: p.feasible for p in sel.history}
    assert by_scale[lo] and not by_scale[hi]
    # every feasible probe lies below every infeasible one (monotone in the scale)
    feas = [p.scale for p in sel.history if p.feasible]
    infeas = [p.scale for p in sel.history if not p.feasible]
    assert max(feas) < min(infeas)
    # the bisection needs log2(log(100) / log(1.02)) ~ 8 probes after the two ends
    assert len(sel.history) <= 12


def test_selection_agrees_with_fresh_designs(selection, f18_example):
    """The compiled problem re-solved at s matches a design built from scratch at s."""
    ex, (lo, hi) = f18_example, selection.bracket
    assert design_eid_mrc(ex.plant, ex.mrc.with_cutoff_scale(lo), ex.eid, **KW).success
    with pytest.raises(InfeasibleDesignError):
        design_eid_mrc(ex.plant, ex.mrc.with_cutoff_scale(hi * 1.05), ex.eid, **KW)


def test_problem_is_dpp_and_sweep_reuses_it(f18_example):
    ex = f18_example
    opts = DesignOptions(**KW)
    assert build_problem(ex.plant, ex.mrc, ex.eid, opts, parametric=True).problem.is_dpp()
    sw = sweep_cutoff(ex.plant, ex.mrc, ex.eid, np.geomspace(0.05, 1.0, 6), **KW)
    assert sw.scales.shape == (6,)
    feasible = sw.feasible
    assert feasible[0] and not feasible[-1]
    assert np.all(np.diff(feasible.astype(int)) <= 0)  # one switch from feasible to not
    assert np.all(sw.solve_times > 0) and np.all(sw.wall_times >= sw.solve_times)


def test_unconstrained_design_is_feasible_at_the_top(f18_example):
    ex = f18_example
    sel = select_cutoff(ex.plant, ex.mrc, ex.eid, scales=(0.5, 1.0))
    assert sel.scale == 1.0 and sel.bracket == (1.0, None) and len(sel.history) == 1


def test_infeasible_everywhere_raises(f18_example):
    ex = f18_example
    with pytest.raises(InfeasibleDesignError) as err:
        select_cutoff(ex.plant, ex.mrc, ex.eid, scales=(0.5, 1.0), gain_bound=1.0, decay_rate=0.01)
    assert "scales[0]" in err.value.hint


@pytest.mark.parametrize(
    ("kw", "argument"),
    [
        (dict(scales=(1.0, 0.5)), "scales"),
        (dict(scales=(0.0, 1.0)), "scales"),
        (dict(scales="ab"), "scales"),
        (dict(scales=(0.1, 0.5, 1.0)), "scales"),
        (dict(scales=(True, 2.0)), "scales"),
        (dict(scales=(0.1, float("inf"))), "scales"),
        (dict(gain_bound=(1.0, 2.0)), "gain_bound"),
        (dict(verify="no"), "verify"),
        (dict(tol=0.0), "tol"),
        (dict(tol=1e-17), "tol"),  # 1 + tol rounds to 1: the bisection would never end
        (dict(objective="min_gain"), "objective"),
        (dict(colour="red"), "colour"),
    ],
)
def test_bad_arguments(f18_example, kw, argument):
    ex = f18_example
    with pytest.raises(InputError) as err:
        select_cutoff(ex.plant, ex.mrc, ex.eid, **kw)
    assert err.value.argument == argument


@pytest.mark.parametrize(
    "scales", [[0.5, -1.0], "a", [], [[0.1, 0.2], [0.3, 0.4]], [0.1, float("nan")], None]
)
def test_sweep_rejects_bad_scales(f18_example, scales):
    ex = f18_example
    with pytest.raises(InputError) as err:
        sweep_cutoff(ex.plant, ex.mrc, ex.eid, scales)
    assert err.value.argument == "scales"


def test_selection_checks_the_loop_with_a_linear_hf(selection, f18_example):
    """The final verification covers the plant's Hf = 0.1 x1 (F-18), like design_eid_mrc."""
    v = selection.design.verification
    assert v.hf_model == "linear" and v.hf_loop.delay_independent
