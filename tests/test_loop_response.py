"""Exact-delay loop responses: resolvent cross-check, closed forms, margins vs the spectrum."""

import control
import matplotlib.pyplot as plt
import numpy as np
import pytest

from eidmrc_toolbox import (
    MRC,
    DimensionError,
    EIDFilter,
    Gains,
    InputError,
    StochasticPlant,
    closed_loop,
)
from eidmrc_toolbox.loop_response import (
    _CHUNK,
    _crossings,
    _eigenvalues,
    _local_maxima,
    _loop_modes,
    _refine_peaks,
    _Resolvent,
    _sensitivity_peaks,
    _singular_values,
    cut_loop,
    harmonic_tracking,
    loop_response,
    loop_shape,
    loop_shape_grid,
)
from eidmrc_toolbox.mrc import pade_validity
from eidmrc_toolbox.plots.loopshape import (
    plot_harmonic_tracking,
    plot_loop_gains,
    plot_loop_response,
    plot_sensitivities,
)
from eidmrc_toolbox.spectrum import _newton, _residuals, delay_spectrum_matrices


def resolvent_response(plant, mrc, eid, gains, omega, tracking="state"):
    """[e; u] from [r; wd] by (sI - Ahat - Bhat e^{-sP})^{-1} with the inputs of (13)."""
    cl = closed_loop(plant, mrc, eid, gains, tracking=tracking)
    n, p, ne = plant.n, plant.p, eid.order
    T = np.eye(n) if tracking == "state" else np.asarray(plant.C)
    k, N = T.shape[0], cl.order
    out = []
    for s in 1j * np.asarray(omega):
        B = np.zeros((N, k + p), complex)
        B[n : 2 * n, k:] = plant.B2  # xd' = x' - xo' gets B2 wd
        B[N - k :, :k] = s * np.eye(k) + mrc.wm  # xm = e + v: xm' = r' + wm r + ...
        B[N - k :, k:] = -T @ plant.B2
        psi = np.linalg.solve(s * np.eye(N) - cl.A - cl.Ad * np.exp(-s * cl.delay), B)
        x = psi[:n] + psi[n : 2 * n]
        e = np.hstack([np.eye(k), np.zeros((k, p))]) - T @ x
        u = gains.Ko @ psi[:n] + gains.Km @ psi[N - k :] - eid.Ce @ psi[2 * n : 2 * n + ne]
        out.append(np.vstack([e, u]))
    return np.array(out)


def as_stack(resp):
    return np.moveaxis(resp.frd.frdata, -1, 0)


OMEGA = np.geomspace(0.01, 3000.0, 157)


def test_f18_matches_the_resolvent_of_the_augmented_system(f18_example):
    ex = f18_example
    resp = loop_response(ex.plant, ex.mrc, ex.eid, ex.paper_gains, omega=OMEGA)
    ref = resolvent_response(ex.plant, ex.mrc, ex.eid, ex.paper_gains, OMEGA)
    np.testing.assert_allclose(as_stack(resp), ref, rtol=1e-7, atol=1e-9 * np.abs(ref).max())
    assert resp.frd.input_labels == ["r[0]", "r[1]", "wd[0]", "wd[1]"]
    assert resp.frd.output_labels == ["e[0]", "e[1]", "u[0]", "u[1]"]


def test_without_eid_matches_the_augmented_system_with_a_silent_filter(f18_example):
    """u = ue is the augmented loop with Ce = 0 (ye = 0)."""
    ex = f18_example
    silent = EIDFilter(ex.eid.Ae, ex.eid.Be, np.zeros_like(ex.eid.Ce))
    resp = loop_response(ex.plant, ex.mrc, ex.eid, ex.paper_gains, omega=OMEGA, with_eid=False)
    ref = resolvent_response(ex.plant, ex.mrc, silent, ex.paper_gains, OMEGA)
    np.testing.assert_allclose(as_stack(resp), ref, rtol=1e-7, atol=1e-9 * np.abs(ref).max())
    with_eid = loop_response(ex.plant, ex.mrc, ex.eid, ex.paper_gains, omega=OMEGA)
    assert not np.allclose(as_stack(resp), as_stack(with_eid))


@pytest.fixture
def tall_plant(rng):
    """3 states, 1 input, 2 outputs (not a 2x2 case)."""
    A = np.array([[-1.0, 2.0, 0.0], [0.0, -2.0, 1.0], [0.5, 0.0, -3.0]])
    return StochasticPlant(
        A, [[0.0], [1.0], [0.5]], [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], B2=rng.normal(size=(3, 2))
    )


@pytest.mark.parametrize(("tracking", "k"), [("output", 2), ("state", 3)])
def test_general_dimensions_match_the_resolvent(tall_plant, rng, tracking, k):
    eid = EIDFilter.first_order(20.0)
    mrc = MRC(1.5, rng.uniform(5.0, 30.0, size=k))
    gains = Gains(rng.normal(size=(1, 3)), rng.normal(size=(1, k)), rng.normal(size=(3, 2)))
    resp = loop_response(tall_plant, mrc, eid, gains, omega=OMEGA, tracking=tracking)
    ref = resolvent_response(tall_plant, mrc, eid, gains, OMEGA, tracking=tracking)
    np.testing.assert_allclose(as_stack(resp), ref, rtol=1e-8, atol=1e-10 * np.abs(ref).max())
    assert resp.r_to_e.frdata.shape == (k, k, OMEGA.size)
    assert resp.wd_to_u.frdata.shape == (1, 2, OMEGA.size)


