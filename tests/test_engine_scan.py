"""The scan engine against the loop engine (a second method) and an exact solution."""

import sys

import numpy as np
import pytest

from eidmrc_toolbox.engines import scan, select_engine
from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.integrators import LinearDelaySDE, discretise, integrate_blocks
from eidmrc_toolbox.signals import Constant, Ramp, Sinusoid, Stack
from eidmrc_toolbox.simulate import eid_mrc_system

#: scan against loop: largest state difference over the largest state so far
TOLERANCE = 1e-11


def all_states(system, disc, n_steps, n_paths, engine, seed=1):
    """Every state (n_steps + 1, N, paths) of a run with ``engine``."""
    out = np.empty((n_steps + 1, system.order, n_paths))
    seeds = np.random.SeedSequence(seed).spawn(n_paths)
    for n0, Z, _ in integrate_blocks(system, disc, n_steps, seeds, engine=engine):
        out[n0 : n0 + Z.shape[0]] = Z
    return out


def relative_difference(system, dt, t_final, n_paths=1, noise=True):
    """``max_n |z_scan[n] - z_loop[n]| / max_{n' <= n} |z_loop[n']|`` (relative to the growth)."""
    disc = discretise(system, dt, "exponential", noise=noise)
    n = round(t_final / dt)
    ref = all_states(system, disc, n, n_paths, "loop")
    new = all_states(system, disc, n, n_paths, "scan")
    assert np.all(np.isfinite(ref))
    diff = np.abs(new - ref).max(axis=(1, 2))
    size = np.maximum.accumulate(np.abs(ref).max(axis=(1, 2)))
    return float((diff / size).max())


def delay_sde(M, S, Bd, Cy, delay, z0, inputs, Bg):
    """A :class:`LinearDelaySDE` with a delay line ``y = Cy z`` and no nonlinearity."""
    M = np.asarray(M, float)
    N = M.shape[0]
    Cy = np.asarray(Cy, float)
    return LinearDelaySDE(
        M=M,
        S=np.asarray(S, float),
        Bg=np.asarray(Bg, float),
        inputs=inputs,
        z0=np.asarray(z0, float),
        outputs={"z": (np.eye(N), np.zeros((N, inputs.dim)))},
        delay=delay,
        Bd=np.asarray(Bd, float),
        Cy=Cy,
        Dy=np.zeros((Cy.shape[0], inputs.dim)),
    )


@pytest.fixture(scope="module")
def f18_loop():
    ex = f18()
    return eid_mrc_system(ex, ex.paper_gains)


@pytest.mark.parametrize("noise", [True, False])
def test_f18_matches_the_loop_engine_over_three_periods(f18_loop, noise):
    """Paper's gains (|λ| dt = 5.5), the delay line active for two periods, 45k steps."""
    assert relative_difference(f18_loop, 1e-4, 4.5, noise=noise) < TOLERANCE


def test_f18_with_a_split_delay_step_and_several_paths(f18_loop):
    """P / dt = 11764.7: the step containing t = P is split; 3 paths share the blocks."""
    dt = 1.7e-4
    disc = discretise(f18_loop, dt, "exponential")
    assert disc.D0_start is not None  # the split step is exercised
    assert relative_difference(f18_loop, dt, 4.5, n_paths=3) < TOLERANCE


def test_a_path_does_not_depend_on_the_other_paths_of_its_chunk(f18_loop):
    """Path i of 4 equals path i of 2 bit for bit (the same blocks: one per delay).

    With 11 paths the blocks are shorter (the slots' memory cap), so the
    segments differ: equal to rounding only.
    """
    disc = discretise(f18_loop, 2e-4, "exponential")
    n = round(2.5 / disc.dt)
    four = all_states(f18_loop, disc, n, 4, "scan")
    np.testing.assert_array_equal(all_states(f18_loop, disc, n, 2, "scan"), four[:, :, :2])
    assert relative_difference(f18_loop, 2e-4, 2.5, n_paths=11) < TOLERANCE


