"""MRC frequency layer: low-pass, delay line, internal model, bandwidth, Padé guard."""

import json
import warnings
from math import factorial

import control
import numpy as np
import pytest

from eidmrc_toolbox import MRC, InputError, PadeRangeWarning
from eidmrc_toolbox.frequency import cutoff_tradeoff, harmonic_precision
from eidmrc_toolbox.mrc import as_omega, pade_order, pade_validity

F18_MRC = MRC(2.0, [250.0, 100.0])
FULL_WM = np.array([[2.0, 1.0], [-0.5, 3.0]])  # complex modes 2.5 +- 0.5j
W = np.logspace(-2, 3, 301)


def analytic_lowpass(wm, w):
    """wm (jwI + wm)^-1 by explicit inversion, shape (N, k, k)."""
    k = wm.shape[0]
    return np.array([wm @ np.linalg.inv(1j * x * np.eye(k) + wm) for x in w])


def unit_pade_error(order, x):
    """|R_N(jx) - e^{-jx}| from python-control's transfer-function coefficients."""
    num, den = control.pade(1.0, order)
    return np.abs(np.polyval(num, 1j * x) / np.polyval(den, 1j * x) - np.exp(-1j * x))


# low-pass ---------------------------------------------------------------------------
def test_lowpass_magnitude_per_channel_and_names():
    sys = F18_MRC.lowpass()
    assert isinstance(sys, control.StateSpace)
    assert sys.input_labels == ["xmd[0]", "xmd[1]"] and sys.output_labels == ["v[0]", "v[1]"]
    resp = sys(1j * W)
    for i, wm in enumerate([250.0, 100.0]):
        np.testing.assert_allclose(np.abs(resp[i, i]), wm / np.abs(1j * W + wm), rtol=1e-12)
    np.testing.assert_array_equal(resp[0, 1], 0.0)
    np.testing.assert_allclose(sys.dcgain(), np.eye(2), atol=1e-14)


def test_lowpass_full_matrix_three_ways():
    mrc = MRC(1.0, FULL_WM)
    ref = analytic_lowpass(FULL_WM, W)
    np.testing.assert_allclose(np.moveaxis(mrc.lowpass()(1j * W), -1, 0), ref, rtol=1e-10)
    np.testing.assert_allclose(np.moveaxis(mrc.lowpass_response(W), -1, 0), ref, rtol=1e-12)


def test_three_channel_mrc():
    mrc = MRC(0.5, [1.0, 2.0, 30.0])
    sys = mrc.lowpass()
    assert sys.ninputs == sys.noutputs == sys.nstates == 3
    np.testing.assert_allclose(
        np.abs(np.diagonal(mrc.lowpass_response(W), axis1=0, axis2=1)),
        np.array([1.0, 2.0, 30.0]) / np.abs(1j * W[:, None] + [1.0, 2.0, 30.0]),
    )
    im = mrc.internal_model(omega=W)
    assert im.frdata.shape == (3, 3, W.size)
    with pytest.warns(PadeRangeWarning):  # 30 rad/s * 0.5 s = 15 rad > 7.3 rad of order 6
        assert mrc.internal_model("pade").nstates == 3 * 6 + 3


# Padé guard -------------------------------------------------------------------------
@pytest.mark.parametrize("order", [1, 2, 4, 6, 9, 12])
def test_pade_validity_is_the_first_crossing(order):
    x_valid = pade_validity(order, 1.0, tol=0.01)
    np.testing.assert_allclose(unit_pade_error(order, x_valid), 0.01, rtol=1e-6)
    below = np.linspace(0.0, x_valid, 2000)
    assert np.all(unit_pade_error(order, below) <= 0.01 * (1 + 1e-6))
    # leading term of the remainder: a conservative rule of thumb
    rule = (0.01 * factorial(2 * order) * factorial(2 * order + 1) / factorial(order) ** 2) ** (
        1 / (2 * order + 1)
    )
    assert 0.85 * x_valid < rule <= x_valid
    assert pade_validity(order, 4.0, 0.01) == pytest.approx(x_valid / 4.0)