def test_scalar_loop_without_eid_has_the_closed_form():
    """S_re = (s - a - b ko) / (s - a - b ko + b km Q), Q = 1 / (1 - wm e^{-sP}/(s + wm))."""
    a, b, ko, km, l, wm, P = 0.5, 2.0, -3.0, 1.5, 4.0, 30.0, 1.0
    plant = StochasticPlant([[a]], [[b]], [[1.0]], B2=[[0.7]])
    mrc, gains = MRC(P, wm), Gains([[ko]], [[km]], [[l]])
    resp = loop_response(plant, mrc, EIDFilter.first_order(5.0), gains, omega=OMEGA, with_eid=False)
    s = 1j * OMEGA
    Q = 1 / (1 - wm / (s + wm) * np.exp(-s * P))
    den = s - a - b * ko + b * km * Q
    np.testing.assert_allclose(resp.r_to_e.frdata[0, 0], (s - a - b * ko) / den, rtol=1e-10)
    wd_to_x = 0.7 * (1 - b * ko / (s - a + l)) / den
    np.testing.assert_allclose(resp.wd_to_e.frdata[0, 0], -wd_to_x, rtol=1e-10)


def test_harmonic_tracking_agrees_with_the_response_and_the_low_frequency_limit(f18_example):
    ex = f18_example
    ht = harmonic_tracking(ex.plant, ex.mrc, ex.eid, ex.paper_gains, harmonics=5)
    np.testing.assert_allclose(ht.omega, np.pi * np.arange(1, 6))
    resp = loop_response(ex.plant, ex.mrc, ex.eid, ex.paper_gains, omega=ht.omega)
    np.testing.assert_allclose(ht.S_re, np.moveaxis(resp.r_to_e.frdata, -1, 0), rtol=1e-12)
    np.testing.assert_allclose(
        ht.error_norm, [np.linalg.svd(S, compute_uv=False)[0] for S in ht.S_re]
    )
    # the internal model's pole at s = 0: zero DC gain, the ramp gain is the slope
    assert np.abs(ht.dc_gain).max() < 1e-8
    low = loop_response(ex.plant, ex.mrc, ex.eid, ex.paper_gains, omega=[1e-4, 2e-4])
    slope = low.wd_to_e.frdata[:, :, 0] / 1e-4j
    np.testing.assert_allclose(ht.ramp_gain, slope.real, rtol=1e-5)
    # the paper's claim for EID: smaller error from the ramp disturbance
    no_eid = harmonic_tracking(ex.plant, ex.mrc, ex.eid, ex.paper_gains, 5, with_eid=False)
    assert np.abs(ht.ramp_gain).max() < 0.05 * np.abs(no_eid.ramp_gain).max()
    np.testing.assert_allclose(no_eid.S_re, ht.S_re, rtol=1e-6)  # r -> e does not see EID
    assert "Harmonic tracking" in ht.to_text() and len(str(ht).splitlines()) == 3 + 5 + 1 + 2


def test_scalar_harmonic_error_has_the_closed_form():
    a, b, ko, km, l, wm, P = -1.0, 1.0, -2.0, 3.0, 2.0, 40.0, 2.0
    plant = StochasticPlant([[a]], [[b]], [[1.0]])
    ht = harmonic_tracking(
        plant,
        MRC(P, wm),
        EIDFilter.first_order(5.0),
        Gains([[ko]], [[km]], [[l]]),
        harmonics=[1, 3],
        with_eid=False,
    )
    s = 1j * np.pi * np.array([1, 3])
    Q = 1 / (1 - wm / (s + wm))  # e^{-sP} = 1 at the harmonics
    exact = np.abs((s - a - b * ko) / (s - a - b * ko + b * km * Q))
    np.testing.assert_allclose(ht.channel_error[:, 0], exact, rtol=1e-10)


# --- loop shaping ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def paper_shape(f18_example):
    ex = f18_example
    return loop_shape(ex.plant, ex.mrc, ex.eid, ex.paper_gains)


def input_gain_loop(plant, mrc, eid, gains, kappa):
    """``(A, Ad)`` of ``psi' = A psi + Ad psi(t - P)``, plant inputs scaled by diag(kappa)."""
    sys = cut_loop(plant, mrc, eid, gains, break_at_input=True)
    m, k = plant.m, mrc.channels
    gain = control.ss(
        np.zeros((0, 0)),
        np.zeros((0, m)),
        np.zeros((m, 0)),
        np.diag(kappa),
        inputs=[f"u[{i}]" for i in range(m)],
        outputs=[f"up[{i}]" for i in range(m)],
    )
    loop = control.interconnect(
        [sys, gain],
        inputs=[f"xmd[{i}]" for i in range(k)],
        outputs=[f"xm[{i}]" for i in range(k)],
        check_unused=False,
    )
    assert np.all(loop.D == 0)
    return np.asarray(loop.A), np.asarray(loop.B @ loop.C)


