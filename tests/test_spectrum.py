"""Delay spectrum: Lambert-W roots, decoupled and transformed systems, limits, failures."""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.special import lambertw

from eidmrc_toolbox import ConvergenceError, DimensionError, InputError, closed_loop
from eidmrc_toolbox.spectrum import (
    _band_eigenvalues,
    _band_roots,
    _chebyshev,
    _factor,
    _generator_eigenvalues,
    _largest_modulus,
    _window,
    delay_independent_check,
    delay_independent_check_matrices,
    delay_spectrum,
    delay_spectrum_matrices,
    nodes_for_frequency,
    spectral_abscissa,
)


def _sorted(s):
    return s[np.lexsort((-s.imag, np.abs(s.imag), -s.real))]


def lambert_roots(a, b, tau, branches=80):
    """All roots of s = a + b e^{-s tau} from branches -K..K (a may be complex)."""
    k = np.arange(-branches, branches + 1)
    return a + lambertw(b * tau * np.exp(-a * tau), k) / tau


@pytest.mark.parametrize(
    ("a", "b", "tau"),
    [
        (-1.0, 0.5, 1.0),  # stable, rightmost real
        (0.0, -1.0, 1.0),  # stable, rightmost complex pair W_0(-1)
        (-1.0, -2.0, 2.0),  # unstable pair (delay beyond the critical 1.209)
        (1.0, 0.5, 0.5),  # unstable real root
        (-20.0, 20.0, 2.0),  # the MRC chain: a root at 0, a chain along the axis
    ],
)
def test_scalar_dde_matches_lambert_w(a, b, tau):
    sp = delay_spectrum_matrices([[a]], [[b]], tau, count=15)
    exact = _sorted(lambert_roots(a, b, tau))[: sp.roots.size]
    assert sp.converged
    np.testing.assert_allclose(sp.roots, exact, rtol=0, atol=1e-8)
    assert sp.abscissa == pytest.approx(exact.real.max(), abs=1e-8)
    assert sp.max_change < 1e-6
    assert np.all(sp.backward_errors < 1e-13)
    assert sp.is_stable == (exact.real.max() < 0)


def test_rightmost_root_at_high_frequency():
    """A lightly damped oscillator at 50 rad/s: a complex scalar DDE in real form."""
    sig, om, b, tau = -0.05, 50.0, -0.04, 1.0
    A = np.array([[sig, om], [-om, sig]])
    sp = delay_spectrum_matrices(A, b * np.eye(2), tau, count=6)
    upper = lambert_roots(sig + 1j * om, b, tau)
    exact = _sorted(np.r_[upper, upper.conj()])[:6]
    np.testing.assert_allclose(sp.roots, exact, atol=1e-8)
    assert sp.roots[0].imag == pytest.approx(49.988, abs=1e-3)


def test_diagonal_system_is_the_union_of_scalar_spectra_under_any_similarity(rng):
    a, b, tau = np.array([-1.0, 0.0, -3.0]), np.array([0.5, -1.0, 2.0]), 1.0
    scalar = [lambert_roots(ai, bi, tau) for ai, bi in zip(a, b, strict=True)]
    exact = _sorted(np.concatenate(scalar))[:12]
    T = rng.normal(size=(3, 3)) + 3 * np.eye(3)
    Ti = np.linalg.inv(T)
    for A, Ad in ((np.diag(a), np.diag(b)), (T @ np.diag(a) @ Ti, T @ np.diag(b) @ Ti)):
        sp = delay_spectrum_matrices(A, Ad, tau, count=12)
        np.testing.assert_allclose(sp.roots[:12], exact, atol=1e-8)


def test_rank_deficient_delay_is_reduced_and_leaves_undelayed_modes_exact():
    """Ad of rank 1: the undelayed, decoupled mode -3 is an exact root; the other a chain."""
    A = np.array([[-3.0, 1.0], [0.0, -1.0]])
    Ad = np.array([[0.0, 0.0], [0.0, 0.5]])
    sp = delay_spectrum_matrices(A, Ad, 1.5, count=40)
    assert sp.rank == 1
    chain = _sorted(lambert_roots(-1.0, 0.5, 1.5))
    np.testing.assert_allclose(sp.roots[:5], chain[:5], atol=1e-8)
    assert np.min(np.abs(sp.roots + 3.0)) < 1e-10


