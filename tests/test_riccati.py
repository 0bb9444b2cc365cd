"""Riccati synthesis: the gains solve the Riccati equations (checked with scipy) and keep
the EID-MRC structure; the loop at the plant input inherits the LQR margins."""

import numpy as np
import pytest
import scipy.linalg as sla

from eidmrc_toolbox import MRC, EIDFilter, InfeasibleDesignError, InputError, StochasticPlant
from eidmrc_toolbox.design import design_eid_mrc
from eidmrc_toolbox.design.riccati import riccati_gains
from eidmrc_toolbox.loop_response import input_gain_loop, loop_shape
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


def test_an_unstabilisable_or_undetectable_plant_is_an_infeasible_design():
    """x1' = x1 (unstable, not driven by u), x2' = -x2 + u: no K moves the mode at 1; the
    transposed case (a mode at 1 that C does not see) leaves no stabilising observer."""
    mrc, eid = MRC(2.0, 5.0), EIDFilter.first_order(20.0)
    A = np.diag([1.0, -1.0])
    unstab = StochasticPlant(A=A, B1=[[0.0], [1.0]], C=[[1.0, 1.0]])
    with pytest.raises(InfeasibleDesignError, match="uncontrollable modes \\[\\(1") as err:
        riccati_gains(unstab, mrc, eid, tracking="output", observer="kalman")
    assert err.value.status == "structural"
    undet = StochasticPlant(A=A, B1=[[1.0], [1.0]], C=[[0.0, 1.0]])
    with pytest.raises(InfeasibleDesignError, match="unobservable modes") as err:
        riccati_gains(undet, mrc, eid, tracking="output", observer="kalman")
    assert "real part >= 0;" in str(err.value)  # not "-0"
    with pytest.raises(InfeasibleDesignError):  # the designer passes it on, no gains
        design_eid_mrc(unstab, mrc, eid, synthesis="riccati", tracking="output")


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


# ---------------------------------------------------------------------------
# the Riccati synthesis as a designer option, verified like the LMI path


def _scaled_max_eig(M):
    d = 1.0 / np.sqrt(np.abs(np.diag(M)))
    return np.linalg.eigvalsh(d[:, None] * M * d[None, :])[-1]


def _ms_matrix(cl, P, Q):
    """The mean-square LMI (19) written out here from the loop matrices (not the toolbox's)."""
    xm = cl.partition["xm"]
    N, k = cl.order, xm.stop - xm.start
    E = np.zeros((N, k))
    E[xm] = np.eye(k)
    top = P @ cl.A + cl.A.T @ P + E @ Q @ E.T + cl.As.T @ P @ cl.As
    off = P @ cl.Ad[:, xm]
    return np.block([[top, off], [off.T, -Q]])


def test_high_gain_riccati_design_is_certified_through_balancing(f18_example, monkeypatch):
    """wc = 2000, wo = 1e6: a certificate that holds in the original coordinates, also when
    it has to come from the balanced LMI.

    Clarabel failed on this raw mean-square LMI when the test was written (2026-12-15);
    Clarabel 0.11.1 solves it. So the fallback is exercised by refusing the raw attempt,
    not by relying on a solver version.
    """
    from eidmrc_toolbox.design import design_eid_mrc, mean_square
    from eidmrc_toolbox.design.certificate import AnalysisCertificate
    from eidmrc_toolbox.design.mean_square import balancing_scaling

    ex = f18_example
    kw = dict(synthesis="riccati", bandwidth=2000.0, observer_speed=1e6)
    res = design_eid_mrc(ex.plant, ex.mrc, ex.eid, **kw)
    assert res.success and res.verification.mean_square_certified
    solve = mean_square._solve_analysis

    def raw_fails(cl, options, t, solver):
        if t is None:
            return AnalysisCertificate(status="solver_error")
        return solve(cl, options, t, solver)

    monkeypatch.setattr(mean_square, "_solve_analysis", raw_fails)
    res = design_eid_mrc(ex.plant, ex.mrc, ex.eid, **kw)
    assert res.success and res.verification.mean_square_certified
    assert res.certificate.status.endswith("(balanced)")
    cl = res.closed_loop
    P, Q = res.certificate.P_bar, res.certificate.Q_m
    assert _scaled_max_eig(_ms_matrix(cl, P, Q)) < 0
    assert np.linalg.eigvalsh(P)[0] > 0 and np.linalg.eigvalsh(Q)[0] > 0
    assert delay_independent_check_matrices(cl.A, cl.Ad).stable_for_all_delays
    t = balancing_scaling(cl)
    assert t.max() / t.min() > 100  # the balancing does rescale this loop