def test_pade_validity_table_and_order_search():
    np.testing.assert_allclose(
        [pade_validity(n, 1.0) for n in (1, 2, 3, 6, 12)],
        [0.499, 1.528, 2.813, 7.336, 17.502],
        atol=1e-3,
    )
    assert pade_order(1.0, 2.0) == 3
    assert pade_order(pade_validity(5, 2.0), 2.0) == 5
    with pytest.raises(InputError) as info:
        pade_order(250.0, 2.0)  # the paper's cutoff: 500 rad of delay phase
    assert info.value.argument == "omega_max"


def test_pade_delay_matches_transfer_function_and_tolerance():
    mrc = MRC(0.1, [5.0, 8.0])
    order = 6
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # cutoff 8 rad/s is inside the 73 rad/s range
        d = mrc.delay(order=order)
    assert d.nstates == 2 * order
    assert d.input_labels == ["xm[0]", "xm[1]"] and d.output_labels == ["xmd[0]", "xmd[1]"]
    num, den = control.pade(0.1, order)
    w = np.linspace(0.1, 3 * pade_validity(order, 0.1), 500)
    tf_resp = np.polyval(num, 1j * w) / np.polyval(den, 1j * w)
    resp = d(1j * w)
    np.testing.assert_allclose(resp[1, 1], tf_resp, rtol=1e-9)
    np.testing.assert_array_equal(resp[0, 1], 0.0)
    err = np.abs(resp[0, 0] - np.exp(-0.1j * w))
    inside = w <= pade_validity(order, 0.1)
    assert err[inside].max() <= 0.01 * (1 + 1e-6)
    assert err[~inside].max() > 1.0  # clearly wrong beyond


def test_exact_delay_frd():
    d = F18_MRC.delay("exact", omega=W)
    assert isinstance(d, control.FrequencyResponseData)
    np.testing.assert_allclose(d.frdata[1, 1], np.exp(-2j * W))
    np.testing.assert_array_equal(d.frdata[1, 0], 0.0)


def test_pade_guard_warns_or_refuses_at_the_paper_numbers():
    with pytest.warns(PadeRangeWarning, match="no order <= 12"):
        F18_MRC.delay(order=6)
    with pytest.warns(PadeRangeWarning, match="250 rad/s"):
        F18_MRC.internal_model("pade", order=12)
    with pytest.raises(InputError) as info:
        F18_MRC.internal_model("pade", order=12, strict=True)
    assert info.value.argument == "order"
    # a low-frequency range the order can cover is accepted silently ...
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        F18_MRC.delay(order=6, omega=3.0)
    # ... and the suggestion names the order that would do
    with pytest.warns(PadeRangeWarning, match="order 9 would"):
        F18_MRC.delay(order=6, omega=np.linspace(0.1, 6.0, 5))


@pytest.mark.parametrize(
    "kwargs, argument",
    [
        (dict(order=13), "order"),
        (dict(order=0), "order"),
        (dict(order=2.0), "order"),
        (dict(order=True), "order"),
        (dict(tol=0.0), "tol"),
        (dict(tol=1.0), "tol"),
        (dict(method="thiran"), "method"),
        (dict(omega=[-1.0, 2.0]), "omega"),
    ],
)
def test_delay_rejects_bad_arguments(kwargs, argument):
    with pytest.raises(InputError) as info:
        MRC(0.1, 5.0).delay(**kwargs)
    assert info.value.argument == argument


def test_pade_functions_reject_bad_arguments():
    for call, argument in [
        (lambda: pade_validity(0, 1.0), "order"),
        (lambda: pade_validity(13, 1.0), "order"),
        (lambda: pade_validity(3, -1.0), "delay"),
        (lambda: pade_validity(3, 1.0, tol=2.0), "tol"),
        (lambda: pade_order(0.0, 1.0), "omega_max"),
    ]:
        with pytest.raises(InputError) as info:
            call()
        assert info.value.argument == argument