def scaled(channel, factor, m=2):
    kappa = np.ones(m)
    kappa[channel] = factor
    return kappa


# two coupled channels, both with finite input gain margins (gain reductions destabilise)
TWO_CHANNEL_LOOP = (
    StochasticPlant([[-1.0, 0.5], [0.2, -2.0]], np.eye(2), np.eye(2)),
    MRC(2.0, 50.0, channels=2),
    EIDFilter.first_order([10.0, 10.0]),
    Gains(-np.eye(2), 20.0 * np.array([[1.0, 0.2], [0.1, 1.0]]), 3.0 * np.eye(2)),
)


def test_input_gain_margins_are_where_the_spectrum_crosses_the_axis():
    """Full delay spectra: stable just inside each loop-at-a-time gain margin, unstable outside,
    and a root exactly on the axis at the phase crossover when the gain is the margin."""
    spec, period = TWO_CHANNEL_LOOP, TWO_CHANNEL_LOOP[1].period
    nominal = delay_spectrum_matrices(*input_gain_loop(*spec, np.ones(2)), period, count=2)
    assert nominal.abscissa < -0.1
    # the cut loop closed again is the loop of closed_loop: same characteristic roots
    cl = closed_loop(*spec)
    assert _residuals(cl.A, cl.Ad, period, nominal.roots)[0].max() < 1e-12
    for ch in loop_shape(*spec).channels:
        gm = ch.gain_margin
        assert 0.1 < gm < 0.3 and ch.phase_crossover > 0
        inside = input_gain_loop(*spec, scaled(ch.channel, 1 + 0.9 * (gm - 1)))
        outside = input_gain_loop(*spec, scaled(ch.channel, 1 + 1.1 * (gm - 1)))
        # 40 nodes resolve |Im s| <= 13.9, above the frequency bound (strict: else it raises)
        assert (
            delay_spectrum_matrices(*inside, period, count=2, nodes=40).abscissa
            < 0
            < delay_spectrum_matrices(*outside, period, count=2, nodes=40).abscissa
        )
        at_margin = input_gain_loop(*spec, scaled(ch.channel, gm))
        backward, _ = _residuals(*at_margin, period, np.array([1j * ch.phase_crossover]))
        assert backward[0] < 1e-12


def test_f18_input_gain_margins_put_a_root_on_the_axis(f18_example, paper_shape):
    """The paper's gains (margins about 1.5 %): at kappa_i = gm_i, det D(j w_pc) = 0, and the
    root through j w_pc (followed by Newton on det D) moves from Re s < 0 to Re s > 0."""
    ex = f18_example
    spec, period = (ex.plant, ex.mrc, ex.eid, ex.paper_gains), ex.mrc.period
    for ch in paper_shape.channels:
        gm, w = ch.gain_margin, ch.phase_crossover
        assert abs(np.log(gm)) < 0.02 and 150 < w < 160
        backward, _ = _residuals(*input_gain_loop(*spec, np.ones(2)), period, np.array([1j * w]))
        assert backward[0] > 1e-4  # the nominal loop has no root there
        real = []
        for factor in (0.9, 1.0, 1.1):
            A, Ad = input_gain_loop(*spec, scaled(ch.channel, 1 + factor * (gm - 1)))
            root, ok = _newton(A, Ad, period, 1j * w, radius=1.0)
            assert ok and abs(root.imag - w) < 0.2
            real.append(root.real)
        assert real[0] < -0.05 and abs(real[1]) < 1e-8 and real[2] > 0.05


def test_sensitivities_are_consistent(paper_shape):
    ls = paper_shape
    S, T, L = (np.moveaxis(f.frdata, -1, 0) for f in (ls.S, ls.T, ls.L))
    eye = np.eye(2)
    np.testing.assert_allclose(S + T, np.broadcast_to(eye, S.shape), atol=1e-9)
    np.testing.assert_allclose(S @ (eye + L), np.broadcast_to(eye, S.shape), atol=1e-6)
    # 495: measured independently (loop broken at the plant input, grid to 1e10 rad/s, issue 9)
    assert ls.peak_S >= ls.sigma_S[:, 0].max() and ls.peak_S == pytest.approx(495, rel=2e-3)
    assert ls.disk_margin <= 2 / np.linalg.norm(S - T, ord=2, axis=(1, 2)).max()
    lo, hi = ls.disk_gain_margin
    assert lo * hi == pytest.approx(1.0) and hi > 1
    # a disk margin never exceeds the loop-at-a-time distance to -1 (times 2)
    assert ls.disk_margin <= 2 * min(ch.stability_margin for ch in ls.channels)