def test_non_square_three_state_plant_with_large_noise():
    """One input, two outputs, AS = 1.5 I: multiplicative noise in every state."""
    from eidmrc_toolbox import MRC, EIDFilter, Gains, Scenario, StochasticPlant

    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -2.0, -1.5]])
    plant = StochasticPlant(
        A,
        np.array([[0.0], [0.0], [1.0]]),
        np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),
        AS=1.5 * np.eye(3),
    )
    gains = Gains(
        Ko=np.array([[-1.0, -2.0, -1.0]]),
        Km=np.array([[0.3, 0.2]]),
        L=np.array([[2.0, 0.0], [1.0, 0.5], [0.0, 2.0]]),
    )
    sc = Scenario(
        plant=plant,
        mrc=MRC(period=1.0, cutoff=[20.0, 10.0]),
        eid=EIDFilter.first_order(6.0),
        reference=Stack((Sinusoid(0.5, 2 * np.pi), Sinusoid(0.3, 2 * np.pi, phase=1.0))),
        disturbance=Sinusoid(0.4, 3.0),
        x0=np.array([0.1, 0.0, 0.0]),
        xo0=np.zeros(3),
        t_final=3.0,
        tracking="output",
    )
    system = eid_mrc_system(sc, gains)
    assert discretise(system, 1e-3, "exponential").noise_rows > 0
    assert relative_difference(system, 1e-3, 3.0, n_paths=2) < TOLERANCE


def test_stiff_two_state_loop_with_delay():
    """|λ| dt = 50 and 0.01 in one loop, coupled through the delay line."""
    system = delay_sde(
        M=[[-1.0, 1.0], [0.0, -5e5]],
        S=[[0.0, 0.3], [0.5, 0.0]],
        Bd=[[0.5], [2e5]],
        Cy=[[1.0, 0.0]],
        delay=0.25,
        z0=[1.0, -1.0],
        inputs=Constant(1.0),
        Bg=[[0.0], [1e5]],
    )
    assert relative_difference(system, 1e-4, 1.0, n_paths=2) < TOLERANCE


def test_a_growing_mode_keeps_the_difference_relative():
    """Growth e^{0.8 t}, x 3000 over 10 s, through the delay line: the error grows with z."""
    system = delay_sde(
        M=[[0.8, 1.0], [-1.0, 0.8]],
        S=[[0.2, 0.0], [0.0, 0.1]],
        Bd=[[0.5], [0.0]],
        Cy=[[1.0, 0.0]],
        delay=0.5,
        z0=[1.0, 0.0],
        inputs=Constant(0.0),
        Bg=[[0.0], [0.0]],
    )
    disc = discretise(system, 1e-3, "exponential")
    z = all_states(system, disc, 10_000, 1, "loop")
    assert np.abs(z[-1]).max() > 100 * np.abs(z[:1000]).max()  # it really grows
    assert relative_difference(system, 1e-3, 10.0) < TOLERANCE


def test_noise_free_step_response_with_an_on_grid_jump_is_exact():
    """dz = M z dt + Bg g dt, g a unit step at t = 0.3 (on the grid), |λ| dt up to 0.4.

    ``z(t) = V e^{Λt} V^-1 z0 + V diag((e^{λ(t-0.3)} - 1) / λ) V^-1 Bg`` for
    ``t > 0.3`` (distinct eigenvalues); the first-order hold is exact here.
    """
    M = np.array([[-2.0, 3.0, 0.0], [-3.0, -2.0, 1.0], [0.0, 0.0, -400.0]])
    Bg = np.array([[0.0], [1.0], [50.0]])
    z0 = np.array([1.0, -0.5, 0.2])
    step = Ramp(0.0, 0.3, np.inf, offset=1.0)
    system = LinearDelaySDE(M=M, S=np.zeros((3, 3)), Bg=Bg, inputs=step, z0=z0, outputs={})
    dt, n = 1e-3, 1000
    disc = discretise(system, dt, "exponential", noise=False)
    z = all_states(system, disc, n, 1, "scan")[:, :, 0]
    lam, V = np.linalg.eig(M)
    a, f = np.linalg.solve(V, z0), np.linalg.solve(V, Bg[:, 0])
    t = np.arange(n + 1)[:, None] * dt
    on = np.maximum(t - 0.3, 0.0)
    exact = ((np.exp(lam * t) * a + np.expm1(lam * on) / lam * f) @ V.T).real
    assert np.abs(z - exact).max() < 1e-12 * np.abs(exact).max()


