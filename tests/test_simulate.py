"""The time-domain simulator against closed forms, independent integrations and the paper."""

import dataclasses
import io
import itertools
import math
import pickle
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import control
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from eidmrc_toolbox import (
    MRC,
    ConvergenceError,
    DimensionError,
    EIDFilter,
    Gains,
    InputError,
    Scenario,
    StepSizeWarning,
    StochasticPlant,
    closed_loop,
)
from eidmrc_toolbox.divergence import DIVERGENCE_BOUND
from eidmrc_toolbox.ensemble import StderrProgress
from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.integrators import euler_stable_step
from eidmrc_toolbox.signals import Ramp, Sinusoid, Stack
from eidmrc_toolbox.simulate import eid_mrc_system, simulate, simulate_ensemble

F18_WINDOWS = [(10.0, 15.0), (35.0, 45.0), (55.0, 60.0)]


# ------------------------------------------------------------------ helpers --
def scalar_sde_scenario(a, s, x0, t_final):
    """A scalar plant with zero gains: x obeys dx = a x dt + s x dw exactly."""
    plant = StochasticPlant(A=[[a]], B1=[[1.0]], C=[[1.0]], AS=[[s]])
    sc = Scenario(
        plant=plant,
        mrc=MRC(period=0.5, cutoff=5.0),
        eid=EIDFilter(Ae=[[-3.0]], Be=[[1.0]], Ce=[[1.0]]),
        x0=[x0],
        t_final=t_final,
    )
    return sc, Gains(Ko=[[0.0]], Km=[[0.0]], L=[[0.0]])


def hf_sine(t, x):
    """A genuinely nonlinear Hf (module level, hence picklable)."""
    return 0.3 * np.sin(x[..., :1]) * np.array([0.0, 1.0, 0.5])


