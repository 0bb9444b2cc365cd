"""The SDO baseline: structure, analytic steady states, and the paper's comparison (Fig. 7)."""

import dataclasses

import numpy as np
import pytest

from eidmrc_toolbox import (
    MRC,
    DimensionError,
    EIDFilter,
    InputError,
    Scenario,
    SDOParameters,
    StochasticPlant,
)
from eidmrc_toolbox.integrators import linear_coupling_matrix
from eidmrc_toolbox.sdo import sdo_system, simulate_sdo
from eidmrc_toolbox.signals import Ramp, Stack
from eidmrc_toolbox.simulate import simulate


def constant_disturbance(values, start=0.0):
    """``wd = values`` for ``t > start`` (a pulse of slope zero)."""
    return Stack(tuple(Ramp(0.0, start=start, offset=v) for v in values))


def test_parameters_check_mutual_shapes():
    good = dict(
        K=np.zeros((2, 3)),
        L=np.zeros((4, 3)),
        G=-np.eye(4),
        H2=np.eye(4),
        V=np.zeros((2, 4)),
        H1=np.eye(2),
    )
    assert SDOParameters(**good).order == 4
    for key, bad in (
        ("L", np.zeros((3, 3))),
        ("V", np.zeros((2, 3))),
        ("H2", np.eye(3)),
        ("G", np.zeros((4, 3))),
    ):
        with pytest.raises(DimensionError) as err:
            SDOParameters(**{**good, key: bad})
        assert err.value.argument == key
    with pytest.raises(InputError) as err:
        SDOParameters(**good, gamma=-1.0)
    assert err.value.argument == "gamma"


def test_paper_sdo_loop_factorises_into_regulator_and_estimator(f18_example):
    """eig(M) = eig(A + H + B1 K) ∪ eig(G + L B1 V): separation of the DOBC loop."""
    ex, sdo = f18_example, f18_example.sdo
    M = sdo_system(ex, sdo).M
    H = linear_coupling_matrix(ex.plant.nonlinearity, 2)
    expected = np.concatenate(
        [
            np.linalg.eigvals(ex.plant.A + H + ex.plant.B1 @ sdo.K),
            np.linalg.eigvals(sdo.error_matrix(ex.plant)),
        ]
    )
    np.testing.assert_allclose(
        np.sort(np.linalg.eigvals(M).real), np.sort(expected.real), rtol=1e-7
    )
    assert np.all(expected.real < 0)
    # docs/paper_notes.md: the SDO comparison has eigenvalues near -1.2e5
    assert np.sort(expected.real)[0] == pytest.approx(-1.2e5, rel=0.05)


def test_paper_sdo_estimate_of_a_constant_disturbance_matches_the_static_map(f18_example):
    """d_hat(inf) = V (G + L B1 V)^{-1} L B1 d; the paper's L hardly sees d2."""
    ex, sdo = f18_example, f18_example.sdo
    d = np.array([3.0, -2.0])
    sc = dataclasses.replace(ex, disturbance=constant_disturbance(d), t_final=6.0)
    res = simulate_sdo(sc, sdo, dt=1e-3, noise=False, record_every=100)
    B1 = ex.plant.B1
    static = sdo.V @ np.linalg.solve(sdo.error_matrix(ex.plant), sdo.L @ B1)
    np.testing.assert_allclose(res.d_hat[-1, 0], static @ d, rtol=1e-6)
    assert abs(static[1, 1]) < 0.01  # d2 is essentially not estimated


def test_well_conditioned_sdo_recovers_a_model_disturbance_exactly():
    """G = 0 (constant model), L B1 V Hurwitz: d_hat -> d with no bias (noise-free)."""
    plant = StochasticPlant(A=[[0.0, 1.0], [-2.0, -1.0]], B1=np.eye(2), C=np.eye(2))
    sc = Scenario(
        plant=plant,
        mrc=MRC(1.0, [5.0, 5.0]),
        eid=EIDFilter.first_order([9.0, 9.0]),
        disturbance=constant_disturbance([1.5, -0.5]),
        x0=[0.2, 0.0],
        t_final=4.0,
    )
    sdo = SDOParameters(
        K=-3 * np.eye(2),
        L=-8 * np.eye(2),
        G=np.zeros((2, 2)),
        H2=np.eye(2),
        V=np.eye(2),
        H1=np.eye(2),
    )
    res = simulate_sdo(sc, sdo, dt=1e-3, noise=False, record_every=100)
    np.testing.assert_allclose(res.d_hat[-1, 0], [1.5, -0.5], atol=1e-10)
    np.testing.assert_allclose(res.d_hat[0, 0], 0.0, atol=1e-15)  # starts with no estimate