def test_a_second_solver_certifies_the_default_riccati_design(f18_example):
    """SCS on the balanced mean-square LMI of the default design: its certificate, mapped
    back with T^-1 P T^-1, holds in the original coordinates (checked here in numpy)."""
    from eidmrc_toolbox.design import design_riccati
    from eidmrc_toolbox.design.mean_square import balancing_scaling, mean_square_lmi

    ex = f18_example
    res = design_riccati(ex.plant, ex.mrc, ex.eid, report_margins=False)
    cl = res.closed_loop
    t = balancing_scaling(cl)
    prob, Pz, Qz = mean_square_lmi(cl, scaling=t)
    prob.solve(solver="SCS", max_iters=50000, eps=1e-9)
    assert prob.status == "optimal"
    tm = t[cl.partition["xm"]]
    P = Pz.value / np.outer(t, t)
    Q = Qz.value / np.outer(tm, tm)
    assert _scaled_max_eig(_ms_matrix(cl, 0.5 * (P + P.T), 0.5 * (Q + Q.T))) < 0


def test_designer_riccati_option_matches_riccati_gains_and_keeps_lqr_margins(f18_example):
    """Same gains as riccati_gains; |S| of the state loop K (sI - A)^-1 B1 is <= 1 (the LQR
    return difference), and the full loop's reported peak |S| stays within 1 % of it."""
    from eidmrc_toolbox.design import DesignResult, design_riccati

    ex = f18_example
    res = design_riccati(ex.plant, ex.mrc, ex.eid)
    des = riccati_gains(ex.plant, ex.mrc, ex.eid)
    for k in ("Ko", "Km", "L"):
        np.testing.assert_allclose(getattr(res, k), getattr(des.gains, k))
    A, B1 = np.asarray(ex.plant.A), np.asarray(ex.plant.B1)
    for w in np.geomspace(1e-2, 1e8, 400):
        Ls = des.K @ np.linalg.solve(1j * w * np.eye(2) - A, B1)
        assert np.linalg.svd(np.linalg.inv(np.eye(2) + Ls), compute_uv=False)[0] <= 1 + 1e-9
    mg = res.margins
    assert mg["disk_margin"] >= 1.0 and mg["peak_S"] <= 1.01
    assert [c["channel"] for c in mg["channels"]] == [0, 1]
    assert res.verification.formulation == "riccati" and res.verification.delay_independent
    assert len(repr(res)) < 1000 and "disk_margin=1.3" in repr(res)
    back = DesignResult.from_json(res.to_json(), ex.plant, ex.mrc, ex.eid)
    assert back.status == "verified" and back.options.synthesis == "riccati"
    assert back.margins["disk_margin"] == pytest.approx(mg["disk_margin"])
    np.testing.assert_allclose(back.certificate.P_bar, res.certificate.P_bar)


def test_riccati_synthesis_on_a_non_square_plant_with_output_tracking():
    """3 states, 2 inputs, 1 output (q < m < n), Kalman observer."""
    from eidmrc_toolbox.design import design_eid_mrc

    A = np.array([[-1.0, 2.0, 0.0], [0.0, -2.0, 1.0], [0.5, 0.0, 0.3]])
    B1 = np.array([[1.0, 0.0], [0.2, 1.0], [0.5, -0.7]])
    C = np.array([[1.0, 0.0, 1.0]])
    plant = StochasticPlant(A, B1, C)
    mrc, eid = MRC(1.0, 20.0), EIDFilter.first_order([30.0, 30.0])
    res = design_eid_mrc(plant, mrc, eid, synthesis="riccati", tracking="output", observer="kalman")
    assert res.success and res.verification.mean_square_certified
    assert res.L.shape == (3, 1) and res.Km.shape == (2, 1)
    assert len(res.margins["channels"]) == 2 and res.margins["disk_margin"] > 0
    # independent: every root of the delay loop is in the left half plane
    cl = res.closed_loop
    assert delay_spectrum_matrices(cl.A, cl.Ad, mrc.period, count=2).abscissa < 0