def test_loop_at_a_time_margins_match_python_control_on_a_smooth_loop():
    """A slow, well-damped loop: control.stability_margins (spline) agrees with exact refinement."""
    plant = StochasticPlant([[-1.0]], [[1.0]], [[1.0]])
    mrc, eid = MRC(2.0, 2.0), EIDFilter.first_order(3.0)
    gains = Gains([[-0.5]], [[0.8]], [[2.0]])
    w = np.geomspace(0.05, 50.0, 4000)
    ls = loop_shape(plant, mrc, eid, gains, omega=w)
    ref = control.stability_margins(ls.loop_at_a_time(0))
    ch = ls.channels[0]
    np.testing.assert_allclose(
        [ch.gain_margin, ch.phase_margin, ch.stability_margin],
        [ref[0], ref[1], ref[2]],
        rtol=1e-3,
    )
    # SISO: the disk margin is 2 / max |S - T| = 1 / max |S - 1/2|
    S = ls.S.frdata[0, 0]
    assert ls.disk_margin == pytest.approx(1 / np.abs(S - 0.5).max(), rel=1e-3)
    assert ls.disk_phase_margin == pytest.approx(np.degrees(2 * np.arctan(ls.disk_margin / 2)))


def test_default_grid_is_fine_below_twice_the_cutoff(f18_example):
    g = loop_shape_grid(f18_example.mrc)
    band = g[(g > 1.0) & (g < 500.0)]
    assert np.diff(band).max() <= np.pi / 64 + 1e-12


# --- input errors -----------------------------------------------------------------------
SCALAR_LOOP = (
    StochasticPlant([[-1.0]], [[1.0]], [[1.0]]),
    MRC(2.0, 2.0),
    EIDFilter.first_order(3.0),
    Gains([[-0.5]], [[0.8]], [[2.0]]),
)


def test_bad_arguments(f18_example):
    ex = f18_example
    with pytest.raises(InputError, match="plant"):
        loop_response("plant", ex.mrc, ex.eid, ex.paper_gains)
    with pytest.raises(InputError, match="gains"):
        loop_response(ex.plant, ex.mrc, ex.eid, ex.paper_gains.as_dict())
    with pytest.raises(DimensionError):
        loop_response(ex.plant, MRC(2.0, [1.0, 2.0, 3.0]), ex.eid, ex.paper_gains)
    bad_km = Gains(ex.paper_gains.Ko, np.ones((2, 3)), ex.paper_gains.L)
    with pytest.raises(DimensionError, match="Km"):
        loop_response(ex.plant, ex.mrc, ex.eid, bad_km)
    with pytest.raises(InputError, match="omega"):
        loop_response(ex.plant, ex.mrc, ex.eid, ex.paper_gains, omega=[2.0, 1.0])
    with pytest.raises(InputError, match="tracking"):
        loop_response(ex.plant, ex.mrc, ex.eid, ex.paper_gains, tracking="outputs")
    with pytest.raises(InputError, match="harmonics"):
        harmonic_tracking(ex.plant, ex.mrc, ex.eid, ex.paper_gains, harmonics=0)
    with pytest.raises(InputError, match="omega"):  # ragged: named, not numpy's message
        loop_response(ex.plant, ex.mrc, ex.eid, ex.paper_gains, omega=[[1.0, 2.0], [3.0]])
    with pytest.raises(InputError, match="at least 2 frequencies"):
        loop_shape(ex.plant, ex.mrc, ex.eid, ex.paper_gains, omega=[np.pi])
    for epsilon in (-1.0, ex.mrc.fundamental, 1e300, "1e-6"):  # w0 itself is no w -> 0 limit
        with pytest.raises(InputError, match="epsilon"):
            harmonic_tracking(ex.plant, ex.mrc, ex.eid, ex.paper_gains, epsilon=epsilon)


def test_a_state_space_plant_gives_the_same_results(f18_example):
    ex = f18_example
    sys = control.ss(ex.plant.A, ex.plant.B1, ex.plant.C, np.zeros((2, 2)))
    built = StochasticPlant.from_ss(sys)
    loop = (ex.mrc, ex.eid, ex.paper_gains)
    a = loop_response(sys, *loop, omega=OMEGA)
    b = loop_response(built, *loop, omega=OMEGA)
    np.testing.assert_array_equal(as_stack(a), as_stack(b))
    # the responses leave out noise and Hf, so the paper's plant (B2 = B1) agrees too
    np.testing.assert_allclose(as_stack(a), as_stack(loop_response(ex.plant, *loop, omega=OMEGA)))
    ha, hb = harmonic_tracking(sys, *loop), harmonic_tracking(built, *loop)
    np.testing.assert_array_equal(ha.S_re, hb.S_re)
    np.testing.assert_array_equal(ha.ramp_gain, hb.ramp_gain)
    sa, sb = loop_shape(sys, *loop, omega=OMEGA), loop_shape(built, *loop, omega=OMEGA)
    np.testing.assert_array_equal(sa.L.frdata, sb.L.frdata)
    assert sa.margins() == sb.margins()
    with pytest.raises(InputError) as err:
        loop_shape(control.tf([1.0], [1.0, 1.0]), *loop)
    assert err.value.argument == "plant"


@pytest.mark.parametrize("flag", [2, "no", None, 0])
@pytest.mark.parametrize("func", [loop_response, harmonic_tracking, loop_shape, cut_loop])
def test_with_eid_must_be_a_bool(func, flag):
    plant, mrc, eid, gains = SCALAR_LOOP
    with pytest.raises(InputError) as err:
        func(plant, mrc, eid, gains, with_eid=flag)
    assert err.value.argument == "with_eid"