def test_small_delay_limit_is_the_delay_free_spectrum(rng):
    A = rng.normal(size=(4, 4)) - 3 * np.eye(4)
    Ad = rng.normal(size=(4, 4))
    delay_free = _sorted(np.linalg.eigvals(A + Ad))
    for tau, atol in ((1e-3, 5e-2), (1e-5, 5e-4)):
        sp = delay_spectrum_matrices(A, Ad, tau, count=4)
        np.testing.assert_allclose(sp.roots[:4], delay_free, atol=atol)


def test_no_delayed_term_gives_the_eigenvalues():
    A = np.array([[-1.0, 2.0], [0.0, -4.0]])
    sp = delay_spectrum_matrices(A, np.zeros((2, 2)), 1.0, count=2)
    np.testing.assert_allclose(sp.roots, [-1.0, -4.0])
    assert sp.rank == 0 and sp.converged


def test_node_rule_resolves_the_stated_window():
    """Raw collocation eigenvalues inside window(M) are accurate (pure MRC chain, wm=20)."""
    a, b, tau = -20.0, 20.0, 2.0
    exact = lambert_roots(a, b, tau, branches=200)
    for M in (40, 120):
        ev = _generator_eigenvalues(np.array([[a]]), *_factor(np.array([[b]])), tau, M)
        inside = ev[np.abs(ev.imag) <= _window(M, tau)]
        err = [np.min(np.abs(exact - s)) for s in inside]
        assert len(inside) >= 0.9 * 2 * _window(M, tau) / (2 * np.pi / tau)
        assert max(err) < 1e-9
    assert nodes_for_frequency(0.0, 1.0) == 24
    assert _window(nodes_for_frequency(300.0, 2.0), 2.0) >= 300.0


def test_chebyshev_matrix_differentiates_polynomials_exactly():
    M = 12
    x = np.cos(np.pi * np.arange(M + 1) / M)
    np.testing.assert_allclose(_chebyshev(M) @ x**5, 5 * x**4, atol=1e-11)


def test_too_few_nodes_fail_to_converge():
    with pytest.raises(ConvergenceError, match="nodes"):
        delay_spectrum_matrices([[-20.0]], [[20.0]], 2.0, count=10, nodes=4)
    sp = delay_spectrum_matrices([[-20.0]], [[20.0]], 2.0, count=10, nodes=4, strict=False)
    assert not sp.converged and sp.max_change > 1e-6


def test_max_nodes_cap_is_reported():
    with pytest.raises(ConvergenceError, match="max_nodes"):
        delay_spectrum_matrices([[-200.0]], [[200.0]], 2.0, count=80, max_nodes=40)


@pytest.mark.parametrize(
    ("args", "kwargs", "error", "argument"),
    [
        (([[1.0, 2.0]], [[1.0, 2.0]], 1.0), {}, DimensionError, "A"),
        ((np.eye(2), np.eye(3), 1.0), {}, DimensionError, "Ad"),
        ((np.eye(2), np.eye(2), 0.0), {}, InputError, "tau"),
        ((np.eye(2), np.eye(2), -1.0), {}, InputError, "tau"),
        ((np.eye(2), np.eye(2), 1.0), {"count": 0}, InputError, "count"),
        ((np.eye(2), np.eye(2), 1.0), {"nodes": 1}, InputError, "nodes"),
        ((np.eye(2), np.eye(2), 1.0), {"tol": -1.0}, InputError, "tol"),
        (([[np.nan]], [[1.0]], 1.0), {}, InputError, "A"),
        ((np.eye(2), np.eye(2), 1.0), {"strict": "yes"}, InputError, "strict"),
        ((np.eye(2), np.eye(2), 1.0), {"strict": 1}, InputError, "strict"),
        ((np.eye(2), np.eye(2), 1.0), {"max_nodes": 1}, InputError, "max_nodes"),
        ((np.eye(2), np.eye(2), 1.0), {"method": "arnoldi"}, InputError, "method"),
    ],
)
def test_bad_input(args, kwargs, error, argument):
    with pytest.raises(error) as info:
        delay_spectrum_matrices(*args, **kwargs)
    assert info.value.argument == argument


