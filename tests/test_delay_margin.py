"""Delay margins: closed forms, a stability-switch example checked by the delay spectrum."""

import types

import numpy as np
import pytest

from eidmrc_toolbox import MRC, EIDFilter, Gains, InputError, StochasticPlant, closed_loop
from eidmrc_toolbox.delay_margin import delay_margins, delay_margins_matrices, period_margin
from eidmrc_toolbox.loop_response import input_gain_loop
from eidmrc_toolbox.spectrum import delay_spectrum_matrices


@pytest.mark.parametrize(("a", "b"), [(1.0, 2.0), (0.5, 30.0), (-0.5, 1.0), (-4.9, 5.0)])
def test_scalar_closed_form(a, b):
    """x' = -a x - b x(t - tau), b > |a|: w = sqrt(b^2 - a^2), tau* = acos(-a/b) / w."""
    w = np.sqrt(b * b - a * a)
    first = np.arccos(-a / b) / w
    dm = delay_margins_matrices([[-a]], [[-b]], tau_max=first + 5 * np.pi / w)
    (c,) = dm.crossings
    assert c.frequency == pytest.approx(w, rel=1e-12)
    np.testing.assert_allclose(c.delays, first + 2 * np.pi * np.arange(c.delays.size) / w)
    assert c.delays.size == 3 and np.all(c.directions == 1)
    assert dm.delay_margin == pytest.approx(first, rel=1e-12)
    assert dm.stable_intervals == ((0.0, pytest.approx(first, rel=1e-12)),)
    np.testing.assert_array_equal(dm.unstable_counts, [0, 2, 4, 6])


@pytest.mark.parametrize(("a", "b"), [(2.0, 1.0), (3.0, -2.9)])
def test_scalar_delay_independent(a, b):
    dm = delay_margins_matrices([[-a]], [[-b]])
    assert dm.delay_independent and dm.delay_margin == np.inf and not dm.crossings


def test_unstable_at_zero_delay():
    dm = delay_margins_matrices([[1.0]], [[-0.5]])  # a + b = -0.5 < 0
    assert dm.unstable_at_zero == 1 and dm.delay_margin == 0.0 and not dm.is_stable(0.0)


# y'' + a y' + b y + c y(t - tau) = 0: two crossing frequencies whose delays interleave
SWITCHING = (np.array([[0.0, 1.0], [-2.25, -0.5]]), np.array([[0.0, 0.0], [-1.3, 0.0]]))


def test_stability_switches_agree_with_the_delay_spectrum():
    A, Ad = SWITCHING
    dm = delay_margins_matrices(A, Ad, tau_max=8.0)
    # closed form of the crossing frequencies: |b - w^2|^2 + a^2 w^2 = c^2 (a quadratic in w^2)
    a, b, c = 0.5, 2.25, 1.3
    w2 = np.roots([1.0, a * a - 2 * b, b * b - c * c])
    np.testing.assert_allclose([x.frequency for x in dm.crossings], np.sort(np.sqrt(w2)))
    fast, slow = dm.crossings[1], dm.crossings[0]
    assert np.all(fast.directions == 1) and np.all(slow.directions == -1)
    assert len(dm.stable_intervals) >= 2
    (lo0, hi0), (lo1, hi1) = dm.stable_intervals[:2]
    assert lo0 == 0.0 and hi0 < lo1 < hi1
    # sample every piece between breakpoints: the rightmost root says stable or not
    edges = np.r_[0.0, dm.breakpoints, dm.tau_max]
    for lo, hi, count in zip(edges[:-1], edges[1:], dm.unstable_counts, strict=True):
        tau = 0.5 * (lo + hi)
        sp = delay_spectrum_matrices(A, Ad, tau, count=8)
        assert int(np.sum(sp.roots.real > 0)) == count
        assert dm.is_stable(tau) == (sp.abscissa < 0)
    # on a breakpoint there is a root on the axis at the crossing frequency
    for x in dm.crossings:
        D = 1j * x.frequency * np.eye(2) - A - Ad * np.exp(-1j * x.frequency * x.delays[0])
        assert abs(np.linalg.det(D)) < 1e-10
    assert "stable on" in str(dm)


def test_paper_loop_tolerates_every_period(f18_example):
    ex = f18_example
    pm = period_margin(closed_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains))
    assert pm.stable and (pm.lower, pm.upper) == (0.0, np.inf)


def test_mrc_loop_with_a_weak_actuator_has_a_window_of_periods():
    """A two-channel MRC loop with actuator gain 0.2 on channel 0 (inside its gain margin's
    reach): stable for P in a window away from zero; the delay spectrum agrees at the edges."""
    plant = StochasticPlant([[-1.0, 0.5], [0.2, -2.0]], np.eye(2), np.eye(2))
    spec = (
        plant,
        MRC(0.6, 50.0, channels=2),
        EIDFilter.first_order([10.0, 10.0]),
        Gains(-np.eye(2), 20.0 * np.array([[1.0, 0.2], [0.1, 1.0]]), 3.0 * np.eye(2)),
    )
    A, Ad = input_gain_loop(*spec, [0.2, 1.0])
    pm = period_margin(types.SimpleNamespace(A=A, Ad=Ad, delay=0.6))
    assert pm.stable and 0.1 < pm.lower < 0.6 < pm.upper < 2.0
    lo_rel, hi_rel = pm.relative
    assert lo_rel == pytest.approx(pm.lower / 0.6 - 1) and hi_rel > 0
    for edge, side in ((pm.lower, -1), (pm.upper, 1)):
        inside = delay_spectrum_matrices(A, Ad, edge * (1 - side * 1e-3), count=4)
        outside = delay_spectrum_matrices(A, Ad, edge * (1 + side * 1e-3), count=4)
        assert inside.abscissa < 0 < outside.abscissa


def test_bad_input():
    with pytest.raises(InputError, match="tau_max"):
        delay_margins_matrices([[-1.0]], [[-2.0]], tau_max=-1.0)
    with pytest.raises(InputError, match="cl"):
        delay_margins("loop")
    with pytest.raises(InputError, match="order"):
        delay_margins_matrices(np.eye(41), np.eye(41))
    with pytest.raises(InputError, match="tau"):
        delay_margins_matrices([[-1.0]], [[-2.0]], tau_max=1.0).is_stable(2.0)
