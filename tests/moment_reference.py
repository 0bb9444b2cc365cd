"""Exact first and second moments of ``dz = (M z + Bg g(t)) dt + S z dw`` (Itô).

Before the delay line of a :class:`~eidmrc_toolbox.integrators.LinearDelaySDE`
fills (``t < P``) the system is this finite linear SDE, whose mean ``m`` and
second moment ``X = E[z z']`` obey the linear ODEs
``m' = M m + Bg g`` and ``X' = M X + X M' + S X S' + Bg g m' + m g' Bg'``,
solved here with Radau (rtol 1e-8: a million times below the Monte Carlo error).
"""

import numpy as np
from scipy.integrate import solve_ivp


def exact_moments(system, times):
    """Mean (T, N) and covariance (T, N, N) of the state at ``times`` (all ``< P``)."""
    M, S, Bg, N = system.M, system.S, system.Bg, system.order
    I = np.eye(N)
    # vec(M X + X M' + S X S') = (I kron M + M kron I + S kron S) vec(X), row-major vec
    L = np.kron(M, I) + np.kron(I, M) + np.kron(S, S)
    jac = np.zeros((N + N * N, N + N * N))
    jac[:N, :N] = M
    jac[N:, N:] = L

    def rhs(t, y):
        m, X = y[:N], y[N:].reshape(N, N)
        f = Bg @ system.inputs(t)
        dX = M @ X + X @ M.T + S @ X @ S.T + np.outer(f, m) + np.outer(m, f)
        return np.concatenate([M @ m + f, dX.ravel()])

    z0 = system.z0
    y0 = np.concatenate([z0, np.outer(z0, z0).ravel()])
    sol = solve_ivp(
        rhs,
        (0.0, max(times)),
        y0,
        method="Radau",
        t_eval=sorted(times),
        rtol=1e-8,
        atol=1e-12,
        jac=jac,
    )
    assert sol.success
    mean = sol.y[:N].T
    second = sol.y[N:].T.reshape(-1, N, N)
    return mean, second - np.einsum("ti,tj->tij", mean, mean)


def moment_z_scores(samples, mean, cov):
    """z-scores of the sample mean and covariance of ``samples`` (paths, d) against the truth.

    The covariance uses the exact mean, so ``(x_i - m_i)(x_j - m_j)`` is an
    unbiased estimate whose standard error comes from its own sample spread.
    """
    n = samples.shape[0]
    dev = samples - mean
    z_mean = dev.mean(axis=0) / (np.sqrt(np.diag(cov)) / np.sqrt(n))
    prod = dev[:, :, None] * dev[:, None, :]
    se = prod.std(axis=0, ddof=1) / np.sqrt(n)
    z_cov = (prod.mean(axis=0) - cov) / se
    return z_mean, z_cov