def test_closed_loop_argument_is_checked():
    with pytest.raises(InputError, match="ClosedLoop"):
        delay_spectrum(np.eye(2))


def test_closed_loop_wrappers_check_their_keywords():
    cl = SimpleNamespace(A=np.array([[-2.0]]), Ad=np.array([[1.0]]), delay=1.0)
    with pytest.raises(InputError) as info:
        delay_spectrum(cl, strict="yes")
    assert info.value.argument == "strict"
    with pytest.raises(InputError) as info:
        spectral_abscissa(cl, count=0)
    assert info.value.argument == "count"
    with pytest.raises(TypeError, match="bogus"):  # an explicit signature, no **kwargs
        spectral_abscissa(cl, bogus=1)
    # numpy bools are bools; both wrappers pass every keyword through
    sp = delay_spectrum(cl, count=2, strict=np.True_, tol=1e-8, max_nodes=400)
    assert spectral_abscissa(cl, count=2, strict=np.False_, tol=1e-8, max_nodes=400) == sp.abscissa
    r = lambert_roots(-2.0, 1.0, 1.0)
    assert sp.abscissa == pytest.approx(r.real.max(), abs=1e-10)


# --- the targeted method: what a solver that only looks somewhere can miss ---------------


def oscillator(sig, om):
    """Real 2x2 form of the complex scalar sig + j om."""
    return np.array([[sig, om], [-om, sig]])


def blocks(*mats):
    from scipy.linalg import block_diag

    return block_diag(*mats)


def test_far_chain_is_found_beside_a_near_one():
    """A slow scalar chain and a lightly damped mode at 300 rad/s; the far one is rightmost."""
    tau = 1.0
    A = blocks([[-2.0]], oscillator(-0.3, 300.0))
    Ad = blocks([[0.5]], 0.2 * np.eye(2))
    far = lambert_roots(-0.3 + 300j, 0.2, tau)
    exact = _sorted(np.r_[lambert_roots(-2.0, 0.5, tau), far, far.conj()])
    sp = delay_spectrum_matrices(A, Ad, tau, count=3)
    assert sp.converged
    np.testing.assert_allclose(sp.roots, exact[: sp.roots.size], atol=1e-8)
    assert abs(sp.roots[0].imag) == pytest.approx(300.0, abs=1.0)  # not the near chain
    # the window covers the far chain but the work does not: bands, not one big collocation
    assert sp.window >= 300.0 and sp.nodes <= 64 < nodes_for_frequency(300.0, tau)


def test_far_chain_beyond_max_nodes_is_not_converged():
    """With the 300 rad/s chain outside the window of max_nodes: an estimate, never converged."""
    A = blocks([[-2.0]], oscillator(-0.3, 300.0))
    Ad = blocks([[0.5]], 0.2 * np.eye(2))
    sp = delay_spectrum_matrices(A, Ad, 1.0, count=2, max_nodes=60, strict=False)
    assert not sp.converged and sp.window < 300.0
    near = _sorted(lambert_roots(-2.0, 0.5, 1.0))
    assert sp.abscissa == pytest.approx(near[0].real, abs=1e-8)  # the best within the window


def test_unstable_root_far_out():
    """An unstable root at 200 rad/s behind stable low-frequency ones."""
    tau = 0.5
    A = blocks([[-1.0, 0.3], [0.0, -0.5]], oscillator(0.02, 200.0))
    Ad = blocks([[0.0, 0.0], [0.0, 0.2]], 0.01 * np.eye(2))
    up = lambert_roots(0.02 + 200j, 0.01, tau)
    exact = _sorted(np.r_[up, up.conj(), lambert_roots(-0.5, 0.2, tau), [-1.0]])[:6]
    sp = delay_spectrum_matrices(A, Ad, tau, count=6)
    np.testing.assert_allclose(sp.roots, exact, atol=1e-8)
    assert sp.abscissa == pytest.approx(exact[0].real, abs=1e-10)
    assert sp.abscissa > 0 and not sp.is_stable


