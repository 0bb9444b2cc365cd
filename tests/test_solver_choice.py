"""solver="auto": the size rule, the re-solve after a refusal, the record, SCS's direct path."""

import json

import numpy as np
import pytest

from eidmrc_toolbox import MRC, EIDFilter, InfeasibleDesignError, StochasticPlant
from eidmrc_toolbox.design.designer import Designer, DesignResult, design_eid_mrc
from eidmrc_toolbox.design.options import DesignOptions
from eidmrc_toolbox.design.problem import build_problem
from eidmrc_toolbox.design.solver_choice import (
    AUTO_CLARABEL_MAX_DIMENSION,
    SCS_SETTINGS,
    choose_solver,
    solver_plan,
    solver_settings,
)
from eidmrc_toolbox.errors import VerificationError
from eidmrc_toolbox.spectrum import delay_independent_check_matrices


def random_plant(n, seed):
    """State tracking with m = n (rank(B1) = n), q = n, full-rank AS: main LMI 7n x 7n."""
    rng = np.random.default_rng(seed)
    plant = StochasticPlant(
        A=rng.normal(size=(n, n)) / np.sqrt(n) - 0.5 * np.eye(n),
        B1=rng.normal(size=(n, n)),
        C=rng.normal(size=(n, n)),
        AS=0.1 * rng.normal(size=(n, n)) / np.sqrt(n),
    )
    return plant, MRC(2.0, rng.uniform(1.0, 10.0, n)), EIDFilter.first_order(rng.uniform(20, 50, n))


def generator_max_eig(cl, Pb, Qb):
    """Diagonally scaled Ito generator (21) of the functional (19) in Pb = X~^-1, Qb = Y~^-1,
    written here from the closed-loop matrices (no reduction, no Schur complement)."""
    A, Ad, As = cl.A, cl.Ad, cl.As
    omega = np.block([[Pb @ A + A.T @ Pb + Qb + As.T @ Pb @ As, Pb @ Ad], [Ad.T @ Pb, -Qb]])
    omega = 0.5 * (omega + omega.T)
    d = 1.0 / np.sqrt(np.abs(np.diag(omega)))
    return float(np.linalg.eigvalsh(d[:, None] * omega * d[None, :])[-1])


# ---------------------------------------------------------------------------
# the rule


def test_rule_by_size():
    limit = AUTO_CLARABEL_MAX_DIMENSION
    assert choose_solver(1) == choose_solver(limit) == "CLARABEL"
    assert choose_solver(limit + 1) == choose_solver(7 * 32) == "SCS"
    assert solver_plan("auto", limit) == ("CLARABEL", "SCS")
    assert solver_plan("auto", limit + 1) == ("SCS", "CLARABEL")
    assert solver_plan("SCS", 10) == ("SCS",)  # an explicit name is used alone
    assert DesignOptions().solver == "auto" and DesignOptions(solver="AUTO").solver == "auto"
    assert DesignOptions(solver="scs").solver == "SCS"


def test_designer_plan_follows_the_main_lmi_size(f18_example):
    ex = f18_example
    small = Designer(ex.plant, ex.mrc, ex.eid, DesignOptions())
    assert small.problem.main_lmi_dim <= AUTO_CLARABEL_MAX_DIMENSION
    assert small.plan == ("CLARABEL", "SCS")
    n = AUTO_CLARABEL_MAX_DIMENSION // 7 + 1  # the first benchmark size above the threshold
    large = Designer(*random_plant(n, seed=1), DesignOptions())
    assert large.problem.main_lmi_dim == 7 * n > AUTO_CLARABEL_MAX_DIMENSION
    assert large.plan == ("SCS", "CLARABEL")
    assert Designer(*random_plant(n, seed=1), DesignOptions(solver="CLARABEL")).plan == (
        "CLARABEL",
    )


def test_scs_settings_are_defaults_the_user_overrides():
    assert solver_settings("SCS", None) == SCS_SETTINGS
    assert solver_settings("SCS", {"max_iters": 7})["max_iters"] == 7
    assert solver_settings("SCS", {"max_iters": 7})["eps_abs"] == SCS_SETTINGS["eps_abs"]
    assert solver_settings("CLARABEL", None) == {}


# ---------------------------------------------------------------------------
# refusal, re-solve, record


def test_a_refused_first_result_is_resolved_by_the_other_solver_and_recorded():
    plant, mrc, eid = random_plant(4, seed=4)  # main LMI 28: Clarabel first
    # two interior-point iterations: a solution far from feasible, which the verifier refuses
    kw = dict(solver_options={"max_iter": 2}, accept_inaccurate=True, report_margins=False)
    res = design_eid_mrc(plant, mrc, eid, **kw)
    first, second = res.attempts
    assert (first.solver, first.status, first.verified) == ("CLARABEL", "user_limit", False)
    assert "rebuilt from the closed loop" in first.reason
    assert (second.solver, second.verified, second.reason) == ("SCS", True, "")
    assert res.success and res.solver.solver == "SCS" and res.options.solver == "auto"
    assert first.time > 0 and second.time > 0
    # the returned gains are certified by a second construction of the generator
    cert = res.certificate
    assert generator_max_eig(res.closed_loop, cert.P_bar, cert.Q_bar) < 0
    # recorded in the summary, the repr and the JSON round trip
    assert [a["solver"] for a in json.loads(json.dumps(res.summary()))["attempts"]] == [
        "CLARABEL",
        "SCS",
    ]
    assert "after 1 refused" in repr(res) and "attempt 1" in res._repr_html_()
    back = DesignResult.from_json(res.to_json(), plant, mrc, eid)
    assert back.attempts == res.attempts
    # a file written before attempts were recorded still loads
    old = json.loads(res.to_json())
    del old["attempts"]
    assert DesignResult.from_json(json.dumps(old), plant, mrc, eid).attempts == ()