def test_riccati_options_are_validated(f18_example):
    from eidmrc_toolbox.design import Designer, DesignOptions, design_eid_mrc

    ex = f18_example
    for key, value in (
        ("synthesis", "hinf"),
        ("observer", "luenberger"),
        ("bandwidth", -1.0),
        ("observer_speed", 0.0),
        ("report_margins", "yes"),
    ):
        with pytest.raises(InputError) as err:
            DesignOptions(**{key: value})
        assert err.value.argument == key
    with pytest.raises(InputError) as err:
        Designer(ex.plant, ex.mrc, ex.eid, DesignOptions(synthesis="riccati"))
    assert err.value.argument == "options"
    res = design_eid_mrc(ex.plant, ex.mrc, ex.eid, synthesis="riccati", report_margins=False)
    assert res.margins is None and res.success


# ---------------------------------------------------------------------------
# tuning: the largest verified disk margin under a bandwidth cap


def test_tune_margins_respects_the_cap_and_returns_the_table(f18_example):
    from eidmrc_toolbox.design import tune_margins

    ex = f18_example
    grid = [250.0, 1000.0]
    free = tune_margins(ex.plant, ex.mrc, ex.eid, bandwidths=grid)
    assert [p.bandwidth for p in free.points] == grid
    assert all(p.status == "verified" and p.within_cap for p in free.points)
    disks = [p.disk_margin for p in free.points]
    assert free.best is not None and free.best.options.bandwidth == grid[int(np.argmax(disks))]
    # the chosen design's margin, recomputed here on a wide grid
    wide = np.unique(np.r_[np.geomspace(1e-2, 1e10, 12001), ex.mrc.frequency_grid()])
    ref = loop_shape(ex.plant, ex.mrc, ex.eid, free.best.gains, omega=wide)
    assert ref.disk_margin == pytest.approx(max(disks), rel=0.05) and ref.disk_margin >= 1.0
    # a cap between the two bandwidths of T picks the slower design; a tight one, none
    bws = sorted(p.bandwidth_T for p in free.points)
    cap = float(np.sqrt(bws[0] * bws[1]))
    capped = tune_margins(ex.plant, ex.mrc, ex.eid, bandwidths=grid, bandwidth_cap=cap)
    assert capped.best is not None and capped.best.margins["bandwidth_T"] <= cap
    assert [p.within_cap for p in capped.points] == [p.bandwidth_T <= cap for p in free.points]
    none = tune_margins(ex.plant, ex.mrc, ex.eid, bandwidths=grid[:1], bandwidth_cap=1e3)
    assert none.best is None and "none within the cap" in repr(none)
    assert len(none.table()) == 1 and none.table()[0]["within_cap"] is False


def test_tune_margins_bad_arguments(f18_example):
    from eidmrc_toolbox.design import tune_margins

    ex = f18_example
    for kwargs, arg in (
        ({"bandwidth_cap": -1.0}, "bandwidth_cap"),
        ({"bandwidths": []}, "bandwidths"),
        ({"bandwidths": [0.0]}, "bandwidths"),
        ({"observer_speeds": ["fast"]}, "observer_speeds"),
        ({"decay_rates": [-1.0]}, "decay_rates"),
        ({"options": {"synthesis": "lmi"}}, "options"),
    ):
        with pytest.raises(InputError) as err:
            tune_margins(ex.plant, ex.mrc, ex.eid, **kwargs)
        assert err.value.argument == arg
