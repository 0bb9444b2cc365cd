"""Riccati synthesis: the gains solve the Riccati equations (checked with scipy) and keep
the EID-MRC structure; the loop at the plant input inherits the LQR margins."""

import numpy as np
import pytest
import scipy.linalg as sla

from eidmrc_toolbox import MRC, EIDFilter, InputError, StochasticPlant
from eidmrc_toolbox.loop_response import input_gain_loop, loop_shape
from eidmrc_toolbox.riccati import riccati_gains
from eidmrc_toolbox.spectrum import delay_independent_check_matrices, delay_spectrum_matrices


def test_f18_gains_solve_the_care_and_place_the_observer(f18_example):
    ex = f18_example
    des = riccati_gains(ex.plant, ex.mrc, ex.eid, bandwidth=500.0, observer_speed=2e4)
    A, B1 = np.asarray(ex.plant.A), np.asarray(ex.plant.B1)
    X = sla.solve_continuous_are(A, B1, des.Q, des.R)
    np.testing.assert_allclose(des.K, np.linalg.solve(des.R, B1.T @ X), rtol=1e-8)
    np.testing.assert_allclose(des.gains.Km, des.K)  # u = K e: LQR on the tracking error
    np.testing.assert_allclose(des.gains.Ko, 0 * des.K, atol=1e-9 * np.abs(des.K).max())
    np.testing.assert_allclose(np.sort(des.observer_poles.real), [-2e4, -2e4], rtol=1e-9)
    # R = (sigma_min(B1) / wc)^2 I: the weakest input direction closes near wc
    assert des.R[0, 0] == pytest.approx((np.linalg.svd(B1, compute_uv=False)[-1] / 500.0) ** 2)
    assert np.abs(des.state_poles).min() == pytest.approx(500.0, rel=0.05)


def test_output_tracking_with_a_kalman_observer_on_a_tall_plant(rng):
    """3 states, 2 inputs, 2 outputs: Km is the DC inverse, so r -> C x has unit static gain."""
    A = np.array([[-1.0, 2.0, 0.0], [0.0, -2.0, 1.0], [0.5, 0.0, 0.3]])
    B1 = np.array([[1.0, 0.0], [0.2, 1.0], [0.5, -0.7]])
    C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    plant = StochasticPlant(A, B1, C)
    mrc, eid = MRC(1.0, [20.0, 20.0]), EIDFilter.first_order([30.0, 30.0])
    des = riccati_gains(plant, mrc, eid, tracking="output", observer="kalman")
    g = des.gains
    Acl = A + B1 @ (g.Ko - g.Km @ C)
    np.testing.assert_allclose(Acl, A - B1 @ des.K, atol=1e-10)
    dc = C @ np.linalg.solve(-Acl, B1 @ g.Km)
    np.testing.assert_allclose(dc, np.eye(2), atol=1e-9)
    assert np.all(des.observer_poles.real < 0) and np.all(des.state_poles.real < 0)
    with pytest.raises(InputError, match="observer"):
        riccati_gains(plant, mrc, eid, tracking="output", observer="fast")


def test_scalar_loop_has_lqr_like_input_margins():
    """x' = x + u with a slow MRC: the loop at the input keeps the LQR's 60-degree margin."""
    plant = StochasticPlant([[1.0]], [[1.0]], [[1.0]])
    mrc, eid = MRC(2.0, 2.0), EIDFilter.first_order(3.0)
    des = riccati_gains(plant, mrc, eid, bandwidth=50.0, observer_speed=5000.0)
    ls = loop_shape(plant, mrc, eid, des.gains)
    assert ls.channels[0].phase_margin > 50 and ls.disk_margin > 0.8


def test_bad_arguments(f18_example):
    ex = f18_example
    with pytest.raises(InputError, match="observer"):
        riccati_gains(ex.plant, ex.mrc, ex.eid, observer="luenberger")
    with pytest.raises(InputError, match="bandwidth"):
        riccati_gains(ex.plant, ex.mrc, ex.eid, bandwidth=-1.0)
    with pytest.raises(InputError, match="input_weight"):
        riccati_gains(ex.plant, ex.mrc, ex.eid, input_weight=[[1.0, 2.0], [0.0, 1.0]])
    with pytest.raises(InputError, match="decay_rate"):
        riccati_gains(ex.plant, ex.mrc, ex.eid, decay_rate=-1.0)
    with pytest.raises(InputError, match="plant"):
        riccati_gains("plant", ex.mrc, ex.eid)


@pytest.fixture(scope="module")
def f18_margin_aware(f18_example):
    ex = f18_example
    return riccati_gains(ex.plant, ex.mrc, ex.eid).gains


def test_f18_default_design_has_unit_disk_margin_and_survives_actuator_gains(
    f18_example, f18_margin_aware
):
    """Done-when of issue 9 (margins part): disk margin >= 1 and, in the delay system itself,
    stability for every delay with actuator gains 0.5 .. 2 on each channel."""
    ex, g = f18_example, f18_margin_aware
    ls = loop_shape(ex.plant, ex.mrc, ex.eid, g)
    assert ls.disk_margin >= 1.0
    lo, hi = ls.disk_gain_margin
    assert lo < 0.5 and hi > 2.0  # what the disk guarantees, checked directly below
    for k0 in (0.5, 0.8, 1.25, 2.0):
        for k1 in (0.5, 1.0, 2.0):
            A, Ad = input_gain_loop(ex.plant, ex.mrc, ex.eid, g, [k0, k1])
            assert delay_independent_check_matrices(A, Ad).stable_for_all_delays
    A, Ad = input_gain_loop(ex.plant, ex.mrc, ex.eid, g, [2.0, 0.5])
    assert delay_spectrum_matrices(A, Ad, ex.mrc.period, count=4).abscissa < 0


def test_f18_default_design_tracks_better_than_the_lmi_design(f18_example, f18_margin_aware):
    """RMS tracking error on [35, 45) (the disturbance ramps): per channel no worse."""
    from eidmrc_toolbox import simulate
    from eidmrc_toolbox.design import design_eid_mrc

    ex = f18_example
    lmi = design_eid_mrc(ex.plant, ex.mrc, ex.eid).gains
    rms = [
        simulate(ex, g, t_final=45.0, dt=2e-4, seed=2019).rms((35.0, 45.0), "e").ravel()
        for g in (lmi, f18_margin_aware)
    ]
    assert np.all(rms[1] <= rms[0])