def test_a_failed_first_solve_is_resolved_and_recorded():
    plant, mrc, eid = random_plant(4, seed=4)
    res = design_eid_mrc(plant, mrc, eid, solver_options={"max_iter": 2}, report_margins=False)
    first, second = res.attempts
    assert (first.solver, first.status, first.verified) == ("CLARABEL", "user_limit", None)
    assert "solver failed" in first.reason
    assert second.solver == "SCS" and second.verified and res.success


def test_an_explicit_solver_is_not_resolved():
    plant, mrc, eid = random_plant(4, seed=4)
    kw = dict(
        solver="CLARABEL",
        solver_options={"max_iter": 2},
        accept_inaccurate=True,
        report_margins=False,
        spectrum=False,  # the LMI check refuses these gains; their spectrum only costs time
    )
    with pytest.raises(VerificationError, match="rebuilt from the closed loop"):
        design_eid_mrc(plant, mrc, eid, **kw)
    res = design_eid_mrc(plant, mrc, eid, raise_on_failure=False, **kw)
    assert res.status == "failed" and len(res.attempts) == 1
    assert res.attempts[0].verified is False


def test_an_infeasibility_verdict_is_not_resolved(f18_example):
    ex = f18_example
    with pytest.raises(InfeasibleDesignError) as err:
        design_eid_mrc(ex.plant, ex.mrc, ex.eid, gain_bound=1e-3, report_margins=False)
    assert err.value.status == "infeasible" and "re-solve" not in str(err.value)


# ---------------------------------------------------------------------------
# second solver as second method


@pytest.fixture(scope="module")
def mid_size():
    """n = 8 (main LMI 56), decay rate 0.05; its smallest common cap kappa is about 8
    (min_gain bisections: Clarabel 7.9, SCS 8.4)."""
    return random_plant(8, seed=8), 0.05


@pytest.mark.parametrize("solver", ["CLARABEL", "SCS"])
def test_both_solvers_give_verified_gains_with_the_certified_bounds(mid_size, solver):
    (plant, mrc, eid), alpha = mid_size
    cap = 10.5
    res = design_eid_mrc(
        plant, mrc, eid, solver=solver, gain_bound=cap, decay_rate=alpha, report_margins=False
    )
    assert res.success and res.solver.solver == solver
    # the certified quantities, each checked outside the design code:
    # gain caps (the certificate implies ||K|| <= cap)
    assert max(res.gain_norms().values()) <= cap * (1 + 1e-6)
    # decay rate: every root of the loop shifted by alpha is stable for every delay
    cl = res.closed_loop
    shifted = delay_independent_check_matrices(
        cl.A + alpha * np.eye(cl.order), np.exp(alpha * cl.delay) * cl.Ad
    )
    assert shifted.stable_for_all_delays
    # mean-square stability: the generator of (19) is negative definite
    cert = res.certificate
    assert generator_max_eig(cl, cert.P_bar, cert.Q_bar) < 0


@pytest.mark.parametrize("solver", ["CLARABEL", "SCS"])
def test_both_solvers_refuse_a_cap_below_the_smallest_gains(mid_size, solver):
    (plant, mrc, eid), alpha = mid_size
    with pytest.raises(InfeasibleDesignError) as err:
        design_eid_mrc(
            plant, mrc, eid, solver=solver, gain_bound=5.5, decay_rate=alpha, report_margins=False
        )
    # Clarabel 0.11.1 reports this certificate of infeasibility as inaccurate
    assert err.value.status in ("infeasible", "infeasible_inaccurate")


# ---------------------------------------------------------------------------
# SCS's direct path solves the same problem cvxpy holds


@pytest.mark.parametrize("kw", [{}, {"gain_bound": 50.0}, {"formulation": "paper"}])
def test_direct_scs_solution_satisfies_the_cvxpy_constraints(kw):
    plant, mrc, eid = random_plant(3, seed=3)
    lmi = build_problem(plant, mrc, eid, DesignOptions(**kw))
    assert lmi.solve("SCS", **SCS_SETTINGS) == "optimal"
    assert lmi.num_iters > 0 and lmi.solve_time > 0
    # cvxpy evaluates its own constraint objects at the direct solution
    main, aux = lmi.constraints
    scale = max(1.0, float(np.abs(lmi.x.value).max()))
    assert main.violation().max() <= 1e-6 * scale
    assert aux.violation().max() <= 1e-6 * scale
    assert np.linalg.eigvalsh(lmi.main_lmi_value())[-1] <= -lmi.margin * (1 - 1e-3)