def test_flags_accept_numpy_bools():
    plant, mrc, eid, gains = SCALAR_LOOP
    a = loop_response(plant, mrc, eid, gains, omega=[1.0, 3.0], with_eid=np.False_)
    b = loop_response(plant, mrc, eid, gains, omega=[1.0, 3.0], with_eid=False)
    assert a.with_eid is False
    np.testing.assert_array_equal(a.wd_to_e.frdata, b.wd_to_e.frdata)
    assert cut_loop(plant, mrc, eid, gains, break_at_input=np.True_).ninputs == 4
    with pytest.raises(InputError) as err:
        cut_loop(plant, mrc, eid, gains, break_at_input="yes")
    assert err.value.argument == "break_at_input"


def test_bad_channel(paper_shape):
    with pytest.raises(InputError, match="channel"):
        paper_shape.loop_at_a_time(2)


# --- plots (headless) -------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_shape(f18_example):
    ex = f18_example
    return loop_shape(ex.plant, ex.mrc, ex.eid, ex.paper_gains, omega=np.geomspace(0.1, 1e3, 300))


def test_sensitivity_plot_draws_the_singular_values(small_shape, tmp_path):
    before = plt.get_fignums()
    cplt = plot_sensitivities(small_shape)
    assert len(plt.get_fignums()) == len(before) + 1  # a pyplot figure: inline in Jupyter
    drawn = ((cplt.lines[0], small_shape.sigma_S), (cplt.lines[1], small_shape.sigma_T))
    for lines, sigma in drawn:
        assert len(lines) == 2
        for j, line in enumerate(lines):
            np.testing.assert_allclose(line.get_xdata(), small_shape.omega)
            # an SVD is accurate to rounding relative to the largest singular value
            atol = 1e-13 * sigma[:, 0]
            assert np.all(np.abs(line.get_ydata() - sigma[:, j]) <= atol + 1e-10 * sigma[:, j])
    marker = next(ln for ln in cplt.axes[0, 0].get_lines() if ln.get_marker() == "v")
    assert marker.get_ydata()[0] == pytest.approx(small_shape.peak_S)
    cplt.figure.savefig(tmp_path / "s.png")
    assert (tmp_path / "s.png").stat().st_size > 0


def test_loop_gain_plot_draws_each_loop(small_shape):
    cplt = plot_loop_gains(small_shape, channels=[1])
    np.testing.assert_allclose(
        cplt.lines[0, 0][0].get_ydata(),
        np.abs(small_shape.loop_at_a_time(1).frdata[0, 0]),
        rtol=1e-10,
    )
    texts = [t.get_text() for t in cplt.axes[0, 0].get_legend().texts]
    assert any(t.startswith("L1: GM") for t in texts)


def test_loop_response_plot(f18_example):
    ex = f18_example
    resp = loop_response(ex.plant, ex.mrc, ex.eid, ex.paper_gains, omega=OMEGA)
    cplt = plot_loop_response(resp, harmonics=3)
    sigma = np.linalg.svd(np.moveaxis(resp.wd_to_e.frdata, -1, 0), compute_uv=False)
    np.testing.assert_allclose(cplt.lines[1][0].get_ydata(), sigma[:, 0], rtol=1e-10)
    vlines = [
        ln.get_xdata()[0] for ln in cplt.axes[0, 0].get_lines() if np.ptp(ln.get_xdata()) == 0
    ]
    np.testing.assert_allclose(vlines, np.pi * np.arange(1, 4))
    with pytest.raises(InputError, match="harmonics"):
        plot_loop_response(resp, harmonics=-1)


def test_harmonic_plot_bars(f18_example):
    ex = f18_example
    tables = [
        harmonic_tracking(ex.plant, ex.mrc, ex.eid, ex.paper_gains, 3, with_eid=flag)
        for flag in (True, False)
    ]
    ax_e, ax_d = plot_harmonic_tracking(*tables).axes[0]
    heights = np.array([p.get_height() for p in ax_e.patches]).reshape(2, 2, 3)  # table, ch, h
    np.testing.assert_allclose(heights[1, 0], tables[1].channel_error[:, 0])
    d = np.array([p.get_height() for p in ax_d.patches]).reshape(2, 3)
    np.testing.assert_allclose(d[0], tables[0].disturbance_norm)
    assert d[1].min() > d[0].max()  # EID rejects the disturbance better at every harmonic
    with pytest.raises(InputError):
        plot_harmonic_tracking()
    with pytest.raises(InputError, match="labels"):
        plot_harmonic_tracking(*tables, labels=["one"])
    with pytest.raises(InputError, match="labels"):
        plot_harmonic_tracking(*tables, labels="ab")  # one string is one label, not two
    other_period = harmonic_tracking(
        ex.plant, MRC(5.0, ex.mrc.cutoff), ex.eid, ex.paper_gains, 3, with_eid=False
    )
    with pytest.raises(InputError, match="same period"):  # same numbers h, other w0
        plot_harmonic_tracking(tables[0], other_period)
    with pytest.raises(InputError, match="LoopShape"):
        plot_sensitivities(tables[0])