# internal model ---------------------------------------------------------------------
def test_exact_internal_model_against_formula():
    g = F18_MRC.internal_model(omega=W)
    assert isinstance(g, control.FrequencyResponseData)
    assert g.input_labels == ["e[0]", "e[1]"] and g.output_labels == ["xm[0]", "xm[1]"]
    for i, wm in enumerate([250.0, 100.0]):
        ref = 1.0 / (1.0 - wm / (1j * W + wm) * np.exp(-2j * W))
        np.testing.assert_allclose(g.frdata[i, i], ref, rtol=1e-10)
    mrc = MRC(1.0, FULL_WM)
    gf = mrc.internal_model(omega=W)
    ref = [
        np.linalg.inv(np.eye(2) - m * np.exp(-1j * x))
        for m, x in zip(analytic_lowpass(FULL_WM, W), W, strict=True)
    ]
    np.testing.assert_allclose(np.moveaxis(gf.frdata, -1, 0), ref, rtol=1e-10)


def test_internal_model_gain_at_harmonics():
    h = F18_MRC.harmonics(40)
    g = F18_MRC.internal_model(omega=h)
    for i, wm in enumerate([250.0, 100.0]):
        np.testing.assert_allclose(np.abs(g.frdata[i, i]), np.abs(1j * h + wm) / h, rtol=1e-9)


def test_pade_internal_model_inside_and_outside_its_range():
    mrc = MRC(0.1, [5.0, 8.0])
    order = 6
    gp = mrc.internal_model("pade", order=order)
    assert isinstance(gp, control.StateSpace)
    assert gp.input_labels == ["e[0]", "e[1]"] and gp.output_labels == ["xm[0]", "xm[1]"]
    # the pure-delay loop keeps its pole at s = 0 (one per channel): 1 - Mrc(0) R(0) = 0
    assert np.sum(np.abs(np.linalg.eigvals(gp.A)) < 1e-8) == 2
    w = np.linspace(0.05, pade_validity(order, 0.1), 400)
    ge = mrc.internal_model(omega=w).frdata
    p = gp(1j * w)
    for i, wm in enumerate([5.0, 8.0]):
        # 1/(1-a) - 1/(1-b) = (a - b) / ((1-a)(1-b)): the delay's error, amplified
        bound = 0.01 * np.abs(p[i, i] * ge[i, i]) * wm / np.abs(1j * w + wm)
        assert np.all(np.abs(p[i, i] - ge[i, i]) <= bound * (1 + 1e-6) + 1e-12)
    # F-18: order 12 covers 8.75 rad/s, |Mrc| ~ 1 up to 82 rad/s -> wrong in between
    with pytest.warns(PadeRangeWarning):
        gp18 = F18_MRC.internal_model("pade", order=12)
    w = np.linspace(20.0, 80.0, 601)
    ge18 = F18_MRC.internal_model(omega=w).frdata[0, 0]
    rel = np.abs(gp18(1j * w)[0, 0] - ge18) / np.abs(ge18)
    assert rel.max() > 1.0


@pytest.mark.parametrize(
    "omega",
    [[0.0, 1.0], [-1.0, 1.0], [2.0, 1.0], [1.0, 1.0], [1.0, np.nan], 3.0, [[1.0, 2.0]] * 2, "x"],
)
def test_internal_model_rejects_bad_omega(omega):
    with pytest.raises(InputError) as info:
        F18_MRC.internal_model(omega=omega)
    assert info.value.argument == "omega"


