"""Divergence detection: a ConvergenceError with the time and the path, never inf statistics."""

import numpy as np
import pytest

from eidmrc_toolbox import MRC, ConvergenceError, EIDFilter, Gains, Scenario, StochasticPlant
from eidmrc_toolbox.divergence import DIVERGENCE_BOUND, CheckedNonlinearity, check_block
from eidmrc_toolbox.simulate import simulate, simulate_ensemble


def _unstable_by_gain(nonlinearity=None):
    """A + B1 Ko = 8 I with a non-diagonal A and B1: xo(t) = e^{8t} xo0 exactly (L = Km = 0)."""
    A = np.array([[-1.0, 2.0], [-3.0, -0.5]])
    B1 = np.array([[1.0, 0.3], [-0.2, 2.0]])
    plant = StochasticPlant(A=A, B1=B1, C=np.eye(2), nonlinearity=nonlinearity)
    sc = Scenario(
        plant=plant,
        mrc=MRC(period=1.0, cutoff=5.0, channels=2),
        eid=EIDFilter.first_order([10.0, 10.0]),
        x0=[0.0, 0.0],
        xo0=[1.0, 0.5],
        t_final=60.0,
    )
    Ko = np.linalg.solve(B1, 8.0 * np.eye(2) - A)
    return sc, Gains(Ko=Ko, Km=np.zeros((2, 2)), L=np.zeros((2, 2)))


def _time_in(message):
    return float(message.split("t = ")[1].split(" s")[0])


def test_issue_11_unstable_single_path_raises_with_time_and_path():
    sc, gains = _unstable_by_gain()
    with pytest.raises(ConvergenceError, match="path 0") as info:
        simulate(sc, gains, dt=1e-2, eid=False, noise=False)
    # xo[0] = e^{8t} leaves the bound at ln(1e100) / 8 = 28.78 s; x follows within a step or two
    assert _time_in(str(info.value)) == pytest.approx(np.log(DIVERGENCE_BOUND) / 8.0, abs=0.05)


def test_issue_11_unstable_ensemble_never_returns_inf_statistics():
    sc, gains = _unstable_by_gain()
    with pytest.raises(ConvergenceError, match="diverged") as info:
        simulate_ensemble(
            sc, gains, dt=1e-2, n_paths=6, seed=2, chunk_size=4, windows=[(50.0, 60.0)]
        )
    assert "path " in str(info.value)
    assert _time_in(str(info.value)) < 30.0


def test_the_path_reported_is_the_first_bad_one_of_the_whole_run():
    Z = np.ones((4, 3, 5))
    Z[2:, 1, 3] = np.inf
    with pytest.raises(ConvergenceError, match=r"path 13 is NaN or inf at t = 0\.2 s"):
        check_block(Z, n0=0, dt=0.1, first_path=10)
    Z[2:, 1, 3] = 2 * DIVERGENCE_BOUND
    with pytest.raises(ConvergenceError, match="beyond 1e"):
        check_block(Z, n0=0, dt=0.1)
    check_block(np.ones((2, 3, 1)), n0=0, dt=0.1)


def _nan_after(t, x):
    return np.full_like(x, np.nan) if t > 0.3 else 0.0 * x


def test_issue_11_nan_from_the_nonlinearity_is_named_as_such():
    sc, gains = _unstable_by_gain(nonlinearity=_nan_after)
    with pytest.raises(ConvergenceError, match="nonlinearity returned NaN") as info:
        simulate(sc, gains, t_final=1.0, dt=1e-2, noise=False)
    assert 0.3 < _time_in(str(info.value)) <= 0.31 + 1e-9
    assert "loop is unstable" not in str(info.value)
    from eidmrc_toolbox.examples import f18
    from eidmrc_toolbox.sdo import simulate_sdo

    ex = f18(t_final=1.0)
    ex = Scenario(
        plant=StochasticPlant(A=ex.plant.A, B1=ex.plant.B1, C=ex.plant.C, nonlinearity=_nan_after),
        mrc=ex.mrc,
        eid=ex.eid,
        t_final=1.0,
    )
    with pytest.raises(ConvergenceError, match="nonlinearity returned NaN"):
        simulate_sdo(ex, f18().sdo, dt=1e-3, noise=False)
    checked = CheckedNonlinearity(lambda t, x: 2 * x)
    np.testing.assert_array_equal(checked(0.0, np.ones((3, 2))), 2 * np.ones((3, 2)))
