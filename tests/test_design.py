"""design_eid_mrc: verified gains, honest failures, structural refusals, bad input."""

import dataclasses
import json

import numpy as np
import pytest

from eidmrc_toolbox import (
    MRC,
    EIDFilter,
    InfeasibleDesignError,
    InputError,
    StochasticPlant,
    VerificationError,
    closed_loop,
)
from eidmrc_toolbox.design import check_structure, design_eid_mrc, sdp_solvers
from eidmrc_toolbox.lmi import lmi_matrix, reduced_indices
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
    plant = StochasticPlant(A=[[0.0, 1.0], [-2.0, -0.5]], B1=[[0.0], [1.0]], C=[[1.0, 0.2]],
                            AS=[[0.0, 0.0], [0.1, 0.05]])
    return plant, MRC(2.0, 10.0), EIDFilter.first_order(50.0, gain=0.98)


def three_state_two_input():
    plant = StochasticPlant(
        A=[[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -2.0, -1.5]],
        B1=[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
        C=[[1.0, 1.0, 0.0], [0.0, 1.0, 1.0]],
        AS=0.05 * np.eye(3),
    )
    return plant, MRC(1.0, [20.0, 10.0]), EIDFilter.first_order([40.0, 30.0], gain=0.98)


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
    Y = np.eye(8)
    Y[6:, 6:] = cert.blocks["Y4"]
    M = lmi_matrix(cl, cert.X_tilde, Y)
    idx = reduced_indices(cl)
    assert np.linalg.eigvalsh(M[np.ix_(idx, idx)])[-1] == pytest.approx(v.lmi_max_eig)
    np.testing.assert_allclose(cert.P_bar @ cert.X_tilde, np.eye(8), atol=1e-8)
    # gains from (18): Ko X1 = W1, Km X4 = W3, L X2 = W2
    b = cert.blocks
    np.testing.assert_allclose(res.Ko @ b["X1"], b["W1"], rtol=1e-9, atol=1e-9 * abs(b["W1"]).max())
    np.testing.assert_allclose(res.Km @ b["X4"], b["W3"], rtol=1e-9, atol=1e-9 * abs(b["W3"]).max())
    np.testing.assert_allclose(res.L @ b["X2"], b["W2"], rtol=1e-9, atol=1e-9 * abs(b["W2"]).max())
    assert res.solver.status == "optimal" and res.solver.solver == "CLARABEL"
    assert res.solver.lmi_dimension == 8 + 2 + 1 + 2  # psi, delayed xm, rank(AS) = 1, Q row
    assert res.timings.total == pytest.approx(
        res.timings.build + res.timings.solve + res.timings.verify)
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.status = "x"
    digest = json.loads(json.dumps(res.summary()))
    assert digest["status"] == "verified"
    assert digest["gain_norms"]["Km"] == pytest.approx(np.linalg.norm(res.Km, 2))
    assert digest["verification"]["passed"] is True


def test_sigma_rho_gamma_do_not_change_the_exact_design(f18_exact, f18_example):
    """They only rescale the blocks of X~, and the solver works in the scaled blocks."""
    ex = f18_example
    res = design_eid_mrc(ex.plant, ex.mrc, ex.eid, sigma=3.0, rho=0.2, gamma=1.0)
    for a, b in zip((res.Ko, res.Km, res.L), (f18_exact.Ko, f18_exact.Km, f18_exact.L),
                    strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-6)
    np.testing.assert_allclose(res.certificate.blocks["X4"] * 1.0,
                               f18_exact.certificate.blocks["X4"] * 1e-6, rtol=1e-6)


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
    assert res.verification.spectral_abscissa < -0.01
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
    shifted = delay_independent_check_matrices(cl.A + 0.2 * np.eye(8),
                                               np.exp(0.2 * cl.delay) * cl.Ad)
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
    res = design_eid_mrc(plant, mrc, eid, tracking="output", objective="min_gain",
                         decay_rate=0.05)
    assert res.success
    assert res.verification.structure_residual < 1e-12  # q = 2 < n = 3: X22 is 1 x 1
    assert res.certificate.blocks["X22"].shape == (1, 1)
    assert res.verification.spectral_abscissa < -0.05
    assert res.options["tracking"] == "output"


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
            design_eid_mrc(plant, mrc, eid, tracking="output", solver=solver, gain_bound=0.1,
                           decay_rate=0.05, solver_options=options)
        assert err.value.status.startswith("infeasible")
    # SCS's looser solution still passes the solver-independent LMI check by a wide margin
    assert results["SCS"].verification.lmi_max_eig < -1e-3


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
    with pytest.raises(InfeasibleDesignError, match="Ae \\+ Be Ce"):  # unit DC gain filter
        design_eid_mrc(plant, mrc, EIDFilter.first_order([40.0, 30.0]), tracking="output")
    # the paper formulation drops the term behind the rank argument: no refusal there
    check_structure(bad_c, mrc, eid, tracking="output", formulation="paper")


def test_uncontrollable_unstable_mode_is_infeasible():
    plant = StochasticPlant(A=[[1.0, 0.0], [0.0, -1.0]], B1=[[0.0], [1.0]], C=[[1.0, 1.0]])
    mrc, eid = MRC(1.0, 5.0), EIDFilter.first_order(20.0, gain=0.95)
    with pytest.raises(InfeasibleDesignError) as err:
        design_eid_mrc(plant, mrc, eid, tracking="output")
    assert err.value.status == "structural" and "uncontrollable" in str(err.value)
    # the solver reaches the same verdict when the check is bypassed
    from eidmrc_toolbox.lmi import DesignLMI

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
    res = design_eid_mrc(ex.plant, ex.mrc, ex.eid, verify=False)
    assert res.status == "unverified" and not res.success and res.verification is None


@pytest.mark.parametrize(("status", "words"), [("optimal_inaccurate", "accept_inaccurate"),
                                               ("solver_error", "another solver"),
                                               ("unbounded", "another solver")])
def test_bad_solver_statuses_never_return_gains(f18_example, monkeypatch, status, words):
    import eidmrc_toolbox.design as design

    monkeypatch.setattr(design, "_solve", lambda lmi, opts: status)
    ex = f18_example
    with pytest.raises(InfeasibleDesignError) as err:
        design.design_eid_mrc(ex.plant, ex.mrc, ex.eid)
    assert err.value.status == status and words in err.value.hint


def test_accepted_inaccurate_solve_still_goes_through_verification(f18_example, monkeypatch):
    import eidmrc_toolbox.design as design

    real = design._solve
    monkeypatch.setattr(design, "_solve", lambda lmi, opts: real(lmi, opts) and
                        "optimal_inaccurate")
    ex = f18_example
    res = design.design_eid_mrc(ex.plant, ex.mrc, ex.eid, accept_inaccurate=True)
    assert res.success and res.verification.passed