# --- grids chosen from the loop, delay margins, bandwidth --------------------------------


def wide_grid(mrc):
    """A grid that knows nothing of the loop: 1e-3 .. 1e10 rad/s plus the harmonic grid."""
    return np.unique(np.r_[np.geomspace(1e-3, 1e10, 16000), loop_shape_grid(mrc)])


@pytest.fixture(scope="module")
def f18_designs(f18_example):
    from eidmrc_toolbox.design import design_eid_mrc
    from eidmrc_toolbox.design.riccati import riccati_gains

    ex = f18_example

    def R(wc):  # the strongest input direction closes near wc
        return (np.linalg.norm(ex.plant.B1, 2) / wc) ** 2 * np.eye(2)

    return {
        "paper": ex.paper_gains,
        "lmi": design_eid_mrc(ex.plant, ex.mrc, ex.eid).gains,
        # Riccati gains closing at 3e4 rad/s: T's bandwidth lies far above the MRC cutoffs
        "high_gain": riccati_gains(
            ex.plant, ex.mrc, ex.eid, input_weight=R(3e4), observer_speed=1e6
        ).gains,
        # its worst point is a resonance 0.01 rad/s below the third harmonic
        "resonance": riccati_gains(
            ex.plant, ex.mrc, ex.eid, input_weight=R(3e3), observer_speed=1e6
        ).gains,
    }


@pytest.mark.parametrize("name", ["paper", "lmi", "high_gain", "resonance"])
def test_default_grid_finds_the_true_disk_margin(f18_example, f18_designs, name):
    ex, g = f18_example, f18_designs[name]
    ls = loop_shape(ex.plant, ex.mrc, ex.eid, g)
    wide = loop_shape(ex.plant, ex.mrc, ex.eid, g, omega=wide_grid(ex.mrc))
    assert ls.disk_margin == pytest.approx(wide.disk_margin, rel=0.05)
    assert ls.peak_S == pytest.approx(wide.peak_S, rel=0.05)
    assert ls.bandwidth_T == pytest.approx(wide.bandwidth_T, rel=0.05)
    if name == "high_gain":  # beyond the MRC-only grid's top (10 x 250 rad/s)
        assert ls.bandwidth_T > 1e4
        old = loop_shape(ex.plant, ex.mrc, ex.eid, g, omega=loop_shape_grid(ex.mrc))
        assert old.bandwidth_T < 0.1 * wide.bandwidth_T
    if name == "resonance":
        assert abs(ls.disk_margin_frequency - 3 * np.pi) < 0.05


def pade_actuator_loop(plant, mrc, eid, gains, tau, order=4):
    """(A, Ad) of the loop with every plant input delayed by tau (Pade of high order)."""
    sys = cut_loop(plant, mrc, eid, gains, break_at_input=True)
    m, k = plant.m, mrc.channels
    num, den = control.pade(tau, order)
    blocks = [sys] + [
        control.tf2ss(control.tf(num, den), inputs=f"u[{i}]", outputs=f"up[{i}]", name=f"d{i}")
        for i in range(m)
    ]
    loop = control.interconnect(
        blocks,
        inputs=[f"xmd[{i}]" for i in range(k)],
        outputs=[f"xm[{i}]" for i in range(k)],
        check_unused=False,
    )
    return np.asarray(loop.A), np.asarray(loop.B @ loop.C)


def test_input_delay_margin_is_where_the_delayed_loop_loses_stability():
    """Every input delayed by tau (Pade, valid far beyond the crossing): the delay spectrum
    is stable at 0.9 tau_m and unstable at 1.1 tau_m; and a single-channel delay margin is
    never below the common one's frequency-domain bound."""
    spec = TWO_CHANNEL_LOOP
    ls = loop_shape(*spec)
    tau = ls.input_delay_margin
    assert 0 < tau < np.inf and ls.input_delay_frequency > 0
    # the Pade approximant follows the delay's phase up beyond the crossing's w tau
    assert ls.input_delay_frequency * tau * 1.1 < pade_validity(4, 1.0)
    period = spec[1].period
    stable = delay_spectrum_matrices(*pade_actuator_loop(*spec, 0.9 * tau), period, count=4)
    unstable = delay_spectrum_matrices(*pade_actuator_loop(*spec, 1.1 * tau), period, count=4)
    assert stable.abscissa < 0 < unstable.abscissa
    for ch in ls.channels:
        assert ch.delay_margin > 0
        pm = np.radians(ch.phase_margin)
        if np.isfinite(pm) and pm > 0:
            assert ch.delay_margin <= pm / ch.gain_crossover + 1e-12


def test_bandwidth_of_a_scalar_loop_matches_a_dense_grid():
    plant, mrc, eid, gains = SCALAR_LOOP
    ls = loop_shape(plant, mrc, eid, gains)
    w = np.geomspace(1e-3, 1e3, 100001)
    T = np.abs(loop_shape(plant, mrc, eid, gains, omega=w).T.frdata[0, 0])
    dense = w[np.where(T >= 1 / np.sqrt(2))[0][-1]]
    assert ls.bandwidth_T == pytest.approx(dense, rel=3e-4)
    margins = ls.margins()
    assert margins["bandwidth_T"] == ls.bandwidth_T and len(margins["channels"]) == 1


