"""design_eid_mrc: verified gains, honest failures, structural refusals, bad input."""

import dataclasses
import json
import sys

import numpy as np
import pytest

from eidmrc_toolbox import (
    MRC,
    EIDFilter,
    InfeasibleDesignError,
    InputError,
    LinearStateCoupling,
    StochasticPlant,
    VerificationError,
    closed_loop,
)
from eidmrc_toolbox.design.designer import design_eid_mrc
from eidmrc_toolbox.design.problem import sdp_solvers
from eidmrc_toolbox.design.structure import check_structure
from eidmrc_toolbox.spectrum import (
    delay_independent_check,
    delay_independent_check_matrices,
    delay_spectrum,
)


@pytest.fixture(scope="module")
def f18_exact(f18_example):
    ex = f18_example
    return design_eid_mrc(ex.plant, ex.mrc, ex.eid, **ex.paper_parameters.as_kwargs())


def siso_output():
    plant = StochasticPlant(
        A=[[0.0, 1.0], [-2.0, -0.5]],
        B1=[[0.0], [1.0]],
        C=[[1.0, 0.2]],
        AS=[[0.0, 0.0], [0.1, 0.05]],
    )
    return plant, MRC(2.0, 10.0), EIDFilter.first_order(50.0)


def three_state_two_input():
    plant = StochasticPlant(
        A=[[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -2.0, -1.5]],
        B1=[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
        C=[[1.0, 1.0, 0.0], [0.0, 1.0, 1.0]],
        AS=0.05 * np.eye(3),
    )
    return plant, MRC(1.0, [20.0, 10.0]), EIDFilter.first_order([40.0, 30.0])


# ---------------------------------------------------------------------------
# F-18


def test_f18_exact_design_is_verified(f18_exact, f18_example):
    res, ex = f18_exact, f18_example
    assert res.success and res.status == "verified"
    v = res.verification
    assert v.passed and v.reasons == ()
    assert v.lmi_max_eig <= -0.5 * v.margin
    assert v.certificate_min_eig > 0
    assert v.derivation_residual < 1e-10  # solver block == Ahat X~ + X~ Ahat' of the loop
    assert v.structure_residual < 1e-12  # SVD structure: C X~2 = X2 C exactly
    assert v.mean_square_certified and v.mean_square_source == "design certificate"
    # independent of the report: rebuild the loop from the returned gains
    cl = closed_loop(ex.plant, ex.mrc, ex.eid, res.gains)
    np.testing.assert_array_equal(cl.A, res.closed_loop.A)
    assert delay_independent_check(cl).stable_for_all_delays
    cert = res.certificate
    # a second method: the Ito generator (21) of the functional (19) itself, in Pb = X~^{-1}
    # and Qb = Y~^{-1} (no congruence, no Schur complement, no reduction), must be negative
    # definite; scaled by D = diag(|Omega_ii|^{-1/2}) (same inertia) as its entries span decades
    assert _generator_max_eig(cl, cert.P_bar, cert.Q_bar) < 0
    np.testing.assert_allclose(cert.P_bar @ cert.X_tilde, np.eye(8), atol=1e-8)
    # gains from (18): Ko X1 = W1, Km X4 = W3, L X2 = W2
    b = cert.blocks
    np.testing.assert_allclose(res.Ko @ b["X1"], b["W1"], rtol=1e-9, atol=1e-9 * abs(b["W1"]).max())
    np.testing.assert_allclose(res.Km @ b["X4"], b["W3"], rtol=1e-9, atol=1e-9 * abs(b["W3"]).max())
    np.testing.assert_allclose(res.L @ b["X2"], b["W2"], rtol=1e-9, atol=1e-9 * abs(b["W2"]).max())
    assert res.solver.status == "optimal" and res.solver.solver == "CLARABEL"
    assert res.solver.lmi_dimension == 8 + 2 + 1 + 2  # psi, delayed xm, rank(AS) = 1, Q row
    assert res.timings.total == pytest.approx(
        res.timings.build + res.timings.solve + res.timings.verify
    )
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.status = "x"
    digest = json.loads(json.dumps(res.summary()))
    assert digest["status"] == "verified"
    assert digest["gain_norms"]["Km"] == pytest.approx(np.linalg.norm(res.Km, 2))
    assert digest["verification"]["passed"] is True


def _generator_max_eig(cl, Pb, Qb):
    """Largest eigenvalue of the diagonally scaled ``Omega`` of (21) (module docstring of
    eidmrc_toolbox.design.problem), written here from the closed-loop matrices."""
    A, Ad, As = cl.A, cl.Ad, cl.As
    omega = np.block([[Pb @ A + A.T @ Pb + Qb + As.T @ Pb @ As, Pb @ Ad], [Ad.T @ Pb, -Qb]])
    omega = 0.5 * (omega + omega.T)
    d = 1.0 / np.sqrt(np.abs(np.diag(omega)))
    return float(np.linalg.eigvalsh(d[:, None] * omega * d[None, :])[-1])


def _characteristic_root(cl, s, iterations=50):
    """Newton on det(sI - A - Ad e^{-s P}) with the step 1 / tr(D(s)^{-1} D'(s))."""
    eye = np.eye(cl.order)
    for _ in range(iterations):
        E = np.exp(-s * cl.delay)
        step = 1.0 / np.trace(
            np.linalg.solve(s * eye - cl.A - cl.Ad * E, eye + cl.delay * cl.Ad * E)
        )
        s -= step
        if abs(step) < 1e-12 * abs(s):
            return s
    raise AssertionError("Newton did not converge")


def test_unconverged_spectrum_is_only_an_estimate(f18_exact):
    """F-18: 48 nodes miss the roots -0.86 +- 474j; the report must not call its estimate the
    abscissa (the estimate lies to the left of a root found independently)."""
    res = f18_exact
    v = res.verification
    assert not v.spectrum_converged and v.spectral_abscissa is None
    assert v.spectral_abscissa_estimate is not None
    # a true root to the right of the estimate (independent Newton on the characteristic matrix)
    root = _characteristic_root(res.closed_loop, -0.9 + 474.0j)
    # Measured -0.86 + 474.28j on 2026-12-15 and -0.823 + 474.28j with SciPy 1.17.1, NumPy 2.4.6:
    # the gains (~1e5) move this root by ~4e-3 when B1+ changes by 1e-7, so its real part
    # follows the last digits of the solver's output; the chain's frequency does not.
    assert -0.95 < root.real < -0.75 and root.imag == pytest.approx(474.28, abs=0.05)
    assert root.real > v.spectral_abscissa_estimate
    # stability is decided by the delay-independent check, and the notes say so
    assert v.passed and v.delay_independent
    assert any("not converged" in n and "not a bound" in n for n in v.notes)
    digest = res.summary()["verification"]
    assert digest["spectral_abscissa"] is None
    assert digest["spectral_abscissa_estimate"] == v.spectral_abscissa_estimate


def test_summary_is_strict_json(f18_exact):
    text = json.dumps(f18_exact.summary(), allow_nan=False)
    assert json.loads(text)["verification"]["hf_model"] == "linear"


def test_sigma_rho_gamma_do_not_change_the_exact_design(f18_exact, f18_example):
    """They only rescale the blocks of X~, and the solver works in the scaled blocks."""
    ex = f18_example
    res = design_eid_mrc(ex.plant, ex.mrc, ex.eid, sigma=3.0, rho=0.2, gamma=1.0)
    for a, b in zip(
        (res.Ko, res.Km, res.L), (f18_exact.Ko, f18_exact.Km, f18_exact.L), strict=True
    ):
        np.testing.assert_allclose(a, b, rtol=1e-6)
    np.testing.assert_allclose(
        res.certificate.blocks["X4"] * 1.0, f18_exact.certificate.blocks["X4"] * 1e-6, rtol=1e-6
    )


def test_paper_formulation_on_f18_is_refused_honestly(f18_example):
    """Theorem 3.1 as printed: its LMI holds for gains whose loop is unstable."""
    ex = f18_example
    kw = dict(ex.paper_parameters.as_kwargs(), formulation="paper", structure="svd")
    with pytest.raises(VerificationError, match="spectral abscissa"):
        design_eid_mrc(ex.plant, ex.mrc, ex.eid, **kw)
    res = design_eid_mrc(ex.plant, ex.mrc, ex.eid, raise_on_failure=False, **kw)
    assert res.status == "failed" and not res.success
    v = res.verification
    assert v.lmi_max_eig < 0  # the printed LMI holds for the extracted gains ...
    assert v.exact_lmi_max_eig > 0  # ... but the functional (19) does not decrease
    assert not v.mean_square_certified
    # independent evidence of instability: a rightmost root in the right half-plane
    sp = delay_spectrum(res.closed_loop, count=2)
    assert sp.converged and sp.abscissa > 0
    assert v.spectrum_converged and v.spectral_abscissa == v.spectral_abscissa_estimate
    assert sp.abscissa == pytest.approx(v.spectral_abscissa, rel=1e-6)


def test_min_gain_with_decay_rate_gives_small_verified_gains(f18_exact, f18_example):
    ex = f18_example
    res = design_eid_mrc(ex.plant, ex.mrc, ex.eid, objective="min_gain", decay_rate=0.01)
    assert res.success
    kappa = res.solver.gain_scale
    norms = [np.linalg.norm(K, 2) for K in (res.Ko, res.Km, res.L)]
    assert max(norms) <= kappa * (1 + 1e-6)  # gain_weights = (1, 1, 1)
    assert max(norms) < 0.05 * np.linalg.norm(f18_exact.Km, 2)
    assert res.solver.num_solves > 3
    v = res.verification
    # the 48-node spectrum does not converge here: the shifted delay-independent check decides
    assert not v.spectrum_converged and v.spectral_abscissa is None
    assert v.delay_independent and v.spectral_abscissa_estimate < -0.01
    # a bit below kappa the caps are infeasible (bisection bracket)
    with pytest.raises(InfeasibleDesignError) as err:
        design_eid_mrc(ex.plant, ex.mrc, ex.eid, gain_bound=kappa / 1.3, decay_rate=0.01)
    assert err.value.status.startswith("infeasible") and "gain_bound" in err.value.hint


def test_decay_rate_is_certified(f18_example):
    ex = f18_example
    res = design_eid_mrc(ex.plant, ex.mrc, ex.eid, decay_rate=0.2)
    v = res.verification
    assert v.passed and v.delay_independent
    # independently: the loop shifted by 0.2 is stable for every delay, so Re s < -0.2
    cl = res.closed_loop
    shifted = delay_independent_check_matrices(
        cl.A + 0.2 * np.eye(8), np.exp(0.2 * cl.delay) * cl.Ad
    )
    assert shifted.stable_for_all_delays
    # the EID modes Ae + Be Ce = -1 cannot be moved: a decay rate of 1 is structural
    with pytest.raises(InfeasibleDesignError) as err:
        design_eid_mrc(ex.plant, ex.mrc, ex.eid, decay_rate=1.0)
    assert err.value.status == "structural"


# ---------------------------------------------------------------------------
# other plants


def test_siso_output_tracking_design_is_verified():
    plant, mrc, eid = siso_output()
    res = design_eid_mrc(plant, mrc, eid, tracking="output")
    assert res.success
    assert res.Ko.shape == (1, 2) and res.Km.shape == (1, 1) and res.L.shape == (2, 1)
    assert delay_spectrum(res.closed_loop, count=2).abscissa < 0


def test_more_states_than_inputs_output_tracking_is_verified():
    plant, mrc, eid = three_state_two_input()
    res = design_eid_mrc(plant, mrc, eid, tracking="output", objective="min_gain", decay_rate=0.05)
    assert res.success
    assert res.verification.structure_residual < 1e-12  # q = 2 < n = 3: X22 is 1 x 1
    assert res.certificate.blocks["X22"].shape == (1, 1)
    assert res.verification.spectral_abscissa < -0.05
    assert res.verification.spectrum_converged
    assert res.options.tracking == "output"


def test_scs_agrees_with_clarabel_on_feasibility():
    """Both solvers find verified gains, and both refuse caps that are too tight.

    (On F-18 itself SCS, a first-order method, stalls: the certificate spans
    six decades; Clarabel is the default for that reason.)
    """
    assert {"CLARABEL", "SCS"} <= set(sdp_solvers())
    plant, mrc, eid = three_state_two_input()
    results = {}
    for solver in ("CLARABEL", "SCS"):
        res = design_eid_mrc(plant, mrc, eid, tracking="output", solver=solver)
        assert res.success and res.solver.solver == solver
        results[solver] = res
        # (SCS only reaches "infeasible_inaccurate"; it would iterate 1e5 times for it)
        options = {"max_iters": 2000} if solver == "SCS" else {}
        with pytest.raises(InfeasibleDesignError) as err:
            design_eid_mrc(
                plant,
                mrc,
                eid,
                tracking="output",
                solver=solver,
                gain_bound=0.1,
                decay_rate=0.05,
                solver_options=options,
            )
        assert err.value.status.startswith("infeasible")
    # SCS's looser solution still passes the solver-independent LMI check by a wide margin
    assert results["SCS"].verification.lmi_max_eig < -1e-3


# ---------------------------------------------------------------------------
# the nonlinearity Hf


def hf_plant(nonlinearity=None):
    """3 states, 1 input, 1 output; Hf = 10 x1 along (1, 1, 1) destabilises the design."""
    plant = StochasticPlant(
        A=[[0.13, -0.13, 0.64], [0.1, -0.54, 0.36], [1.3, 0.95, -0.7]],
        B1=[[-1.27], [-0.62], [0.04]],
        C=[[-2.33, -0.22, -1.25]],
        AS=0.05 * np.eye(3),
        nonlinearity=nonlinearity,
    )
    return plant, MRC(2.0, 5.0), EIDFilter.first_order(30.0)


def test_linear_hf_that_destabilises_the_simulated_loop_fails_verification():
    plant, mrc, eid = hf_plant(LinearStateCoupling(10.0, 0, [1.0, 1.0, 1.0]))
    # Clarabel's gains, pinned: with solver="auto" the refusal makes SCS re-solve, and its
    # gains happen to keep the loop with Hf stable (Hf is not in the LMIs)
    with pytest.raises(VerificationError, match="linear Hf"):
        design_eid_mrc(plant, mrc, eid, tracking="output", solver="CLARABEL")
    res = design_eid_mrc(
        plant, mrc, eid, tracking="output", solver="CLARABEL", raise_on_failure=False
    )
    v = res.verification
    assert res.status == "failed" and v.hf_model == "linear"
    assert v.spectral_abscissa < 0  # the certified loop (14), Hf = 0, is stable ...
    assert v.hf_loop.spectrum_converged and v.hf_loop.spectral_abscissa > 1.0  # ... not this
    assert len(v.reasons) == 1 and "unstable" in v.reasons[0]
    # independently: the loop with H included, from closed_loop(hf="linear")
    cl = closed_loop(plant, mrc, eid, res.gains, tracking="output", hf="linear")
    sp = delay_spectrum(cl, count=2)
    assert sp.abscissa == pytest.approx(v.hf_loop.spectral_abscissa, rel=1e-6)
    assert not delay_independent_check(cl).stable_for_all_delays
    # the LMIs do not see Hf: the same plant without it gives the same gains, verified
    plain = design_eid_mrc(*hf_plant(), tracking="output", solver="CLARABEL")
    assert plain.success and plain.verification.hf_model == "none"
    assert plain.verification.hf_loop is None
    np.testing.assert_allclose(plain.Km, res.Km, rtol=1e-9)
    # without a spectrum only the delay-independent check is left, and it fails
    res = design_eid_mrc(
        plant,
        mrc,
        eid,
        tracking="output",
        solver="CLARABEL",
        raise_on_failure=False,
        spectrum=False,
    )
    assert res.status == "failed" and res.verification.hf_loop.spectral_abscissa is None
    assert "no stability evidence for the loop as simulated" in res.verification.reasons[0]
    assert "skipped (spectrum=False)" in res.verification.notes[0]


def test_linear_hf_slower_than_the_decay_rate_is_noted():
    plant, mrc, eid = hf_plant(LinearStateCoupling(9.0, 0, [1.0, 1.0, 1.0]))
    res = design_eid_mrc(plant, mrc, eid, tracking="output", decay_rate=0.3)
    v = res.verification
    assert res.success and v.spectral_abscissa < -0.3
    assert -0.3 < v.hf_loop.spectral_abscissa < 0
    assert any("certified for Hf = 0 only" in n for n in v.notes)


def test_general_hf_is_noted():
    plant, mrc, eid = hf_plant(lambda t, x: 0.1 * np.sin(x))
    res = design_eid_mrc(plant, mrc, eid, tracking="output")
    v = res.verification
    assert res.success and v.hf_model == "general" and v.hf_loop is None
    assert any("general callable" in n and "assumes Hf = 0" in n for n in v.notes)


def test_f18_with_its_linear_hf_stays_verified(f18_exact, f18_example):
    ex, v = f18_example, f18_exact.verification
    assert ex.plant.nonlinearity.gain == 0.1
    assert f18_exact.success and v.hf_model == "linear" and v.hf_loop.delay_independent
    cl = closed_loop(ex.plant, ex.mrc, ex.eid, f18_exact.gains, hf="linear")
    assert not np.array_equal(cl.A, f18_exact.closed_loop.A)
    check = delay_independent_check(cl)
    assert check.stable_for_all_delays
    assert check.peak == pytest.approx(v.hf_loop.delay_independent_peak, rel=1e-9)


# ---------------------------------------------------------------------------
# refusals


def test_structural_refusals():
    plant, mrc, eid = three_state_two_input()
    with pytest.raises(InfeasibleDesignError) as err:  # m = 2 < n = 3 in state tracking
        design_eid_mrc(plant, MRC(1.0, 5.0, channels=3), eid)
    assert err.value.status == "structural" and "rank(B1) = n" in err.value.hint
    bad_c = StochasticPlant(A=plant.A, B1=plant.B1, C=[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    with pytest.raises(InfeasibleDesignError, match="C B1 has rank 1"):  # relative degree 2
        design_eid_mrc(bad_c, mrc, eid, tracking="output")
    with pytest.raises(InfeasibleDesignError, match="Ae \\+ Be Ce") as err:  # marginal EID loop
        design_eid_mrc(plant, mrc, EIDFilter.first_order([40.0, 30.0], leak=0.0), tracking="output")
    assert err.value.status == "structural" and "leak" in err.value.hint
    # the paper formulation drops the term behind the rank argument: no refusal there
    check_structure(bad_c, mrc, eid, tracking="output", formulation="paper")


def test_uncontrollable_unstable_mode_is_infeasible():
    plant = StochasticPlant(A=[[1.0, 0.0], [0.0, -1.0]], B1=[[0.0], [1.0]], C=[[1.0, 1.0]])
    mrc, eid = MRC(1.0, 5.0), EIDFilter.first_order(20.0)
    with pytest.raises(InfeasibleDesignError) as err:
        design_eid_mrc(plant, mrc, eid, tracking="output")
    assert err.value.status == "structural" and "uncontrollable" in str(err.value)
    # the solver reaches the same verdict when the check is bypassed
    from eidmrc_toolbox.design.problem import DesignLMI

    assert DesignLMI(plant, mrc, eid, tracking="output").solve().startswith("infeasible")


@pytest.mark.parametrize(
    ("kw", "argument"),
    [
        (dict(sigma=0.0), "sigma"),
        (dict(gamma=-1e-6), "gamma"),
        (dict(eps="small"), "eps"),
        (dict(margin=float("nan")), "margin"),
        (dict(decay_rate=-0.1), "decay_rate"),
        (dict(solver="NOPE"), "solver"),
        (dict(solver="OSQP"), "solver"),  # installed, but no SDP support
        (dict(solver_options=[1]), "solver_options"),
        (dict(formulation="printed"), "formulation"),
        (dict(structure="exactly"), "structure"),
        (dict(objective="max"), "objective"),
        (dict(tracking="both"), "tracking"),
        (dict(gain_bound=-1.0), "gain_bound"),
        (dict(gain_weights=(1.0, 2.0)), "gain_weights"),
        (dict(gain_weights="ab"), "gain_weights"),
        (dict(gain_weights=[[1.0, 1.0, 1.0]]), "gain_weights"),
        (dict(gain_bound="a"), "gain_bound"),
        (dict(gain_bound=(1.0, 2.0)), "gain_bound"),
        (dict(gain_bound=True), "gain_bound"),
        (dict(gain_bound=(1.0, True, 1.0)), "gain_bound"),
        (dict(gain_weights=(1.0, 1.0, None)), "gain_weights"),
        (dict(solver_options={"bogus": 1}), "solver_options"),  # Clarabel: TypeError
        (dict(solver="SCS", solver_options={"bogus": 1}), "solver_options"),
        (dict(solver_options={"max_iter": "a"}), "solver_options"),
        (dict(solver_options={"solver": "SCS"}), "solver_options"),
        (dict(solver_options={1: 2}), "solver_options"),
        (dict(formulation=np.array(["exact", "paper"])), "formulation"),
        (dict(verify="no"), "verify"),
        (dict(raise_on_failure=1), "raise_on_failure"),
        (dict(accept_inaccurate="yes"), "accept_inaccurate"),
        (dict(spectrum="yes"), "spectrum"),
        (dict(spectrum=1), "spectrum"),
        (dict(spectrum_max_nodes=True), "spectrum_max_nodes"),
    ],
)
def test_bad_parameters_are_input_errors(f18_example, kw, argument):
    ex = f18_example
    with pytest.raises(InputError) as err:
        design_eid_mrc(ex.plant, ex.mrc, ex.eid, **kw)
    assert err.value.argument == argument


def test_wrong_specification_types(f18_example):
    ex = f18_example
    with pytest.raises(InputError) as err:
        design_eid_mrc(ex, ex.mrc, ex.eid)
    assert err.value.argument == "plant"


def test_unverified_result_is_labelled(f18_example):
    ex = f18_example
    res = design_eid_mrc(ex.plant, ex.mrc, ex.eid, verify=np.bool_(False))  # numpy bools work
    assert res.status == "unverified" and not res.success and res.verification is None


def test_type_error_without_solver_options_is_not_blamed_on_the_user(f18_example, monkeypatch):
    """A TypeError is the user's solver_options only when there are some."""
    from eidmrc_toolbox.design.problem import DesignLMI

    def broken(self, solver="CLARABEL", **options):
        raise TypeError("internal")

    monkeypatch.setattr(DesignLMI, "solve", broken)
    ex = f18_example
    with pytest.raises(TypeError, match="internal") as err:
        design_eid_mrc(ex.plant, ex.mrc, ex.eid)
    assert not isinstance(err.value, InputError)
    with pytest.raises(InputError) as err:
        design_eid_mrc(ex.plant, ex.mrc, ex.eid, solver_options={"max_iter": 10})
    assert err.value.argument == "solver_options" and "internal" in str(err.value)


@pytest.mark.parametrize(
    ("status", "words"),
    [
        ("optimal_inaccurate", "accept_inaccurate"),
        ("solver_error", "another solver"),
        ("unbounded", "another solver"),
    ],
)
def test_bad_solver_statuses_never_return_gains(f18_example, monkeypatch, status, words):
    from eidmrc_toolbox.design.problem import DesignLMI

    monkeypatch.setattr(DesignLMI, "solve", lambda self, solver="CLARABEL", **kw: status)
    ex = f18_example
    with pytest.raises(InfeasibleDesignError) as err:
        design_eid_mrc(ex.plant, ex.mrc, ex.eid)
    assert err.value.status == status and words in err.value.hint


def test_accepted_inaccurate_solve_still_goes_through_verification(f18_example, monkeypatch):
    from eidmrc_toolbox.design.problem import DesignLMI

    real = DesignLMI.solve
    monkeypatch.setattr(
        DesignLMI, "solve", lambda self, *a, **kw: real(self, *a, **kw) and "optimal_inaccurate"
    )
    ex = f18_example
    res = design_eid_mrc(ex.plant, ex.mrc, ex.eid, accept_inaccurate=True)
    assert res.success and res.verification.passed


def test_result_repr_html_and_json_round_trip(f18_exact, f18_example):
    from eidmrc_toolbox.design.designer import DesignResult

    res = f18_exact
    text = repr(res)
    assert len(text) < 1000 and "verified" in text
    html = res._repr_html_()
    assert html.startswith("<table") and "LMI max eigenvalue" in html
    ex = f18_example
    back = DesignResult.from_json(res.to_json(), ex.plant, ex.mrc, ex.eid)
    assert back.status == res.status and back.options == res.options
    np.testing.assert_array_equal(back.Ko, res.Ko)
    assert back.verification == res.verification
    np.testing.assert_array_equal(back.certificate.Y_tilde, res.certificate.Y_tilde)


def test_bad_clarabel_option_value_is_an_input_error_not_infeasible(f18_example):
    ex = f18_example
    with pytest.raises(InputError) as err:
        design_eid_mrc(ex.plant, ex.mrc, ex.eid, solver_options={"max_iter": -1})
    assert err.value.argument == "solver_options"


# the design layer, bottom to top: a module imports and calls only modules before it
LAYERS = [
    "solver_choice",
    "options",
    "structure",
    "riccati",
    "certificate",
    "affine",
    "problem",
    "matrices",
    "mean_square",
    "verification",
    "designer",
    "cutoff",
    "tuning",
]


def test_design_modules_import_only_lower_layers():
    import ast
    from pathlib import Path

    import eidmrc_toolbox.design as design

    root = Path(design.__file__).parent
    for i, name in enumerate(LAYERS):
        tree = ast.parse((root / f"{name}.py").read_text(encoding="utf-8"))
        used = {
            node.module.split(".")[0]
            for node in ast.walk(tree)
            if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module
        }
        assert used <= set(LAYERS[:i]), (name, used - set(LAYERS[:i]))
    assert sorted(LAYERS) == sorted(p.stem for p in root.glob("*.py") if p.stem != "__init__"), (
        "a new design module must take its place in LAYERS"
    )


@pytest.mark.parametrize("formulation", ["exact", "paper"])
def test_a_design_call_goes_down_the_layers(f18_example, formulation):
    """Calls the designer makes into the design layer: options, structure, problem, then
    verification; each module is entered in one stretch and never again after the next."""
    ex = f18_example
    calls = []

    def profile(frame, event, arg):
        if event != "call" or frame.f_back is None:
            return
        caller = frame.f_back.f_globals.get("__name__", "")
        callee = frame.f_globals.get("__name__", "")
        if caller == "eidmrc_toolbox.design.designer" and callee.startswith(
            "eidmrc_toolbox.design."
        ):
            module = callee.rsplit(".", 1)[-1]
            if module != "designer" and (not calls or calls[-1] != module):
                calls.append(module)

    sys.setprofile(profile)
    try:
        design_eid_mrc(
            ex.plant,
            ex.mrc,
            ex.eid,
            formulation=formulation,
            raise_on_failure=False,
            spectrum=False,
            solver="CLARABEL",  # one attempt: "auto" goes down again for its re-solve
        )
    finally:
        sys.setprofile(None)
    assert len(calls) == len(set(calls)), calls  # no module re-entered after handing on
    assert calls == sorted(calls, key=LAYERS.index), calls
    assert calls[0] == "options" and calls[-1] == "verification"
    assert ("mean_square" in calls) == (formulation == "paper")


def test_a_riccati_design_goes_down_the_layers(f18_example):
    """synthesis="riccati": options, the Riccati gains, the mean-square analysis, then
    verification (no structure check or LMI problem: they belong to the LMI synthesis)."""
    ex = f18_example
    calls = []

    def profile(frame, event, arg):
        if event != "call" or frame.f_back is None:
            return
        caller = frame.f_back.f_globals.get("__name__", "")
        callee = frame.f_globals.get("__name__", "")
        if caller == "eidmrc_toolbox.design.designer" and callee.startswith(
            "eidmrc_toolbox.design."
        ):
            module = callee.rsplit(".", 1)[-1]
            if module != "designer" and (not calls or calls[-1] != module):
                calls.append(module)

    sys.setprofile(profile)
    try:
        design_eid_mrc(ex.plant, ex.mrc, ex.eid, synthesis="riccati", report_margins=False)
    finally:
        sys.setprofile(None)
    assert calls == ["options", "riccati", "mean_square", "verification"], calls


def test_design_result_margins_agree_with_a_wide_grid(f18_example):
    """The disk margin in the verification report (loop-derived grid) matches loop_shape on
    a dense grid from 1e-2 to 1e10 rad/s to 5 %, for the LMI and the Riccati syntheses."""
    from eidmrc_toolbox.loop_response import loop_shape

    ex = f18_example
    wide = np.unique(np.r_[np.geomspace(1e-2, 1e10, 24001), ex.mrc.frequency_grid()])
    for synthesis in ("lmi", "riccati"):
        res = design_eid_mrc(ex.plant, ex.mrc, ex.eid, synthesis=synthesis)
        mg = res.margins
        ref = loop_shape(ex.plant, ex.mrc, ex.eid, res.gains, omega=wide)
        assert mg["disk_margin"] == pytest.approx(ref.disk_margin, rel=0.05), synthesis
        assert len(mg["channels"]) == ex.plant.m
        summary = res.summary()
        assert summary["verification"]["margins"]["disk_margin"] == mg["disk_margin"]
        assert "disk_margin=" in repr(res) and len(repr(res)) < 1000
        assert "input disk margin" in res._repr_html_()
