"""The stochastic exponential step against closed forms: covariances, stiff variances, orders."""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from eidmrc_toolbox.integrators import (
    LinearDelaySDE,
    convolution_covariance,
    discretise,
    integrate_blocks,
)
from eidmrc_toolbox.signals import Zero


def linear_sde(M, S, z0):
    """``dz = M z dt + S z dw`` without inputs or delay."""
    N = len(z0)
    return LinearDelaySDE(
        M=np.asarray(M, float),
        S=np.asarray(S, float),
        Bg=np.zeros((N, 1)),
        inputs=Zero(1),
        z0=np.asarray(z0, float),
        outputs={},
    )


def final_states(system, dt, n_steps, n_paths, seed, method="exponential"):
    """States (paths, N) after ``n_steps`` steps."""
    disc = discretise(system, dt, method)
    seeds = np.random.SeedSequence(seed).spawn(n_paths)
    last = None
    for _, Z, _ in integrate_blocks(system, disc, n_steps, seeds):
        last = Z[-1].T.copy()
    return last


def closed_form_covariance(M, columns, dt):
    """``Cov([vec J[:, R]; ΔW])`` from the eigendecomposition of a diagonalisable ``M``.

    ``∫ e^{Mu} e_a e_b' e^{M'u} du = V [(V^-1 e_a)(V^-1 e_b)'_ij (e^{(λi+λj)dt} - 1)/(λi+λj)] V'``
    and ``∫ e^{Mu} e_a du = V diag((e^{λ dt} - 1)/λ) V^-1 e_a``.
    """
    lam, V = np.linalg.eig(M)
    Vi = np.linalg.inv(V)
    N, R = M.shape[0], list(columns)
    s = lam[:, None] + lam[None, :]
    kernel = np.expm1(s * dt) / s
    d = N * len(R) + 1
    Q = np.zeros((d, d))
    for i, a in enumerate(R):
        for j, b in enumerate(R):
            inner = np.outer(Vi[:, a], Vi[:, b]) * kernel
            Q[i * N : (i + 1) * N, j * N : (j + 1) * N] = (V @ inner @ V.T).real
        Q[i * N : (i + 1) * N, -1] = (V @ (np.expm1(lam * dt) / lam * Vi[:, a])).real
    Q[-1, : N * len(R)] = Q[: N * len(R), -1]
    Q[-1, -1] = dt
    return Q


def test_convolution_covariance_matches_the_eigen_closed_form_stiff_and_complex():
    """A stiff mode (|λ| dt = 50), a complex pair and a slow mode, non-normal (T mixes them)."""
    rng = np.random.default_rng(0)
    D = np.array([[-5e4, 0, 0, 0], [0, -3.0, 40.0, 0], [0, -40.0, -3.0, 0], [0, 0, 0, -0.5]])
    T = np.eye(4) + 0.5 * rng.standard_normal((4, 4))
    M = T @ D @ np.linalg.inv(T)
    for dt, R in ((1e-3, [0, 2]), (1e-5, [1]), (0.2, [0, 1, 2, 3])):
        Q = convolution_covariance(M, R, dt)
        ref = closed_form_covariance(M, R, dt)
        np.testing.assert_allclose(Q, ref, rtol=1e-8, atol=1e-10 * np.abs(ref).max())
        assert np.linalg.eigvalsh(Q).min() > -1e-12 * np.abs(Q).max()


def test_convolution_covariance_of_a_jordan_block_matches_quadrature():
    """A defective M (no eigenvector basis), |λ| dt = 50: entry by entry against quad."""
    lam, dt = -1e3, 0.05
    M = np.array([[lam, 1.0], [0.0, lam]])

    def expm_u(u):  # e^{Mu} = e^{λu} [[1, u], [0, 1]]
        return math.exp(lam * u) * np.array([[1.0, u], [0.0, 1.0]])

    Q = convolution_covariance(M, [1], dt)
    f = [lambda u: expm_u(u)[0, 1], lambda u: expm_u(u)[1, 1], lambda u: 1.0]
    for i in range(3):
        for j in range(3):
            integrand = lambda u, fi=f[i], fj=f[j]: fi(u) * fj(u)  # noqa: E731
            ref = quad(integrand, 0, dt, points=[1e-3, 1e-2], epsabs=1e-18)[0]
            assert Q[i, j] == pytest.approx(ref, rel=1e-8, abs=1e-16)


@pytest.mark.parametrize("lam_dt", [0.55, 5.5, 55.0, 550.0])
def test_stiff_mode_stationary_variance_at_any_step(lam_dt):
    """dx1 = 0, dx2 = λ x2 dt + x1 dw (x1 = 1): Var x2(t) = (1 - e^{2λt}) / (2|λ|)."""
    lam, n_paths = -5.5e4, 10000
    dt = lam_dt / -lam
    n_steps = 40
    system = linear_sde([[0.0, 0.0], [0.0, lam]], [[0.0, 0.0], [1.0, 0.0]], [1.0, 0.0])
    x2 = final_states(system, dt, n_steps, n_paths, seed=1)[:, 1]
    exact = -math.expm1(2 * lam * n_steps * dt) / (2 * -lam)
    z = (x2.var(ddof=1) - exact) / (exact * math.sqrt(2 / (n_paths - 1)))
    assert abs(z) < 4.5
    # injecting the noise at the start of the step loses it for |λ| dt >> 1
    old = final_states(system, dt, n_steps, 2000, seed=1, method="exponential-euler")[:, 1]
    if lam_dt > 1:
        assert old.var() < 0.5 * exact