# --- the batched evaluation and searches behind loop_shape ------------------------------


def test_batched_resolvent_matches_the_closed_form_of_a_stiff_triangular_system():
    """(sI - A)^{-1} of [[a, c], [0, b]] in closed form; modes 1e-3 and 1e6 apart by 1e9,
    non-square B and C, more frequencies than one batch, and one at a time."""
    a, b, c = -1e-3, -1e6, 1e4
    B = np.array([[1.0, 2.0, -1.0], [0.5, 0.0, 3.0]])
    C = np.array([[1.0, -2.0]])
    D = np.array([[0.0, 0.1, 0.0]])
    sys = control.ss([[a, c], [0.0, b]], B, C, D)
    s = 1j * np.geomspace(1e-6, 1e9, 2 * _CHUNK + 7)
    R = np.zeros((s.size, 2, 2), complex)
    R[:, 0, 0], R[:, 1, 1] = 1 / (s - a), 1 / (s - b)
    R[:, 0, 1] = c / ((s - a) * (s - b))
    exact = C @ R @ B + D
    G = _Resolvent.of(sys)
    np.testing.assert_allclose(G(s), exact, rtol=1e-12, atol=0)
    one_by_one = np.concatenate([G(z) for z in s[::97]])
    np.testing.assert_allclose(one_by_one, exact[::97], rtol=1e-13, atol=0)
    # rows and columns picked before the solves
    np.testing.assert_allclose(_Resolvent.of(sys, [0], [2, 0])(s), exact[:, :, [2, 0]], rtol=1e-12)


def test_small_matrix_closed_forms_match_lapack(rng):
    """2 x 2 singular values and eigenvalues: random, scaled by 1e+-150, singular and with
    nearly equal singular values; other sizes go to LAPACK."""
    M = rng.normal(size=(4000, 2, 2)) + 1j * rng.normal(size=(4000, 2, 2))
    M[:1000] *= np.geomspace(1e-150, 1e150, 1000)[:, None, None]
    M[1000:1500, 1] = 3 * M[1000:1500, 0]  # rank one
    Q = np.linalg.qr(rng.normal(size=(2, 2)))[0]
    M[1500:2000] = Q @ np.diag([1.0, 1 + 1e-9]) @ Q.T
    sv = np.linalg.svd(M, compute_uv=False)
    got = _singular_values(M)
    assert np.all(np.abs(got - sv) <= 4e-15 * sv[:, :1])
    ev = np.sort(np.abs(np.linalg.eigvals(M)), axis=1)
    near_defective = np.abs(ev[:, 1] - ev[:, 0]) < 1e-6 * ev[:, 1]
    mine = np.sort(np.abs(_eigenvalues(M)), axis=1)
    err = np.abs(mine - ev) / ev[:, 1:]
    assert err[~near_defective].max() < 1e-13 and err.max() < 1e-7
    tall = rng.normal(size=(5, 3, 2))
    np.testing.assert_allclose(_singular_values(tall), np.linalg.svd(tall, compute_uv=False))


def bisection(f, a, b, steps=80):
    """Plain bisection of one bracket (the reference)."""
    fa = f(a)
    for _ in range(steps):
        mid = 0.5 * (a + b)
        if np.sign(f(mid)) == np.sign(fa):
            a, fa = mid, f(mid)
        else:
            b = mid
    return 0.5 * (a + b)


def test_crossings_find_the_root_bisection_picks_and_converge_to_rounding():
    """sin x: a wide bracket holding three roots gives the one bisection finds (pi), narrow
    brackets the exact roots; brackets starting on a root return it."""
    a = np.array([0.5, 3.0, 6.0, np.pi, 9.0])
    b = np.array([10.5, 3.3, 6.5, 4.0, 9.6])
    calls = []

    def f(x, index):
        calls.append(x.size)
        return np.sin(x)

    roots = _crossings(f, a, b, np.sin(a), np.sin(b), width=1.0)
    assert bisection(np.sin, 0.5, 10.5) == pytest.approx(np.pi, abs=1e-12)
    np.testing.assert_allclose(roots, [np.pi, np.pi, 2 * np.pi, np.pi, 3 * np.pi], atol=2e-15)
    assert len(calls) < 20  # the narrow brackets: a few secant steps, not fifty halvings


def test_refine_peaks_find_a_resonance_far_narrower_than_the_grid():
    """Lorentzian peaks 1 / ((x - x0)^2 + eps^2), eps = 1e-7 of a grid spacing of 0.1,
    two curves refined together; the exact maxima are 1 / eps^2 at x0."""
    w = np.arange(1.0, 20.0, 0.1)
    x0 = np.array([7.0123456789, 13.3])
    eps = np.array([1e-7, 1e-3])

    def curves(x, k):
        return 1.0 / ((x - x0[k]) ** 2 + eps[k] ** 2)

    grid = np.stack([curves(w, np.zeros(w.size, int)), curves(w, np.ones(w.size, int))])
    ((p0, x_0), (p1, x_1)), upper = _refine_peaks(curves, w, grid, [_local_maxima(v) for v in grid])
    assert upper.shape == (2, w.size - 1) and upper[0].max() == p0
    assert grid[0].max() < 1e-9 * p0  # the grid alone misses the peak by nine decades
    assert p0 == pytest.approx(1 / eps[0] ** 2, rel=1e-6) and x_0 == pytest.approx(x0[0], abs=1e-8)
    assert p1 == pytest.approx(1 / eps[1] ** 2, rel=1e-12) and x_1 == pytest.approx(x0[1], abs=1e-8)