def three_state_case(nonlinearity=None, tracking="output"):
    """n = 3, m = 1, q = 2: an LQR/observer design with a small MRC gain (stable loop)."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -3.0, -3.0]])
    B1 = np.array([[0.0], [0.0], [1.0]])
    C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    plant = StochasticPlant(A, B1, C, AS=0.05 * np.eye(3), nonlinearity=nonlinearity)
    K, _, _ = control.lqr(A, B1, np.eye(3), 1.0)
    Lt, _, _ = control.lqr(A.T, C.T, np.eye(3), np.eye(2))
    k = 2 if tracking == "output" else 3
    gains = Gains(Ko=-K, Km=np.full((1, k), 0.3), L=Lt.T)
    ref = Stack(tuple(Sinusoid(0.5 - 0.1 * i, 2 * np.pi, phase=i) for i in range(k)))
    sc = Scenario(
        plant=plant,
        mrc=MRC(period=1.0, cutoff=np.linspace(20.0, 10.0, k)),
        eid=EIDFilter(Ae=[[-6.0]], Be=[[5.0]], Ce=[[1.0]]),
        reference=ref,
        disturbance=Sinusoid(0.4, 3.0),
        x0=[0.1, 0.0, 0.0],
        xo0=[0.0, 0.0, 0.0],
        t_final=3.0,
        tracking=tracking,
    )
    return sc, gains


def signal_equation_solution(sc, gains, n_periods, breaks=()):
    """Method of steps on the loop written signal by signal, (7)-(11), with DOP853.

    Independent of the simulator's state-space assembly. Returns x(t) as a callable.
    """
    plant, T, P = sc.plant, sc.T, sc.mrc.period
    n, ne, k = plant.n, sc.eid.order, T.shape[0]
    EL = plant.B1_pinv @ gains.L @ plant.C

    def rhs(prev):
        def f(t, y):
            x, xo, xe, v = np.split(y, np.cumsum([n, n, ne]))
            xm = sc.reference(t) - T @ x + v
            xmd = np.zeros(k) if prev is None or t < P else prev(t - P)
            ue = gains.Km @ xm + gains.Ko @ xo
            u = ue - sc.eid.Ce @ xe
            w_hat = EL @ (x - xo) + ue - u
            dx = plant.A @ x + plant.B1 @ u + plant.B2 @ sc.disturbance(t)
            dx += plant.drift_nonlinearity(t, x)
            dxo = plant.A @ xo + gains.L @ plant.C @ (x - xo) + plant.B1 @ ue
            return np.concatenate(
                [dx, dxo, sc.eid.Ae @ xe + sc.eid.Be @ w_hat, -sc.mrc.wm @ v + sc.mrc.wm @ xmd]
            )

        return f

    y0 = np.concatenate([sc.x0, sc.xo0, np.zeros(ne + k)])
    sols, prev = [], None
    for j in range(n_periods):
        # restart at the input jumps inside the period (``breaks``): no step across a jump
        edges = sorted({j * P, (j + 1) * P, *(b for b in breaks if j * P < b < (j + 1) * P)})
        pieces = []
        for lo, hi in itertools.pairwise(edges):
            piece = solve_ivp(
                rhs(prev), (lo, hi), y0, method="DOP853", rtol=1e-11, atol=1e-13, dense_output=True
            )
            assert piece.success
            pieces.append(piece)
            y0 = piece.y[:, -1]

        def dense(t, pieces=pieces, edges=edges):
            i = int(np.searchsorted(edges, t, side="right")) - 1
            return pieces[min(max(i, 0), len(pieces) - 1)].sol(t)

        sols.append(dense)

        def prev(s, dense=dense):  # xm on the last interval
            return sc.reference(s) - T @ dense(s)[:n] + dense(s)[-k:]

    return lambda t: sols[min(int(t // P + 1e-9), n_periods - 1)](t)[:n]


def psi_method_of_steps(cl, psi0, n_periods):
    """``dpsi = Ahat psi + Bhat psi(t - P)``, psi(s) = 0 for s < 0, with Radau (stiff)."""
    P, sols, prev, y0 = cl.delay, [], None, psi0
    for j in range(n_periods):

        def f(t, y, prev=prev):
            d = cl.A @ y
            return d if prev is None else d + cl.Ad @ prev(t - P)

        sol = solve_ivp(
            f,
            (j * P, (j + 1) * P),
            y0,
            method="Radau",
            rtol=1e-10,
            atol=1e-12,
            dense_output=True,
            jac=cl.A,
        )
        assert sol.success
        sols.append(sol)
        prev, y0 = sol.sol, sol.y[:, -1]
    return lambda t: sols[min(int(t // P + 1e-9), n_periods - 1)].sol(t)


# ---------------------------------------------------------- closed forms --
@pytest.mark.parametrize("method", ["exponential", "exponential-euler", "euler"])
def test_scalar_linear_sde_moments(method):
    """dx = a x dt + s x dw: E x = x0 e^{at}, E x^2 = x0^2 e^{(2a + s^2) t}."""
    a, s, x0, dt, n_paths = -1.0, 0.8, 1.0, 1e-3, 20000
    sc, gains = scalar_sde_scenario(a, s, x0, t_final=1.0)
    res = simulate(sc, gains, dt=dt, n_paths=n_paths, seed=11, method=method, record_every=250)
    x = res.x[:, :, 0]
    np.testing.assert_array_equal(res.xe, 0.0)  # zero gains: the loop does not act
    for j, t in enumerate(res.t):
        if t == 0:
            continue
        steps = round(t / dt)
        if method == "exponential":  # frozen s x over a step: weak order 1
            m1_scheme = x0 * math.exp(a * t)
            growth = math.exp(2 * a * dt) + s**2 * math.expm1(2 * a * dt) / (2 * a)
            m2_scheme = x0**2 * growth**steps
        elif method == "exponential-euler":
            m1_scheme = x0 * math.exp(a * t)
            m2_scheme = x0**2 * (math.exp(2 * a * dt) * (1 + s**2 * dt)) ** steps
        else:
            m1_scheme = x0 * (1 + a * dt) ** steps
            m2_scheme = x0**2 * ((1 + a * dt) ** 2 + s**2 * dt) ** steps
        m1_exact, m2_exact = x0 * math.exp(a * t), x0**2 * math.exp((2 * a + s**2) * t)
        se1 = x[j].std(ddof=1) / math.sqrt(n_paths)
        se2 = (x[j] ** 2).std(ddof=1) / math.sqrt(n_paths)
        assert abs(x[j].mean() - m1_scheme) < 4 * se1
        assert abs((x[j] ** 2).mean() - m2_scheme) < 4 * se2
        # discretisation bias is far below the Monte Carlo error at this dt
        assert abs(m1_scheme - m1_exact) < (0.6 if method == "euler" else 1e-12) * se1
        assert abs(m2_scheme - m2_exact) < 0.6 * se2


def test_noise_free_scalar_is_exact_for_exponential():
    sc, gains = scalar_sde_scenario(-2.0, 0.0, 1.5, t_final=1.0)
    res = simulate(sc, gains, dt=0.02, record_every=1)
    np.testing.assert_allclose(res.x[:, 0, 0], 1.5 * np.exp(-2.0 * res.t), rtol=1e-12)


# --------------------------------------------------- independent integrations --
def test_f18_delay_loop_matches_method_of_steps_on_the_augmented_system():
    """Deterministic F-18 loop (Hf = r = wd = 0) against Ahat/Bhat of closed_loop (Radau).

    psi = [xo, xd, xe, xm] with xm(s) = 0 for s < 0 and xm(0) = -x0.
    Before t = P the only difference is the matrix exponential (exact); the
    stiff initial transient (eigenvalue -5.5e4) echoes through the delay at
    t = P, where the first-order hold of the delayed xm is first-order accurate.
    """
    ex = f18(hf_gain=0.0, t_final=6.0)
    sc = dataclasses.replace(ex, reference=None, disturbance=None)
    cl = closed_loop(sc.plant, sc.mrc, sc.eid, ex.paper_gains)
    psi = psi_method_of_steps(cl, np.concatenate([sc.xo0, sc.x0 - sc.xo0, np.zeros(2), -sc.x0]), 3)
    errors = []
    for dt in (5e-4, 2.5e-4):
        res = simulate(sc, ex.paper_gains, dt=dt, noise=False, record_every=4)
        ref = np.array([psi(t) for t in res.t])
        x_err = np.abs(res.x[:, 0] - ref[:, 0:2] - ref[:, 2:4]).max(axis=1)
        # the echo's hold error is first order: 7.3 dt in x_hat (3.6e-3 and 1.8e-3), 1.2e-4 in xm
        np.testing.assert_allclose(res.x_hat[:, 0], ref[:, 0:2], atol=8 * dt)
        np.testing.assert_allclose(res.xm[:, 0], ref[:, 6:8], atol=2e-4)
        assert x_err[res.t < 1.99].max() < 1e-9  # exact discretisation before the echo
        errors.append(x_err.max())
    assert errors[1] < 2.5e-3
    assert 1.7 < errors[0] / errors[1] < 2.6  # first order at the echo


def test_output_tracking_nonsquare_plant_matches_augmented_system():
    """n = 3, m = 1, q = 2 with output tracking (T = C), r = wd = 0, against closed_loop."""
    sc, gains = three_state_case()
    sc = dataclasses.replace(sc, reference=None, disturbance=None)
    cl = closed_loop(sc.plant, sc.mrc, sc.eid, gains, tracking="output")
    psi0 = np.concatenate([sc.xo0, sc.x0 - sc.xo0, np.zeros(1), -sc.plant.C @ sc.x0])
    psi = psi_method_of_steps(cl, psi0, 3)
    res = simulate(sc, gains, dt=1e-3, noise=False, record_every=10)
    ref = np.array([psi(t) for t in res.t])
    np.testing.assert_allclose(res.x_hat[:, 0], ref[:, 0:3], atol=1e-6)
    np.testing.assert_allclose(res.x[:, 0], ref[:, 0:3] + ref[:, 3:6], atol=1e-6)
    np.testing.assert_allclose(res.xm[:, 0], ref[:, 7:9], atol=5e-6)
    np.testing.assert_allclose(res.e[:, 0], -res.x[:, 0] @ sc.plant.C.T, atol=1e-14)
    assert res.e.shape[2] == res.xm.shape[2] == 2 and res.u.shape[2] == 1


@pytest.mark.parametrize("nonlinearity, expected_order", [(None, 2.0), (hf_sine, 1.0)])
def test_methods_converge_with_their_orders(nonlinearity, expected_order):
    """Errors against an independent solution when halving dt: ratio 4 (order 2) or 2.

    The exponential method is second order with a linear Hf and first order with
    an explicit nonlinear Hf; Euler-Maruyama is first order.
    """
    sc, gains = three_state_case(nonlinearity)
    x_ref = signal_equation_solution(sc, gains, 3)
    errors = {"exponential": [], "euler": []}
    for method, errs in errors.items():
        for dt in (2e-3, 1e-3, 5e-4):
            res = simulate(
                sc, gains, dt=dt, noise=False, method=method, record_every=round(0.05 / dt)
            )
            ref = np.array([x_ref(t) for t in res.t])
            errs.append(np.abs(res.x[:, 0] - ref).max())
    ratio_exp = np.array(errors["exponential"][:-1]) / errors["exponential"][1:]
    ratio_em = np.array(errors["euler"][:-1]) / errors["euler"][1:]
    np.testing.assert_allclose(ratio_exp, 2**expected_order, rtol=0.08)
    np.testing.assert_allclose(ratio_em, 2.0, rtol=0.08)
    assert errors["exponential"][-1] < errors["euler"][-1] / 10


def test_on_grid_input_jumps_converge_at_second_order():
    """Ramps switching on and off on the grid (as F-18's at t = 15, 45): one-sided holds.

    Against DOP853 restarted at the jumps; a hold through g(t_n) instead of
    g(t_n+) would make the error first order.
    """
    sc, gains = three_state_case()
    ramp = Stack((Ramp(0.8, 0.5, 1.5, offset=0.3),))
    sc = dataclasses.replace(sc, disturbance=ramp)
    x_ref = signal_equation_solution(sc, gains, 3, breaks=(0.5, 1.5))
    errors = []
    for dt in (2e-3, 1e-3, 5e-4):
        res = simulate(sc, gains, dt=dt, noise=False, record_every=round(0.05 / dt))
        errors.append(np.abs(res.x[:, 0] - np.array([x_ref(t) for t in res.t])).max())
    np.testing.assert_allclose(np.array(errors[:-1]) / errors[1:], 4.0, rtol=0.1)


@pytest.mark.parametrize("t_jump", [0.3, 0.3001])
def test_step_input_against_the_analytic_solution(t_jump):
    """dx = a x dt + wd(t) dt with a unit step at t_jump: x = x0 e^{at} + (e^{a(t-t_jump)} - 1)/a.

    On the grid the one-sided hold is exact. A jump at the fraction θ of a step
    is held as a ramp across the step: the input integral is off by
    (θ - 1/2) dt, the error of x right after the step (first order).
    """
    a, x0 = -4.0, 0.5
    sc, gains = scalar_sde_scenario(a, 0.0, x0, t_final=1.0)
    sc = dataclasses.replace(sc, disturbance=Ramp(0.0, t_jump, 10.0, offset=1.0))
    for dt in (1e-3, 5e-4):
        res = simulate(sc, gains, dt=dt, record_every=1)
        t = res.t
        exact = x0 * np.exp(a * t) + np.where(t > t_jump, np.expm1(a * (t - t_jump)) / a, 0.0)
        error = np.abs(res.x[:, 0, 0] - exact).max()
        theta = t_jump / dt - math.floor(t_jump / dt + 1e-9)
        if theta < 1e-6:
            assert error < 1e-12
        else:
            assert error == pytest.approx(abs(theta - 0.5) * dt, rel=0.02)


@pytest.mark.parametrize("dt, times", [(1e-4, (0.5, 1.0)), (5e-4, (0.5, 1.0, 1.98))])
def test_f18_moments_before_the_delay_line_fills_match_the_moment_ode(dt, times, moments):
    """Mean and covariance of x on [0, P) with the paper's gains, 6000 paths, |z| < 4.5.

    Before t = P the loop is a finite linear SDE: its moments solve linear ODEs
    exactly. The stiff mode (λ ≈ -5.5e4, |λ| dt = 5.5 and 27) must get its
    variance: injecting the noise at the start of the step was 23 % / 32 % low.
    """
    ex = f18()
    mean, cov = moments.exact_moments(eid_mrc_system(ex, ex.paper_gains), times)
    res = simulate(
        ex,
        ex.paper_gains,
        dt=dt,
        t_final=max(times),
        n_paths=6000,
        seed=8,
        record_every=round(0.02 / dt),
    )
    n = ex.plant.n
    for t, m, C in zip(times, mean, cov, strict=True):
        j = int(np.argmin(np.abs(res.t - t)))
        z_mean, z_cov = moments.moment_z_scores(res.x[j], m[:n], C[:n, :n])
        assert np.abs(z_mean).max() < 4.5 and np.abs(z_cov).max() < 4.5, (t, z_mean, z_cov)


@pytest.mark.parametrize("dt", [1e-3, 2.5e-3])
def test_large_noise_nonsquare_loop_moments_match_the_moment_ode(dt, moments):
    """AS = 1.5 I on the n = 3, m = 1, q = 2 loop, before t = P = 1: all of x's moments.

    With this much multiplicative noise the frozen noise coefficient's weak
    first-order bias is -1 % (dt = 1e-3) and -2.2 % (2.5e-3) of x2's variance,
    about -0.3 and -0.6 standard errors at 6000 paths; at dt = 1e-2 it is
    -9.4 % (next test), which 6000 paths resolve.
    """
    sc, gains = three_state_case()
    sc = dataclasses.replace(sc, plant=dataclasses.replace(sc.plant, AS=1.5 * np.eye(3)))
    times = (0.3, 0.6, 0.98)
    mean, cov = moments.exact_moments(eid_mrc_system(sc, gains), times)
    res = simulate(
        sc, gains, dt=dt, t_final=0.98, n_paths=6000, seed=9, record_every=round(0.02 / dt)
    )
    for t, m, C in zip(times, mean, cov, strict=True):
        j = int(np.argmin(np.abs(res.t - t)))
        z_mean, z_cov = moments.moment_z_scores(res.x[j], m[:3], C[:3, :3])
        assert np.abs(z_mean).max() < 4.5 and np.abs(z_cov).max() < 4.5, (t, z_mean, z_cov)


def test_large_noise_variance_bias_is_first_order_in_dt(moments):
    """The documented weak order 1 with multiplicative noise: halving dt halves the bias.

    n = 3 loop, AS = 1.5 I, t = 0.3, 400 000 paths. Measured: x2's variance
    is 18.2 % low at dt = 0.02 and 9.4 % low at 0.01 (ratio 1.93); the
    relative standard error of each is about 0.4 % of the variance (x2's
    kurtosis is about 5), so the ratio is known to about 5 %. The mean of a
    linear SDE is exact at any step.
    """
    sc, gains = three_state_case()
    sc = dataclasses.replace(sc, plant=dataclasses.replace(sc.plant, AS=1.5 * np.eye(3)))
    mean, cov = moments.exact_moments(eid_mrc_system(sc, gains), (0.3,))
    errors = []
    for dt in (0.02, 0.01):
        res = simulate(
            sc, gains, dt=dt, t_final=0.3, n_paths=400_000, seed=2, record_every=round(0.3 / dt)
        )
        x = res.x[-1]
        z_mean, _ = moments.moment_z_scores(x, mean[0][:3], cov[0][:3, :3])
        assert np.abs(z_mean).max() < 4.5, (dt, z_mean)
        dev = x[:, 1] - mean[0][1]
        errors.append(np.mean(dev * dev) / cov[0][1, 1] - 1.0)
    assert errors[0] < errors[1] < 0.0, errors
    assert 1.6 < errors[0] / errors[1] < 2.4, errors


def test_non_integer_delay_steps_interpolate_the_delay_line():
    """P / dt = 333.3: xm(t - P) interpolated between samples; the jump of the delayed
    xm at t = P (empty pre-history) falls inside a step, which is split there: second order."""
    sc, gains = three_state_case()
    x_ref = signal_equation_solution(sc, gains, 3)
    errors = []
    for dt in (3e-3, 1.5e-3):
        res = simulate(sc, gains, dt=dt, noise=False, record_every=10)
        errors.append(np.abs(res.x[:, 0] - np.array([x_ref(t) for t in res.t])).max())
    assert errors[0] < 1e-5
    assert 3.5 < errors[0] / errors[1] < 4.5
    # P / dt = 3000 up to rounding counts as an integer delay (second order, no smearing)
    res = simulate(sc, gains, dt=1.0 / 3000, noise=False, record_every=300)
    assert np.abs(res.x[:, 0] - np.array([x_ref(t) for t in res.t])).max() < 1e-7


def test_state_tracking_signals_obey_the_loop_equations():
    """u, w_hat, ye, e and xm satisfy (8), (9), (11) with and without EID."""
    sc, gains = three_state_case(tracking="state")
    plant = sc.plant
    EL = plant.B1_pinv @ gains.L @ plant.C
    for eid in (True, False):
        res = simulate(sc, gains, eid=eid, dt=1e-3, n_paths=2, seed=5, record_every=7)
        ue = res.xm @ gains.Km.T + res.x_hat @ gains.Ko.T
        ye = res.xe @ sc.eid.Ce.T
        np.testing.assert_allclose(res.ye, ye, atol=1e-12)
        np.testing.assert_allclose(res.u, ue - ye if eid else ue, atol=1e-10)
        np.testing.assert_allclose(res.w_hat, (res.x - res.x_hat) @ EL.T + ue - res.u, atol=1e-10)
        np.testing.assert_allclose(res.e, res.r - res.x, atol=1e-12)
        assert not np.allclose(res.ye, 0)  # the filter runs (for display) without EID too


def test_euler_agrees_with_exponential_on_the_stiff_f18_loop():
    """At a stable Euler step (dt |lambda| = 0.55) both methods give the same trajectory."""
    ex = f18(t_final=1.5)
    limit = euler_stable_step(eid_mrc_system(ex, ex.paper_gains).M)
    # second construction of the same loop: (14) with the linear Hf, its delay-free part
    lam = np.linalg.eigvals(closed_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains, hf="linear").A)
    lam = lam[lam.real < 0]
    assert limit == pytest.approx(np.min(-2 * lam.real / np.abs(lam) ** 2), rel=1e-9)
    assert limit == pytest.approx(2 / 5.5e4, rel=0.01)  # NOTES.md: eigenvalues near -5.5e4
    exp = simulate(ex, ex.paper_gains, dt=1e-4, noise=False, record_every=100)
    em = simulate(ex, ex.paper_gains, dt=1e-5, noise=False, method="euler", record_every=1000)
    np.testing.assert_allclose(em.x, exp.x, atol=2e-3)
    np.testing.assert_allclose(em.t, exp.t)


# ----------------------------------------------------------------- the paper --
def test_f18_with_eid_rejects_the_disturbance_much_better(f18_example):
    """Paper gains: after the ramps start (t > 15) EID shrinks the tracking error.

    Measured (dt = 5e-4, seed 2026, one path; RMS of e per window, e1/e2):
    with EID    [10,15) 0.027/0.004  [35,45) 0.019/0.003  [55,60) 0.022/0.003
    without EID [10,15) 0.025/0.003  [35,45) 0.187/0.030  [55,60) 0.021/0.003
    """
    runs = {
        eid: simulate(f18_example, f18_example.paper_gains, eid=eid, dt=5e-4, seed=2026)
        for eid in (True, False)
    }
    rms = {eid: np.array([r.rms(w)[0] for w in F18_WINDOWS]) for eid, r in runs.items()}
    assert np.all(rms[True][0] < 0.05) and np.all(rms[False][0] < 0.05)  # before: alike
    assert np.all(rms[True][1] < 0.2 * rms[False][1])  # during the ramps
    assert rms[False][1, 0] > 0.1
    assert np.all(rms[True][2] < 0.05) and np.all(rms[False][2] < 0.05)  # after: learnt
    peak_with, peak_without = (runs[e].peak((15.0, 45.0))[0] for e in (True, False))
    assert np.all(peak_with < 0.3 * peak_without)


# ------------------------------------------------------ Monte Carlo machinery --
def test_seeds_reproducible_across_executors_chunks_and_path_counts():
    ex = f18(t_final=0.3)
    kw = dict(dt=1e-3, n_paths=7, seed=123, chunk_size=3)
    serial = simulate(ex, ex.paper_gains, **kw)
    with ProcessPoolExecutor(max_workers=2) as pool:
        pooled = simulate(ex, ex.paper_gains, executor=pool, **kw)
    with ThreadPoolExecutor(max_workers=2) as pool:
        threaded = simulate(ex, ex.paper_gains, executor=pool, **kw)
    for name in ("x", "x_hat", "u", "w_hat", "e"):
        np.testing.assert_array_equal(pooled.signal(name), serial.signal(name))
        np.testing.assert_array_equal(threaded.signal(name), serial.signal(name))
    one_chunk = simulate(ex, ex.paper_gains, **{**kw, "chunk_size": 7})
    np.testing.assert_allclose(one_chunk.x, serial.x, rtol=1e-12, atol=1e-15)
    fewer = simulate(ex, ex.paper_gains, **{**kw, "n_paths": 2})
    np.testing.assert_array_equal(fewer.x, serial.x[:, :2])
    assert not np.allclose(serial.x[:, 0], serial.x[:, 1])  # paths differ
    again = simulate(
        ex, ex.paper_gains, dt=1e-3, n_paths=2, seed=np.random.SeedSequence(serial.seed_entropy)
    )
    np.testing.assert_array_equal(again.x, fewer.x)
    unseeded = simulate(ex, ex.paper_gains, dt=1e-3, n_paths=2)
    replay = simulate(ex, ex.paper_gains, dt=1e-3, n_paths=2, seed=unseeded.seed_entropy)
    np.testing.assert_array_equal(replay.x, unseeded.x)


def test_process_pool_refuses_an_unpicklable_scenario():
    sc, gains = three_state_case(nonlinearity=lambda t, x: 0.0 * x)
    with ProcessPoolExecutor(max_workers=1) as pool, pytest.raises(InputError) as err:
        simulate(sc, gains, dt=1e-3, t_final=0.1, executor=pool)
    assert err.value.argument == "executor"


def test_ensemble_statistics_equal_those_of_the_kept_paths():
    ex = f18(t_final=0.6)
    kw = dict(dt=1e-3, n_paths=9, seed=8, record_every=1, chunk_size=4)
    full = simulate(ex, ex.paper_gains, **kw)
    windows = [(0.1, 0.3), (0.3, np.inf), (0.5, 6.0)]  # the last two are clipped at 0.6
    st = simulate_ensemble(
        ex, ex.paper_gains, windows=windows, quantile_levels=(0.1, 0.5, 0.9), **kw
    )
    np.testing.assert_allclose(st.t, full.t)
    for name in ("x", "e", "u", "w_hat", "ye"):
        np.testing.assert_allclose(st.mean[name], full.mean(name), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(st.std[name], full.std(name), rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(st.quantiles["e"], full.quantile([0.1, 0.5, 0.9]), atol=1e-14)
    for w, window in enumerate(windows):
        np.testing.assert_allclose(st.rms["e"][w], full.rms(window), rtol=1e-12)
        np.testing.assert_allclose(st.peak["e"][w], full.peak(window), rtol=1e-12)
        assert st.window_samples[w] == full.window_mask(window).sum()
    assert st.window_samples.tolist() == [200, 301, 101]
    row = st.window_table()[0]
    assert row["window"] == [0.1, 0.3] and row["samples"] == 200
    np.testing.assert_allclose(row["rms_mean"], full.rms(windows[0]).mean(axis=0))
    lo, mid, hi = st.band("e", kind="quantile")
    np.testing.assert_array_equal(mid, st.quantiles["e"][1])
    assert np.all(lo <= mid) and np.all(mid <= hi)


def test_ensemble_windows_use_every_step_not_only_recorded_ones():
    ex = f18(t_final=0.5)
    kw = dict(dt=1e-3, n_paths=3, seed=4)
    fine = simulate(ex, ex.paper_gains, record_every=1, **kw)
    st = simulate_ensemble(ex, ex.paper_gains, record_every=50, windows=[(0.0, 0.5)], **kw)
    assert st.t.size == 11
    np.testing.assert_allclose(st.rms["e"][0], fine.rms((0.0, 0.5)), rtol=1e-12)


def test_progress_callback_and_bar(capsys):
    ex = f18(t_final=0.2)
    seen = []
    simulate(ex, ex.paper_gains, dt=1e-3, n_paths=4, chunk_size=2, progress=seen.append)
    assert seen == sorted(seen) and seen[-1] == 1.0 and len(seen) >= 2
    simulate(ex, ex.paper_gains, dt=1e-3, progress=True)
    err = capsys.readouterr().err
    assert "100%" in err and err.endswith("\n")
    buf = io.StringIO()
    bar = StderrProgress(
        width=10, stream=buf, interactive=True, clock=iter([0.0, 2.0, 3.0]).__next__
    )
    bar(0.5)
    bar(0.5)
    assert buf.getvalue() == "\r[#####     ]  50% 2.0 s elapsed, ETA 2.0 s"


def test_explicit_nonlinearity_matches_the_folded_linear_one():
    """A callable Hf equal to LinearStateCoupling: same paths up to the O(dt) hold error."""
    ex = f18(t_final=2.0)
    coupling = ex.plant.nonlinearity
    explicit = dataclasses.replace(
        ex, plant=dataclasses.replace(ex.plant, nonlinearity=lambda t, x: coupling(t, x))
    )
    a = simulate(ex, ex.paper_gains, dt=1e-4, seed=3, record_every=100)
    b = simulate(explicit, ex.paper_gains, dt=1e-4, seed=3, record_every=100)
    np.testing.assert_allclose(b.x, a.x, atol=2e-3)
    assert not np.array_equal(a.x, b.x)


def test_result_metadata_and_read_only_arrays():
    ex = f18(t_final=0.5)
    res = simulate(ex, ex.paper_gains, dt=1e-3, seed=9, n_paths=2)
    assert (res.dt, res.method, res.n_steps, res.record_every) == (1e-3, "exponential", 500, 1)
    assert res.eid and res.tracking == "state" and res.noise and res.n_paths == 2
    np.testing.assert_allclose(res.r[:, 1], ex.reference(res.t))
    np.testing.assert_allclose(res.d_eq, res.wd)  # B2 = B1 in the F-18 example
    for frozen in (res.r, res.x, res.t):
        with pytest.raises(ValueError):
            frozen[0] = 1.0
    pickle.loads(pickle.dumps(res))
    with pytest.raises(InputError):
        res.signal("nope")
    for stat in (res.rms, res.peak):
        for window in ((2.0, 3.0), (0.2001, 0.2009), (np.nan, 1.0), (0.3, 0.1), "ab"):
            with pytest.raises(InputError) as err:
                stat(window)  # no sample inside, or not a window
            assert err.value.argument == "window"
    np.testing.assert_array_equal(res.rms((0.25, 7.0)), res.rms((0.25, np.inf)))  # clipped


# -------------------------------------------------------------- validation --
@pytest.mark.parametrize(
    "kwargs, argument",
    [
        (dict(dt=-1e-3), "dt"),
        (dict(dt=float("nan")), "dt"),
        (dict(dt=2.0), "dt"),  # more than t_final
        (dict(dt=1.5, t_final=2.0), "dt"),  # fewer than two steps per delay P = 2
        (dict(dt=1e-4, method="euler"), "dt"),  # beyond the stability limit 3.6e-5
        (dict(method="rk4"), "method"),
        (dict(n_paths=0), "n_paths"),
        (dict(n_paths=2.5), "n_paths"),
        (dict(n_paths=True), "n_paths"),
        (dict(record_every=0), "record_every"),
        (dict(record_every=10**6), "record_every"),
        (dict(seed=-1), "seed"),
        (dict(seed="abc"), "seed"),
        (dict(executor="threads"), "executor"),
        (dict(progress=3), "progress"),
        (dict(chunk_size=0), "chunk_size"),
        (dict(noise="yes"), "noise"),
        (dict(eid=1), "eid"),
        (dict(t_final=-1.0), "t_final"),
    ],
)
def test_bad_arguments_raise_input_errors(f18_example, kwargs, argument):
    kwargs = {"dt": 1e-3, "t_final": 1.0, **kwargs}
    with pytest.raises(InputError) as err:
        simulate(f18_example, f18_example.paper_gains, **kwargs)
    assert err.value.argument == argument


def test_bad_gains_and_scenario(f18_example):
    g = f18_example.paper_gains
    with pytest.raises(DimensionError) as err:
        simulate(f18_example, Gains(Ko=g.Ko, Km=np.zeros((2, 3)), L=g.L), dt=1e-3)
    assert err.value.argument == "Km"
    with pytest.raises(InputError) as err:
        simulate(f18_example, g.as_dict(), dt=1e-3)
    assert err.value.argument == "gains"
    with pytest.raises(InputError) as err:
        simulate(f18_example.plant, g, dt=1e-3)
    assert err.value.argument == "scenario"
    with pytest.raises(InputError) as err:
        simulate_ensemble(f18_example, g, dt=1e-3, t_final=0.1, fields=("bogus",))
    assert err.value.argument == "fields"
    with pytest.raises(InputError) as err:
        simulate_ensemble(f18_example, g, dt=1e-3, t_final=0.1, windows=[(2.0, 1.0)])
    assert err.value.argument == "windows"
    for levels in (
        (0.9, 0.1),
        "a",
        [np.nan],
        [0.5, np.inf],
        [],
        [[0.1, "b"]],
        [-0.1, 0.5],
        ["0.5"],  # numbers, not strings that look like them
        [False, True],
        None,
    ):
        with pytest.raises(InputError) as err:
            simulate_ensemble(f18_example, g, dt=1e-3, t_final=0.1, quantile_levels=levels)
        assert err.value.argument == "quantile_levels"


@pytest.mark.parametrize(
    "windows",
    [
        [(5.0, 6.0)],
        [(0.2001, 1.0)],
        [(-2.0, -1.0)],
        [(0.1, 0.2), (0.1005, 0.1009)],
        [(0.0, "b")],
        [(np.nan, 1.0)],
        "ab",
        [(0.1,)],
        None,
        5,
        [("0", "0.1")],
        [(False, True)],
        [(0.0, 0.1, 0.2)],
    ],
)
def test_windows_without_a_step_of_the_run_are_refused(f18_example, windows):
    with pytest.raises(InputError) as err:
        simulate_ensemble(
            f18_example, f18_example.paper_gains, dt=1e-3, t_final=0.2, n_paths=2, windows=windows
        )
    assert err.value.argument == "windows"


def test_windows_are_clipped_to_the_run():
    """Parts of a window beyond [0, t_final] hold no step: the statistics are the clipped ones."""
    ex = f18(t_final=0.2)
    kw = dict(dt=1e-3, n_paths=2, seed=5)
    st = simulate_ensemble(
        ex, ex.paper_gains, windows=[(-1.0, 0.05), (0.15, 9.0), (0.2, 0.3)], **kw
    )
    ref = simulate_ensemble(
        ex, ex.paper_gains, windows=[(0.0, 0.05), (0.15, np.inf), (0.2, np.inf)], **kw
    )
    assert st.window_samples.tolist() == ref.window_samples.tolist() == [50, 51, 1]
    np.testing.assert_array_equal(st.rms["e"], ref.rms["e"])
    np.testing.assert_array_equal(st.peak["e"], ref.peak["e"])
    assert np.all(np.isfinite(st.rms["e"])) and np.all(st.peak["e"] > 0)
    np.testing.assert_allclose(st.rms["e"][2], st.peak["e"][2])  # one sample: RMS = peak


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")  # squares near 1e308
@pytest.mark.parametrize("method, dt", [("exponential", 1e-3), ("euler", 1e-4)])
def test_a_diverging_loop_raises_instead_of_returning_nan(method, dt):
    """dx = 1000 x dt from x0 = 1 passes DIVERGENCE_BOUND = 1e100 at t = ln(1e100) / 1000."""
    plant = StochasticPlant(A=[[1000.0]], B1=[[1.0]], C=[[1.0]])
    sc = Scenario(
        plant=plant,
        mrc=MRC(period=0.5, cutoff=5.0),
        eid=EIDFilter(Ae=[[-3.0]], Be=[[1.0]], Ce=[[1.0]]),
        x0=[1.0],
        t_final=2.0,
    )
    gains = Gains(Ko=[[0.0]], Km=[[0.0]], L=[[0.0]])
    with pytest.raises(ConvergenceError, match="diverged") as err:
        simulate(sc, gains, dt=dt, method=method, noise=False, record_every=10)
    t_bad = float(str(err.value).split("t = ")[1].split(" s")[0])
    # the exact solution leaves the bound at 0.2303 s (exponential); Euler's (1 + 1000 dt)^j later
    t_exact = np.log(DIVERGENCE_BOUND) / 1000.0
    t_euler = np.log(DIVERGENCE_BOUND) / np.log1p(1000.0 * dt) * dt
    expected = t_exact if method == "exponential" else t_euler
    assert abs(t_bad - expected) <= 2 * dt
    with pytest.raises(ConvergenceError):
        simulate_ensemble(sc, gains, dt=1e-3, n_paths=3, seed=1, windows=[(0.0, 1.0)])
    # the stable scalar loop (a < 0) runs to the end
    stable = dataclasses.replace(sc, plant=StochasticPlant(A=[[-1000.0]], B1=[[1.0]], C=[[1.0]]))
    assert np.all(np.isfinite(simulate(stable, gains, dt=1e-3, noise=False).x))


def test_nonlinearity_of_the_wrong_shape_is_reported():
    sc, gains = three_state_case(nonlinearity=lambda t, x: np.zeros(3))
    with pytest.raises(DimensionError) as err:
        simulate(sc, gains, dt=1e-3, t_final=0.1, n_paths=2)
    assert err.value.argument == "nonlinearity"


def test_step_size_warnings(f18_example):
    with pytest.warns(StepSizeWarning, match="half the Euler-Maruyama stability limit"):
        simulate(f18_example, f18_example.paper_gains, dt=3e-5, t_final=0.01, method="euler")
    with pytest.warns(StepSizeWarning, match="resolves the delay"):
        simulate(f18_example, f18_example.paper_gains, dt=0.25, t_final=1.0)