@pytest.mark.parametrize("method", ["exact", "pade"])
@pytest.mark.parametrize(
    "kwargs, argument",
    [
        (dict(order="a"), "order"),
        (dict(order=0), "order"),
        (dict(order=2.5), "order"),
        (dict(order=99), "order"),
        (dict(tol=2.0), "tol"),
        (dict(tol="x"), "tol"),
        (dict(strict="yes"), "strict"),
        (dict(strict=1), "strict"),
    ],
)
def test_pade_keywords_are_checked_for_either_method(method, kwargs, argument):
    mrc = MRC(0.1, 5.0)
    for func in (mrc.internal_model, mrc.delay):
        with pytest.raises(InputError) as info:
            func(method=method, **kwargs)
        assert info.value.argument == argument


def test_pade_keywords_accept_numpy_types():
    mrc = MRC(0.1, 5.0)
    exact = mrc.internal_model(omega=[1.0, 2.0], order=np.int64(3), strict=np.False_)
    np.testing.assert_array_equal(exact.frdata, mrc.internal_model(omega=[1.0, 2.0]).frdata)
    assert mrc.delay(order=np.int64(4), strict=np.True_).nstates == 4


def test_internal_model_rejects_bad_method():
    with pytest.raises(InputError) as info:
        F18_MRC.internal_model(method="approx")
    assert info.value.argument == "method"


def test_frequency_grid_contains_harmonics():
    grid = F18_MRC.frequency_grid(points=200)
    assert np.all(np.diff(grid) > 0)
    assert grid[0] == pytest.approx(np.pi / 10) and grid[-1] == pytest.approx(2500.0)
    h = F18_MRC.harmonics(201)
    assert np.all(np.isin(h[:200], grid)) and h[200] not in grid  # at most `points` harmonics
    assert np.all(np.isin(F18_MRC.harmonics(795), F18_MRC.frequency_grid()))
    assert F18_MRC.internal_model().omega.size == F18_MRC.frequency_grid().size
    for kwargs, argument in [(dict(points=1), "points"), (dict(upper=0.01), "upper")]:
        with pytest.raises(InputError) as info:
            F18_MRC.frequency_grid(**kwargs)
        assert info.value.argument == argument
    with pytest.raises(InputError):
        as_omega(None)


# bandwidth --------------------------------------------------------------------------
@pytest.mark.parametrize("tol", [0.01, 0.05, 0.3])
def test_bandwidth_closed_form_and_definition(tol):
    bw = F18_MRC.bandwidth(tol)
    np.testing.assert_allclose(bw, np.array([250.0, 100.0]) * np.sqrt(1 / (1 - tol) ** 2 - 1))
    for wm, w in zip([250.0, 100.0], bw, strict=True):
        assert wm / abs(1j * w + wm) == pytest.approx(1 - tol)


def test_bandwidth_full_matrix_by_its_defining_property():
    tol = 0.05
    mrc = MRC(1.0, FULL_WM)
    bw = mrc.bandwidth(tol)
    assert bw.shape == (2,) and bw[0] >= bw[1] > 0
    for i, w_c in enumerate(bw):
        sv = np.linalg.svd(analytic_lowpass(FULL_WM, [w_c])[0], compute_uv=False)
        assert sv[i] == pytest.approx(1 - tol, rel=1e-9)
        below = np.linspace(0.0, w_c * (1 - 1e-6), 3000)
        sv_below = np.linalg.svd(analytic_lowpass(FULL_WM, below), compute_uv=False)
        assert np.all(sv_below[:, i] >= 1 - tol)
    # a diagonal matrix given as a full one takes the closed form: same numbers
    np.testing.assert_allclose(
        MRC(1.0, np.diag([3.0, 2.0])).bandwidth(tol),
        np.array([3.0, 2.0]) * np.sqrt(1 / 0.95**2 - 1),
    )