def test_short_blocks_go_to_the_loop_engine_bit_for_bit(f18_loop):
    disc = discretise(f18_loop, 1e-4, "exponential")
    n = scan.MIN_STEPS - 1
    np.testing.assert_array_equal(
        all_states(f18_loop, disc, n, 2, "scan"), all_states(f18_loop, disc, n, 2, "loop")
    )


@pytest.mark.parametrize("b", [64, 65, 777, 3120, 20000, 49_999])
@pytest.mark.parametrize("N, R", [(8, 16), (3, 12), (30, 60), (70, 140)])
def test_segments_keep_pass_one_products_single_threaded(b, N, R):
    L = scan.segment_length(b, N, R)
    m = -(-b // L)
    assert 1 <= L <= b
    # pass 1's dgemm below OpenBLAS's threading threshold, unless one segment alone is above
    assert N * R * (N + 1) * m < 1 << 18 or (m == 1 and N * R * (N + 1) >= 1 << 18)


def _without_numba(monkeypatch):
    """Make ``import numba`` (and so the compiled engine) fail."""
    monkeypatch.setitem(sys.modules, "numba", None)
    monkeypatch.delitem(sys.modules, "eidmrc_toolbox.engines.compiled", raising=False)


def test_auto_picks_scan_for_few_paths_when_numba_is_absent(monkeypatch):
    from eidmrc_toolbox.engines import loop

    _without_numba(monkeypatch)
    assert select_engine("auto", 1) is scan.advance_block
    assert select_engine("auto", scan.MAX_PATHS) is scan.advance_block
    assert select_engine("auto", scan.MAX_PATHS + 1) is loop.advance_block
    assert select_engine("scan", 1000) is scan.advance_block


def test_auto_simulation_equals_the_scan_engine(monkeypatch, f18_loop):
    """The ``engine="auto"`` default of the entry points reaches the scan engine."""
    _without_numba(monkeypatch)
    disc = discretise(f18_loop, 2e-4, "exponential")
    np.testing.assert_array_equal(
        all_states(f18_loop, disc, 3000, 1, "auto"), all_states(f18_loop, disc, 3000, 1, "scan")
    )


def test_integrate_blocks_keeps_phi_and_psi_equal_in_every_step(f18_loop, monkeypatch):
    """The scan engine's precondition, on the block that holds the split delay step."""
    import eidmrc_toolbox.integrators as integrators

    disc = discretise(f18_loop, 1.7e-4, "exponential")
    R = f18_loop.order + disc.noise_rows
    seen = []

    def checking(Z, W, eta, b, N, cols, rank):
        seen.append(bool(np.all(W[:b, :, :R] == W[0, :, :R])))
        scan.advance_block(Z, W, eta, b, N, cols, rank)

    # the scan engine runs where numba does not: the NumPy sampler fills the normals
    monkeypatch.setattr(integrators, "compiled_available", lambda engine: False)
    monkeypatch.setattr(integrators, "select_engine", lambda engine, paths, *_: checking)
    n = round(2.5 / disc.dt)  # past t = P, so the split step's block is included
    for _ in integrate_blocks(f18_loop, disc, n, np.random.SeedSequence(1).spawn(1)):
        pass
    assert len(seen) >= 2 and all(seen)