def test_sdo_signals_obey_the_controller_equations(f18_example):
    ex, sdo = f18_example, f18_example.sdo
    res = simulate_sdo(ex, sdo, dt=1e-4, t_final=0.5, n_paths=2, seed=3, record_every=10)
    np.testing.assert_allclose(res.d_hat, res.xi_hat @ sdo.V.T, atol=1e-9)
    np.testing.assert_allclose(res.u, res.x @ sdo.K.T - res.d_hat, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(res.e, res.r - res.x, atol=1e-12)
    assert res.x.shape == (res.t.size, 2, 2) and res.method == "exponential"


def test_eid_estimates_the_paper_disturbance_better_than_the_sdo(f18_example):
    """Fig. 7. Measured RMS of (estimate - d) on [35, 45), dt = 5e-4, seed 7, one path:
    EID ye 1.32 / 0.61, EID w_hat 0.19 / 0.20, SDO d_hat 4.87 / 24.8 (d2 barely estimated)."""
    ex = f18_example
    eid = simulate(ex, ex.paper_gains, dt=5e-4, seed=7)
    sdo = simulate_sdo(ex, ex.sdo, dt=5e-4, seed=7)
    mask = eid.window_mask((35.0, 45.0))
    np.testing.assert_array_equal(mask, sdo.window_mask((35.0, 45.0)))

    def rms(est, truth):
        return np.sqrt(((est - truth)[mask, 0] ** 2).mean(axis=0))

    err_ye, err_w = rms(eid.ye, eid.d_eq), rms(eid.w_hat, eid.d_eq)
    err_sdo = rms(sdo.d_hat, sdo.d_eq)
    assert np.all(err_ye < err_sdo) and np.all(err_w < err_sdo)
    assert err_sdo[1] > 10 and err_ye[1] < 2 and np.all(err_w < 1)


def test_simulate_sdo_validation(f18_example):
    ex = f18_example
    with pytest.raises(InputError) as err:
        simulate_sdo(ex, ex.paper_gains, dt=1e-3)
    assert err.value.argument == "sdo"
    with pytest.raises(InputError) as err:
        simulate_sdo(ex.plant, ex.sdo, dt=1e-3)
    assert err.value.argument == "scenario"
    wide = dataclasses.replace(ex.sdo, K=np.zeros((2, 3)), L=np.zeros((2, 3)))
    with pytest.raises(DimensionError) as err:
        simulate_sdo(ex, wide, dt=1e-3)
    assert err.value.argument == "K"
    with pytest.raises(InputError) as err:  # SDO loop eigenvalue -1.2e5: EM needs dt < 1.6e-5
        simulate_sdo(ex, ex.sdo, dt=2e-5, t_final=0.01, method="euler")
    assert err.value.argument == "dt"


@pytest.mark.parametrize("dt", [1e-5, 2e-5])
def test_sdo_loop_moments_match_the_moment_ode(dt, moments, f18_example):
    """The SDO loop (no delay: a linear SDE throughout), mean and covariance of x, 3000 paths.

    At t = 3, 10 and 20 ms (x decays at -488 1/s, a millionfold by t = 30 ms)
    against the moment ODE. Its -1.2e5 mode has |λ| dt = 1.2 and 2.5 (Euler-Maruyama
    is unstable beyond 1.6e-5); the noise coefficient S x frozen over a step
    overestimates the injected variance by e^{2 488 dt} - 1 = 1 % and 2 % here
    (10 % at dt = 1e-4: the transient of x must be resolved, weak order 1).
    """
    ex, times = f18_example, (0.003, 0.01, 0.02)
    mean, cov = moments.exact_moments(sdo_system(ex, ex.sdo), times)
    res = simulate_sdo(
        ex, ex.sdo, dt=dt, t_final=0.02, n_paths=3000, seed=12, record_every=round(1e-3 / dt)
    )
    n = ex.plant.n
    for t, m, C in zip(times, mean, cov, strict=True):
        j = int(np.argmin(np.abs(res.t - t)))
        z_mean, z_cov = moments.moment_z_scores(res.x[j], m[:n], C[:n, :n])
        assert np.abs(z_mean).max() < 4.5 and np.abs(z_cov).max() < 4.5, (t, z_mean, z_cov)