def test_bandwidth_non_diagonal_agrees_with_closed_form_for_a_rotated_diagonal():
    # wm = Q diag(3, 2) Q' with Q orthogonal: singular values of Mrc are the channels'
    c, s = np.cos(0.4), np.sin(0.4)
    Q = np.array([[c, -s], [s, c]])
    bw = MRC(1.0, Q @ np.diag([3.0, 2.0]) @ Q.T).bandwidth(0.05)
    np.testing.assert_allclose(bw, np.array([3.0, 2.0]) * np.sqrt(1 / 0.95**2 - 1), rtol=1e-9)


@pytest.mark.parametrize("tol", [0.0, 1.0, -0.1, np.nan, "a", 1e-300])  # 1 - 1e-300 == 1
def test_bandwidth_rejects_bad_tol(tol):
    with pytest.raises(InputError) as info:
        F18_MRC.bandwidth(tol)
    assert info.value.argument == "tol"


# harmonic precision and the trade-off ---------------------------------------------------
def test_harmonic_precision_against_formula_and_the_internal_model():
    hp = harmonic_precision(F18_MRC, harmonics=6)
    h = np.pi * np.arange(1, 7)
    wm = np.array([250.0, 100.0])
    np.testing.assert_allclose(hp.omega, h)
    np.testing.assert_allclose(hp.attenuation, h[:, None] / np.abs(1j * h[:, None] + wm))
    np.testing.assert_allclose(hp.gain, np.abs(1j * h[:, None] + wm) / h[:, None])
    np.testing.assert_allclose(hp.phase_lag, np.arctan(h[:, None] / wm))
    g = F18_MRC.internal_model(omega=h)  # independent: linear solve of I - Mrc e^{-jwP}
    np.testing.assert_allclose(hp.gain, np.abs(np.diagonal(g.frdata)), rtol=1e-9)
    assert not hp.modal
    text = hp.to_text()
    assert "79.58" in text and "ch1" in text  # 1/|1-Mrc| = |j pi + 250| / pi
    json.dumps(hp.as_dict())


def test_harmonic_precision_modal_for_full_wm():
    mrc = MRC(1.0, FULL_WM)
    hp = harmonic_precision(mrc, harmonics=[1, 3])
    assert hp.modal and np.iscomplexobj(hp.cutoffs)
    np.testing.assert_allclose(
        np.sort_complex(hp.cutoffs), np.sort_complex(np.linalg.eigvals(FULL_WM))
    )
    for row, w in zip(range(2), hp.omega, strict=True):
        M = analytic_lowpass(FULL_WM, [w])[0]
        # eigenvalues of I - Mrc(jw) are jw / (jw + lambda_i): modal attenuation
        np.testing.assert_allclose(
            np.sort(np.abs(np.linalg.eigvals(np.eye(2) - M))), np.sort(hp.attenuation[row])
        )
        np.testing.assert_allclose(
            np.sort(-np.angle(np.linalg.eigvals(M))), np.sort(hp.phase_lag[row])
        )
    data = json.loads(json.dumps(hp.as_dict()))
    assert len(data["cutoffs"][0]) == 2  # complex modes as [re, im]


def test_harmonic_precision_rejects_bad_input():
    for kwargs, argument in [
        (dict(mrc="mrc"), "mrc"),
        (dict(mrc=F18_MRC, harmonics=0), "harmonics"),
        (dict(mrc=F18_MRC, harmonics=[1.5]), "harmonics"),
        (dict(mrc=F18_MRC, harmonics=[]), "harmonics"),
        (dict(mrc=F18_MRC, harmonics="abc"), "harmonics"),
        (dict(mrc=F18_MRC, harmonics=[np.inf]), "harmonics"),  # was int64's minimum
        (dict(mrc=F18_MRC, harmonics=[1e19]), "harmonics"),  # beyond int64
        (dict(mrc=F18_MRC, harmonics=["1", "2"]), "harmonics"),
        (dict(mrc=F18_MRC, harmonics=[True, True]), "harmonics"),
        (dict(mrc=MRC(1.0, [[1.0, 1.0], [0.0, 1.0]])), "mrc"),  # Jordan block: no modes
    ]:
        with pytest.raises(InputError) as info:
            harmonic_precision(**kwargs)
        assert info.value.argument == argument