def test_long_chain_across_several_bands():
    """The MRC chain s = -20 + 20 e^{-2s}: 60 roots up to ~95 rad/s, three bands."""
    sp = delay_spectrum_matrices([[-20.0]], [[20.0]], 2.0, count=60)
    exact = _sorted(lambert_roots(-20.0, 20.0, 2.0))[: sp.roots.size]
    assert sp.window > 2 * _window(64, 2.0)  # more than the real band and one more
    np.testing.assert_allclose(sp.roots, exact, atol=1e-8)


def test_root_on_the_edge_between_two_bands_is_kept_once():
    """Two touching bands whose common edge is exactly the imaginary part of a root."""
    a, b, tau = -20.0, 20.0, 2.0
    exact = lambert_roots(a, b, tau)
    edge = np.sort(exact.imag[exact.imag > 20])[0]
    U, V = _factor(np.array([[b]]))
    h = 8.0
    M = nodes_for_frequency(h, tau)
    bands = [(edge - h, h, M), (edge + h, h, M)]
    upper = np.concatenate(_band_roots(np.array([[a]]), U, V, tau, bands))
    inside = exact[(exact.imag >= edge - 2 * h - 1e-9) & (exact.imag <= edge + 2 * h + 1e-9)]
    assert upper.size == inside.size  # none lost at the edge, none twice
    assert np.max([np.min(np.abs(inside - z)) for z in upper]) < 1e-9


def test_demodulated_band_is_the_collocation_shifted():
    """Band eigenvalues near its centre are roots to 1e-10 though M is far below the dense need."""
    tau, center = 2.0, 400.0
    exact = lambert_roots(-20.0 + 0j, 20.0, tau, branches=400)
    U, V = _factor(np.array([[20.0]]))
    M = nodes_for_frequency(10.0, tau)
    ev = _band_eigenvalues(np.array([[-20.0]]), U, V, tau, M, center)
    near = ev[np.abs(ev.imag - center) <= 10.0]
    assert near.size >= 5 and M < nodes_for_frequency(center, tau) / 10
    assert max(np.min(np.abs(exact - z)) for z in near) < 1e-10


def test_ill_conditioned_non_square_factor(rng):
    """Ad of rank 2 in 5 states, seen through a similarity of condition number 1e4."""
    a = np.array([-1.0, -2.0, -0.5, -3.0, -0.8])
    b = np.array([0.5, -1.5, 0.0, 0.0, 0.0])
    tau = 1.5
    Q1, _ = np.linalg.qr(rng.normal(size=(5, 5)))
    Q2, _ = np.linalg.qr(rng.normal(size=(5, 5)))
    T = Q1 @ np.diag(np.logspace(0, -4, 5)) @ Q2
    Ti = np.linalg.inv(T)
    A, Ad = T @ np.diag(a) @ Ti, T @ np.diag(b) @ Ti
    exact = _sorted(np.r_[lambert_roots(-1.0, 0.5, tau), lambert_roots(-2.0, -1.5, tau), a[2:]])
    sp = delay_spectrum_matrices(A, Ad, tau, count=12)
    assert sp.rank == 2 and sp.converged
    np.testing.assert_allclose(sp.roots, exact[: sp.roots.size], atol=1e-7)


def test_targeted_and_dense_agree_on_a_coupled_system(rng):
    """A second method: the dense collocation of the whole window."""
    A = rng.normal(size=(6, 6)) - 2.5 * np.eye(6)
    Ad = rng.normal(size=(6, 3)) @ rng.normal(size=(3, 6)) / 3
    dense = delay_spectrum_matrices(A, Ad, 1.5, count=8, method="dense")
    targeted = delay_spectrum_matrices(A, Ad, 1.5, count=8)
    assert targeted.converged and dense.converged and targeted.rank == 3
    np.testing.assert_allclose(targeted.roots, dense.roots, atol=1e-8)
    assert targeted.cut <= targeted.roots[-1].real