def test_loop_modes_are_those_of_the_interconnected_input_gain_loop(f18_example):
    """The closure of the broken loop in numpy gives the eigenvalues of input_gain_loop."""
    ex = f18_example
    for spec in (TWO_CHANNEL_LOOP, (ex.plant, ex.mrc, ex.eid, ex.paper_gains)):
        plant, mrc = spec[0], spec[1]
        A, Ad = input_gain_loop(*spec, np.ones(plant.m))
        broken = cut_loop(*spec, break_at_input=True)
        modes = _loop_modes(broken, mrc.channels, plant.p, plant.m)
        n = A.shape[0]
        for got, want in (
            (modes[:n], np.linalg.eigvals(A)),
            (modes[n : 2 * n], np.linalg.eigvals(A + Ad)),
        ):
            got, want = np.sort_complex(got), np.sort_complex(want)
            np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-9 * np.abs(want).max())


def test_input_delay_margin_matches_a_bracket_by_bracket_search_on_python_controls_response():
    """The vectorised search against the former one (each bracket bisected on its own, 60
    halvings), with the loop evaluated by python-control's own frequency response."""
    spec = TWO_CHANNEL_LOOP
    plant, mrc = spec[0], spec[1]
    ls = loop_shape(*spec)
    cut = cut_loop(*spec, break_at_input=True)
    k, p = mrc.channels, plant.p

    def input_loop(x):
        x = np.atleast_1d(x)
        H = cut(1j * x).reshape(cut.noutputs, cut.ninputs, x.size).transpose(2, 0, 1)
        d = np.exp(-1j * x * mrc.period)[:, None, None]
        G11, G12 = H[:, :k, :k], H[:, :k, 2 * k + p :]
        G21, G22 = H[:, 2 * k :, :k], H[:, 2 * k :, 2 * k + p :]
        return G22 + (G21 * d) @ np.linalg.solve(np.eye(k) - G11 * d, G12)

    def outside(x):
        return np.sum(np.abs(np.linalg.eigvals(-input_loop(x))) > 1, axis=-1)

    w = ls.omega
    count = outside(w)
    best, where = np.inf, np.nan
    for j in np.flatnonzero(count[:-1] != count[1:]):
        a, b = w[j], w[j + 1]
        for _ in range(60):
            mid = 0.5 * (a + b)
            a, b = (mid, b) if outside(mid)[0] == count[j] else (a, mid)
        x = 0.5 * (a + b)
        lam = np.linalg.eigvals(-input_loop(x)[0])
        lam = lam[np.argmin(np.abs(np.abs(lam) - 1))]
        tau = np.remainder(np.angle(lam) - np.pi, 2 * np.pi) / x
        best, where = (tau, x) if tau < best else (best, where)
    assert np.isfinite(best)
    assert ls.input_delay_margin == pytest.approx(best, rel=1e-9)
    assert ls.input_delay_frequency == pytest.approx(where, rel=1e-9)


def test_sensitivity_peaks_skip_only_brackets_that_cannot_hold_a_peak(rng):
    """S(w) = I + R / (j (w - w0) + eps) with a narrow resonance (eps = 1e-6, grid spacing
    0.05), T = I - S: the pruned search gives the peaks of the search over every bracket, and
    those are the closed-form sup sigma_max (at w0, dominated by R / eps)."""
    R = rng.normal(size=(2, 2)) + 1j * rng.normal(size=(2, 2))
    w0, eps, eye = 3.0123, 1e-6, np.eye(2)

    def S_at(x):
        return eye + R / (1j * (x - w0) + eps)[:, None, None]

    def sigma(x, curve):
        S = S_at(x)
        c = np.asarray(curve)[:, None, None]
        return _singular_values(np.where(c == 0, S, np.where(c == 1, eye - S, 2 * S - eye)))[:, 0]

    w = np.arange(0.05, 10.0, 0.05)
    grid = np.stack([sigma(w, np.full(w.size, c)) for c in range(3)])
    pruned = _sensitivity_peaks(sigma, w, grid)
    full, _ = _refine_peaks(sigma, w, grid, [_local_maxima(v) for v in grid])
    assert [p for p, _ in pruned] == pytest.approx([p for p, _ in full], rel=1e-12)
    dense = np.linspace(w0 - 1e-4, w0 + 1e-4, 200001)
    for c, (peak, where) in enumerate(pruned):
        truth = sigma(dense, np.full(dense.size, c)).max()
        assert peak == pytest.approx(truth, rel=1e-6) and abs(where - w0) < 1e-8