def test_cutoff_tradeoff_values_and_monotonicity():
    cut = np.array([10.0, 50.0, 100.0, 250.0, 1000.0])
    t = cutoff_tradeoff(2.0, cut, harmonics=4, tol=0.05)
    w = np.pi * np.arange(1, 5)
    np.testing.assert_allclose(t.attenuation, w / np.abs(1j * w + cut[:, None]))
    np.testing.assert_allclose(t.gain, 1 / t.attenuation)
    np.testing.assert_allclose(t.phase_lag, np.arctan(w / cut[:, None]))
    np.testing.assert_allclose(t.bandwidth, cut * np.sqrt(1 / 0.95**2 - 1))
    np.testing.assert_allclose(t.delay_phase_in_band, 2.0 * t.bandwidth)
    np.testing.assert_array_equal(t.harmonics_in_band, np.floor(t.bandwidth / np.pi))
    hp = harmonic_precision(MRC(2.0, 250.0), harmonics=4)
    np.testing.assert_allclose(t.attenuation[3], hp.attenuation[:, 0])
    # the trade-off: precision improves with the cutoff while the band (and delay phase) grows
    assert np.all(np.diff(t.attenuation, axis=0) < 0) and np.all(np.diff(t.bandwidth) > 0)
    text = str(t)
    assert "w_c*P" in text and f"{t.bandwidth[3]:.4g}" in text
    back = json.loads(json.dumps(t.as_dict()))
    assert back["harmonics_in_band"] == t.harmonics_in_band.tolist()


@pytest.mark.parametrize(
    "args, kwargs, argument",
    [
        ((0.0, [1.0]), {}, "period"),
        ((1.0, [1.0, -1.0]), {}, "cutoffs"),
        ((1.0, []), {}, "cutoffs"),
        ((1.0, [1.0]), {"tol": 1.5}, "tol"),
        ((1.0, [1.0]), {"harmonics": -2}, "harmonics"),
    ],
)
def test_cutoff_tradeoff_rejects_bad_input(args, kwargs, argument):
    with pytest.raises(InputError) as info:
        cutoff_tradeoff(*args, **kwargs)
    assert info.value.argument == argument


def test_from_lowpass_recovers_wm_from_any_realisation():
    rng = np.random.default_rng(4)
    wm = np.array([[30.0, 5.0, 0.0], [-2.0, 10.0, 1.0], [0.0, 0.5, 200.0]])  # coupled, stiff
    lp = MRC(1.5, wm).lowpass()
    T = rng.normal(size=(3, 3)) + 3 * np.eye(3)  # a similarity transform
    other = control.ss(np.linalg.solve(T, lp.A @ T), np.linalg.solve(T, lp.B), lp.C @ T, 0)
    for sys in (lp, other):
        mrc = MRC.from_lowpass(1.5, sys)
        np.testing.assert_allclose(mrc.wm, wm, rtol=1e-10, atol=1e-10)
        assert mrc.period == 1.5
    with pytest.raises(InputError) as err:  # DC gain 1/2: not wm (sI + wm)^-1
        MRC.from_lowpass(1.0, control.ss([[-2.0]], [[1.0]], [[1.0]], 0))
    assert err.value.argument == "lowpass"
    with pytest.raises(InputError, match="strictly proper"):
        MRC.from_lowpass(1.0, control.ss([[-2.0]], [[2.0]], [[1.0]], [[0.1]]))


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_a_cutoff_scale_that_overflows_is_named_without_a_warning():
    with pytest.raises(InputError) as err:
        F18_MRC.with_cutoff_scale(1e306)
    assert err.value.argument == "scale"
    np.testing.assert_array_equal(F18_MRC.with_cutoff_scale(2.0).wm, 2.0 * F18_MRC.wm)