def test_spectral_radius_closed_forms_match_eigvals(rng):
    """r = 1, 2 closed forms (with a nearly singular and a nearly defective stack) vs LAPACK."""
    for r in (1, 2, 3):
        G = rng.normal(size=(200, r, r)) + 1j * rng.normal(size=(200, r, r))
        G[:5] *= 1e-12
        G[5:10, 1:, :] *= 1e-14
        G[10:15] = (np.eye(r) + np.eye(r, k=1)) * (1 + 1e-9j)  # a Jordan block
        exact = np.abs(np.linalg.eigvals(G)).max(axis=1)
        np.testing.assert_allclose(_largest_modulus(G), exact, rtol=1e-7)


# --- the F-18 example with the paper's gains ---------------------------------------------


@pytest.fixture(scope="module")
def paper_loop(f18_example):
    ex = f18_example
    return closed_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains)


def test_paper_gains_spectrum(paper_loop):
    sp = delay_spectrum(paper_loop, count=10)
    assert sp.converged and sp.rank == 2
    # xd and xe do not see the delay: eig of that block are exact roots, here the rightmost
    blk = np.asarray(paper_loop.A)[2:6, 2:6]
    np.testing.assert_allclose(sp.roots[:2], _sorted(np.linalg.eigvals(blk))[:2], rtol=1e-10)
    assert sp.abscissa == pytest.approx(-1.0495018, abs=1e-6)
    # then the MRC chain, at the harmonics k pi of P = 2 s, all near Re s = -1.19
    chain = sp.roots[2:]
    harmonic = np.round(np.abs(chain.imag) / np.pi)
    np.testing.assert_allclose(np.abs(chain.imag), harmonic * np.pi, rtol=1e-3)
    assert np.all((chain.real < -1.19) & (chain.real > -1.2))
    assert spectral_abscissa(paper_loop) == pytest.approx(sp.abscissa, abs=1e-12)


def test_paper_gains_are_stable_for_every_delay(paper_loop):
    r = delay_independent_check(paper_loop)
    assert r.A_hurwitz and r.A_plus_Ad_hurwitz and r.stable_for_all_delays
    A, Ad = np.asarray(paper_loop.A), np.asarray(paper_loop.Ad)
    rho0 = np.abs(np.linalg.eigvals(np.linalg.solve(-A, Ad))).max()
    assert r.rho_at_zero == pytest.approx(rho0, rel=1e-10)
    assert r.peak == pytest.approx(0.0921, abs=1e-4)
    # the certificate holds: spectra at other delays stay in the left half-plane
    for tau in (0.3, 7.0):
        assert delay_spectrum_matrices(A, Ad, tau, count=4).abscissa < 0


# --- delay-independent test --------------------------------------------------------------


@pytest.mark.parametrize(
    ("a", "b", "verdict", "peak"),
    [
        (-2.0, 1.0, True, 0.5),
        (-2.0, -1.0, True, 0.5),
        (-1.0, -2.0, False, 2.0),
        (-1.0, 2.0, False, 2.0),
    ],
)
def test_scalar_delay_independence(a, b, verdict, peak):
    r = delay_independent_check_matrices([[a]], [[b]])
    assert r.stable_for_all_delays is verdict
    assert r.peak == pytest.approx(peak, rel=1e-9)
    assert r.A_plus_Ad_hurwitz == (a + b < 0)


def test_failed_independence_means_a_destabilising_delay_exists():
    """x' = -x - 2 x(t - tau) loses stability at tau* = 2 pi / (3 sqrt 3)."""
    tau_star = 2 * np.pi / (3 * np.sqrt(3))
    assert delay_spectrum_matrices([[-1.0]], [[-2.0]], 0.95 * tau_star).abscissa < 0
    assert delay_spectrum_matrices([[-1.0]], [[-2.0]], 1.05 * tau_star).abscissa > 0
    sp = delay_spectrum_matrices([[-1.0]], [[-2.0]], tau_star, count=2)
    assert sp.roots[0] == pytest.approx(1j * np.sqrt(3), abs=1e-9)


def test_peak_at_a_resonance_is_located():
    A = np.array([[-0.1, 5.0], [-5.0, -0.1]])
    r = delay_independent_check_matrices(A, 0.05 * np.eye(2))
    assert r.peak == pytest.approx(0.5, rel=1e-6)
    assert r.peak_frequency == pytest.approx(5.0, rel=1e-4)
    assert r.stable_for_all_delays