@pytest.mark.parametrize("dt", [1e-4, 1e-3])
def test_the_issue_stiff_two_state_case(dt):
    """dx1 = -x1 dt, dx2 = -5.5e4 x2 dt + x1 dw: Var x2(t) = (e^{-2t} - e^{2λt}) / (2(|λ| - 1))."""
    lam, t, n_paths = -5.5e4, 0.05, 6000
    system = linear_sde([[-1.0, 0.0], [0.0, lam]], [[0.0, 0.0], [1.0, 0.0]], [1.0, 0.0])
    x = final_states(system, dt, round(t / dt), n_paths, seed=2)
    np.testing.assert_allclose(x[:, 0], math.exp(-t), rtol=1e-12)  # no noise on x1
    exact = (math.exp(-2 * t) - math.exp(2 * lam * t)) / (2 * (-lam - 1))
    z = (x[:, 1].var(ddof=1) - exact) / (exact * math.sqrt(2 / (n_paths - 1)))
    assert abs(z) < 4.5


def test_weak_order_one_of_the_frozen_noise_coefficient():
    """dx1 = -k x1 dt, dx2 = -λ x2 dt + x1 dw, λ dt >= 100: the bias of E x2^2 is order 1.

    Var x2(t) = (e^{-2kt} - e^{-2λt}) / (2(λ - k)). The stiff kernel weighs the
    end of each step, where x1^2 is e^{-2k dt} times the frozen value: the
    relative bias is e^{2k dt} - 1 = 2 k dt + O(dt^2).
    """
    k, lam, t, n_paths = 50.0, 1e5, 0.04, 20000
    system = linear_sde([[-k, 0.0], [0.0, -lam]], [[0.0, 0.0], [1.0, 0.0]], [1.0, 0.0])
    exact = (math.exp(-2 * k * t) - math.exp(-2 * lam * t)) / (2 * (lam - k))
    dts = [0.004, 0.002, 0.001]
    errors = []
    for dt in dts:
        x2 = final_states(system, dt, round(t / dt), n_paths, seed=3)[:, 1]
        rel = np.mean(x2**2) / exact - 1
        se = np.std(x2**2, ddof=1) / math.sqrt(n_paths) / exact
        assert abs(rel - math.expm1(2 * k * dt)) < 4.5 * se
        errors.append(rel)
    slope = np.polyfit(np.log(dts), np.log(errors), 1)[0]
    assert 0.8 < slope < 1.3


@pytest.mark.parametrize("method", ["exponential", "euler"])
def test_strong_order_one_half_against_the_exact_geometric_brownian_motion(method):
    """z = [x, w, 1] with dw-state w = W: x(T) = x0 exp((a - s^2/2) T + s W(T)) path by path.

    The extra state integrates the method's own ΔW, so the test also checks
    that ``J`` and ``ΔW`` are sampled jointly (a wrong coupling does not converge).
    """
    a, s, T, n_paths = -1.0, 0.8, 1.0, 2000
    M = np.diag([a, 0.0, 0.0])
    S = np.zeros((3, 3))
    S[0, 0], S[1, 2] = s, 1.0
    system = linear_sde(M, S, [1.0, 0.0, 1.0])
    dts = [2.0**-k for k in range(4, 9)]
    errors = []
    for dt in dts:
        z = final_states(system, dt, round(T / dt), n_paths, seed=4, method=method)
        if dt == dts[0]:
            zw = z[:, 1].mean() / math.sqrt(T / n_paths)
            assert abs(zw) < 4.5 and abs(z[:, 1].var() / T - 1) < 4.5 * math.sqrt(2 / n_paths)
        exact = np.exp((a - s**2 / 2) * T + s * z[:, 1])
        errors.append(np.mean(np.abs(z[:, 0] - exact)))
    slope = np.polyfit(np.log(dts), np.log(errors), 1)[0]
    assert 0.4 < slope < 0.6


def test_additive_noise_is_sampled_exactly_with_its_wiener_increment():
    """dx = a x dt + σ dw (σ via a constant state): Cov(x(T), W(T)) = σ (1 - e^{aT}) / (-a)."""
    a, sig, T, n_paths = -30.0, 2.0, 0.5, 20000
    M = np.diag([a, 0.0, 0.0])
    S = np.zeros((3, 3))
    S[0, 2], S[1, 2] = sig, 1.0
    system = linear_sde(M, S, [0.0, 0.0, 1.0])
    z = final_states(system, 0.1, 5, n_paths, seed=5)  # |a| dt = 3: one normal would not do
    var_x = sig**2 * -math.expm1(2 * a * T) / (-2 * a)
    cov_xw = sig * -math.expm1(a * T) / -a
    cov = np.cov(z[:, :2].T)
    assert abs(cov[0, 0] - var_x) < 4.5 * var_x * math.sqrt(2 / n_paths)
    se = math.sqrt((var_x * T + cov_xw**2) / n_paths)
    assert abs(cov[0, 1] - cov_xw) < 4.5 * se