def test_unstable_A_is_not_delay_independent():
    r = delay_independent_check_matrices([[0.5]], [[-1.0]])
    assert not r.A_hurwitz and not r.stable_for_all_delays


def test_omega_grid_argument():
    r = delay_independent_check_matrices([[-2.0]], [[1.0]], omega=[0.5, 1.0, 2.0])
    np.testing.assert_allclose(r.rho, 1 / np.abs(1j * np.array([0.5, 1.0, 2.0]) + 2))
    cl = SimpleNamespace(A=np.array([[-2.0]]), Ad=np.array([[1.0]]), delay=1.0)
    for bad in ([], "a", [1.0, "b"], [np.nan], {"w": 1.0}, ["1", "2"], [True]):
        with pytest.raises(InputError) as info:
            delay_independent_check(cl, omega=bad)
        assert info.value.argument == "omega"


def test_a_pole_on_the_sampled_line_does_not_spoil_the_bound():
    """A has an eigenvalue exactly at s = 0, where the first frequency bound is sampled."""
    A = np.array([[0.0, 0.0], [0.0, -2.0]])
    Ad = np.array([[-1.0, 0.0], [0.0, 0.5]])
    sp = delay_spectrum_matrices(A, Ad, 1.0, count=4)
    both = np.r_[lambert_roots(0.0, -1.0, 1.0), lambert_roots(-2.0, 0.5, 1.0)]
    np.testing.assert_allclose(sp.roots[:4], _sorted(both)[:4], atol=1e-8)


def test_axis_tolerance_scales_with_the_rightmost_root():
    """1e-10 of the rightmost root's size, at least 1e-10: x' = -a x has the root -a only."""
    for a in (0.5, 3.0e3):
        sp = delay_spectrum_matrices(
            np.array([[-a]]), np.array([[0.0]]), 1.0, count=1, strict=False
        )
        assert sp.roots[0] == pytest.approx(-a, rel=1e-12)
        assert sp.axis_tolerance == pytest.approx(1e-10 * max(1.0, a), rel=1e-12)
        assert sp.is_stable


def test_delay_independent_check_does_not_certify_a_mode_on_the_axis():
    """A = T diag(0, -1, -2) T^-1 has a root at exactly 0 for every delay; rounding puts the
    computed eigenvalue at about -1e-15, which must not count as Hurwitz."""
    rng = np.random.default_rng(1)
    T = rng.standard_normal((3, 3))
    A = T @ np.diag([0.0, -1.0, -2.0]) @ np.linalg.inv(T)
    assert np.linalg.eigvals(A).real.max() < 0  # what a bare "< 0" test accepted
    res = delay_independent_check_matrices(A, np.zeros((3, 3)))
    assert not res.A_hurwitz and not res.stable_for_all_delays
    # a slow but clearly stable mode is still certified, also beside a stiff one
    B = T @ np.diag([-1e-6, -1.0, -2.0]) @ np.linalg.inv(T)
    assert delay_independent_check_matrices(B, np.zeros((3, 3))).stable_for_all_delays
    stiff = delay_independent_check_matrices(np.diag([-1e6, -1e-5]), 1e-7 * np.eye(2))
    assert stiff.A_hurwitz and stiff.A_plus_Ad_hurwitz


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_a_very_long_delay_gives_an_unconverged_estimate_not_an_overflow():
    """x' = -x + 0.5 x(t - tau): the real root solves s = -ln(2 (1 + s)) / tau, so it is
    -ln 2 / tau (1 + O(1 / tau)); at tau = 1e7 no frequency bound is finite (e^{-c tau}
    overflows), so it cannot converge, but the estimate is right and nothing overflows."""
    tau = 1e7
    sp = delay_spectrum_matrices([[-1.0]], [[0.5]], tau, count=2, strict=False)
    assert not sp.converged
    assert sp.abscissa == pytest.approx(-np.log(2.0) / tau, rel=1e-3)
    with pytest.raises(ConvergenceError, match="inf"):
        delay_spectrum_matrices([[-1.0]], [[0.5]], tau, count=2, strict=True)
