"""The design LMIs: affine assembly, derivation (18)-(23) against the closed loop, reductions."""

import numpy as np
import pytest

from eidmrc_toolbox import MRC, EIDFilter, InputError, StochasticPlant, closed_loop
from eidmrc_toolbox.design import affine
from eidmrc_toolbox.design import problem as lmi_mod
from eidmrc_toolbox.design.certificate import complete_y_tilde
from eidmrc_toolbox.design.matrices import (
    decoupled_residual,
    lmi_matrix,
    mean_square_matrix,
    reduced_indices,
)
from eidmrc_toolbox.design.mean_square import mean_square_lmi
from eidmrc_toolbox.design.problem import DesignLMI
from eidmrc_toolbox.spectrum import delay_spectrum


def output_plant():
    """n = 3 states, m = 2 inputs, q = 2 outputs, rank(C B1) = 2 (output tracking)."""
    plant = StochasticPlant(
        A=[[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -2.0, -1.5]],
        B1=[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
        C=[[1.0, 1.0, 0.0], [0.0, 1.0, 1.0]],
        AS=0.05 * np.eye(3),
    )
    return plant, MRC(1.0, [20.0, 10.0]), EIDFilter.first_order([40.0, 30.0])


# ---------------------------------------------------------------------------
# affine algebra


@pytest.mark.parametrize("dense", [True, False])
def test_affine_algebra_matches_numpy(rng, dense):
    s = affine.Space()
    s.symmetric("S", 3)
    s.full("W", 2, 3)
    s.dense = dense
    S, W = s.aff("S"), s.aff("W")
    x = rng.normal(size=s.size)
    Sv, Wv = s.value("S", x), s.value("W", x)
    np.testing.assert_array_equal(Sv, Sv.T)
    L, R = rng.normal(size=(4, 2)), rng.normal(size=(3, 5))
    np.testing.assert_allclose((L @ W @ R).value(x), L @ Wv @ R, atol=1e-12)
    np.testing.assert_allclose((2.0 * W - W + 1.0).T.value(x), Wv.T + 1.0, atol=1e-12)
    M = affine.sym_blocks({(0, 0): S, (0, 1): W.T, (1, 1): -np.eye(2)}, [3, 2], s.size, dense)
    np.testing.assert_allclose(M.value(x), np.block([[Sv, Wv.T], [Wv, -np.eye(2)]]), atol=1e-12)
    F = M.F.toarray() if not dense else M.F
    perm = affine._transpose_perm(5, 5)
    np.testing.assert_array_equal(F, F[perm])  # bitwise symmetric by construction


def test_dense_and_sparse_assembly_give_the_same_problem(f18_example, monkeypatch):
    ex = f18_example
    dense = DesignLMI(ex.plant, ex.mrc, ex.eid)
    monkeypatch.setattr(lmi_mod, "_DENSE_LIMIT", 0)
    sparse = DesignLMI(ex.plant, ex.mrc, ex.eid)
    assert dense.vars.dense and not sparse.vars.dense
    for (_, a), (_, b) in zip(dense._numeric_main, sparse._numeric_main, strict=True):
        np.testing.assert_allclose(a.F, b.F.toarray(), rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.c, b.c, atol=1e-12)


# ---------------------------------------------------------------------------
# derivation: the solver's blocks equal Ahat X~ + X~ Ahat' of the rebuilt loop


@pytest.mark.parametrize("gamma", [1.0, 1e-6])
def test_lyapunov_block_equals_closed_loop_f18(f18_example, gamma):
    ex = f18_example
    prob = DesignLMI(ex.plant, ex.mrc, ex.eid, gamma=gamma)
    assert prob.solve() == "optimal"
    cl = closed_loop(ex.plant, ex.mrc, ex.eid, prob.gains())
    Xt = prob.x_tilde()
    expected = cl.A @ Xt + Xt @ cl.A.T
    got = prob.lyapunov_expression().value
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-10 * np.abs(expected).max())
    # X~ has the paper's block structure diag(sigma X1, rho X~2, X3, gamma X4)
    np.testing.assert_allclose(Xt[6:, 6:], gamma * prob.value("X4"))
    assert np.all(Xt[:2, 2:] == 0)


def test_lyapunov_block_output_tracking_with_more_states_than_outputs():
    plant, mrc, eid = output_plant()
    prob = DesignLMI(plant, mrc, eid, tracking="output", decay_rate=0.05)
    assert prob.solve() == "optimal"
    cl = closed_loop(plant, mrc, eid, prob.gains(), tracking="output")
    Xt = prob.x_tilde()
    expected = cl.A @ Xt + Xt @ cl.A.T + 0.1 * Xt
    np.testing.assert_allclose(prob.lyapunov_block(), expected, atol=1e-10 * np.abs(expected).max())
    # the SVD structure: C X~2 = X2 C exactly, with X~2 = V blockdiag(X21, X22) V' (q < n)
    Xt2, X2 = prob.value("Xt2"), prob.value("X2")
    np.testing.assert_allclose(plant.C @ Xt2, X2 @ plant.C, atol=1e-12 * np.abs(Xt2).max())
    assert prob.value("X22").shape == (1, 1)


def test_relaxed_structure_only_approximates_W2_C():
    """With the beta LMI the solver's block uses W2 C, the loop L C X~2: they differ."""
    plant, mrc, eid = output_plant()
    prob = DesignLMI(
        plant, mrc, eid, tracking="output", structure="relaxed", formulation="paper", beta=1e-3
    )
    assert prob.solve() == "optimal"
    Xt2, X2 = prob.value("Xt2"), prob.value("X2")
    mismatch = plant.C @ Xt2 - X2 @ plant.C
    assert np.linalg.norm(mismatch, 2) ** 2 < 1e-3  # the beta LMI
    cl = closed_loop(plant, mrc, eid, prob.gains(), tracking="output")
    Xt = prob.x_tilde()
    true = cl.A @ Xt + Xt @ cl.A.T
    L = prob.gains().L
    # the only discrepancy is rho L (C X~2 - X2 C) in the xo-xd and xd-xd blocks
    gap = true - prob.lyapunov_block()
    np.testing.assert_allclose(gap[:3, 3:6], L @ mismatch, atol=1e-9 * np.abs(true).max())


# ---------------------------------------------------------------------------
# reductions


def test_noise_reduction_is_exact(f18_example, rng):
    """R G4^{-1} R' with G4 = (J' Pi^{-1} J)^{-1} equals X~ AShat' X~^{-1} AShat X~."""
    ex = f18_example
    cl = closed_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains)
    blocks = []
    for size in (2, 2, 2, 2):
        Z = rng.normal(size=(size, size))
        blocks.append(Z @ Z.T + size * np.eye(size))
    Xt = np.zeros((8, 8))
    for i, B in enumerate(blocks):
        Xt[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = B
    full = Xt @ cl.As.T @ np.linalg.solve(Xt, cl.As @ Xt)
    d = lmi_mod._data(ex.plant, ex.mrc, ex.eid, "state", 1.0, 1.0, 1.0)
    assert d.r == 1  # the F-18 AS has rank one: one noise row instead of n + k = 4
    J = np.vstack([d.Fl, -d.T @ d.Fl])
    Pi = np.zeros((4, 4))
    Pi[:2, :2], Pi[2:, 2:] = blocks[1], blocks[3]
    G4 = np.linalg.inv(J.T @ np.linalg.solve(Pi, J))
    R = np.vstack([blocks[0] @ d.Fr, blocks[1] @ d.Fr, np.zeros((4, 1))])
    np.testing.assert_allclose(R @ np.linalg.solve(G4, R.T), full, rtol=1e-10, atol=1e-12)


def test_completed_certificate_satisfies_the_full_lmi(f18_example):
    """Reductions 1-2: the reduced rows <= -delta I imply (E) with Yi = (2/delta) X~i^2.

    The completed ``Y~`` is huge (``Qb`` tiny on xo, xd, xe), so (E) itself cannot be
    checked in double precision; its Schur complement on the dropped rows can.
    """
    ex = f18_example
    prob = DesignLMI(ex.plant, ex.mrc, ex.eid, gamma=1e-6)
    assert prob.solve() == "optimal"
    cl = closed_loop(ex.plant, ex.mrc, ex.eid, prob.gains())
    Xt, Y4 = prob.x_tilde(), prob.value("Y4")
    Y = np.eye(8)
    Y[6:, 6:] = Y4
    M = lmi_matrix(cl, Xt, Y)
    assert M.shape == (32, 32)
    idx = reduced_indices(cl)
    lam = np.linalg.eigvalsh(M[np.ix_(idx, idx)])[-1]
    assert lam < -prob.margin
    assert decoupled_residual(cl) == 0.0
    Yc = complete_y_tilde(Xt, Y4, -lam)
    np.testing.assert_array_equal(Yc[6:, 6:], Y4)
    # the dropped Q rows [X~i, -Yi] add X~i Yi^{-1} X~i = (delta / 2) I to the kept block
    added = Xt[:6, :6] @ np.linalg.solve(Yc[:6, :6], Xt[:6, :6])
    np.testing.assert_allclose(added, -0.5 * lam * np.eye(6), atol=1e-6 * abs(lam))
    schur = M[np.ix_(idx, idx)].copy()
    schur[:6, :6] += added
    assert np.linalg.eigvalsh(schur)[-1] <= 0.5 * lam
    # the other dropped rows (delayed xo, xd, xe; noise rows of xo, xe) are -Yi, -X~i only
    full = lmi_matrix(cl, Xt, Yc)
    drop = np.setdiff1d(np.arange(32), np.r_[idx, 24:30])
    np.testing.assert_array_equal(full[np.ix_(drop, idx)], 0.0)


def test_paper_lmi_has_no_Q_row(f18_example):
    cl = closed_loop(f18_example.plant, f18_example.mrc, f18_example.eid, f18_example.paper_gains)
    M = lmi_matrix(cl, np.eye(8), np.eye(8), formulation="paper")
    assert M.shape == (24, 24)
    assert reduced_indices(cl, "paper").size == 8 + 2 + 2 + 2
    with pytest.raises(InputError):
        lmi_matrix(cl, np.eye(8), np.eye(8), formulation="printed")


# ---------------------------------------------------------------------------
# parameters, DPP and analysis


def test_parametric_problem_is_dpp_and_resolves_like_a_fresh_build(f18_example):
    ex = f18_example
    par = DesignLMI(ex.plant, ex.mrc, ex.eid, gamma=1e-6, parametric=True)
    assert par.problem.is_dpp()
    par.set_parameters(wm_scale=0.5, decay_rate=0.02)
    assert par.solve() == "optimal"
    np.testing.assert_allclose(par.wm, 0.5 * ex.mrc.wm)
    mrc = ex.mrc.with_cutoff_scale(0.5)
    fresh = DesignLMI(ex.plant, mrc, ex.eid, gamma=1e-6, decay_rate=0.02)
    # same LMI data: the parametric main LMI at the solution equals the fresh one there
    np.testing.assert_allclose(
        par.main_lmi_value(),
        fresh._numeric_main[0][1].value(np.asarray(par.x.value)),
        atol=1e-9 * np.abs(par.main_lmi_value()).max(),
    )
    cl = closed_loop(ex.plant, mrc, ex.eid, par.gains())
    assert delay_spectrum(cl, count=2).abscissa < -0.02


def test_gain_caps_bound_the_gains(f18_example):
    ex = f18_example
    prob = DesignLMI(ex.plant, ex.mrc, ex.eid, gain_bound=(800.0, 600.0, 300.0), decay_rate=1e-3)
    assert prob.solve() == "optimal"
    g = prob.gains()
    for K, cap in zip((g.Ko, g.Km, g.L), (800.0, 600.0, 300.0), strict=True):
        assert np.linalg.norm(K, 2) <= cap * (1 + 1e-6)
    prob.set_gain_cap(10.0)  # min-gain designs at this decay rate need about 250
    assert prob.solve() == "infeasible"


def test_mean_square_analysis_certifies_the_paper_gains(f18_example):
    ex = f18_example
    cl = closed_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains)
    prob, Pb, Qm = mean_square_lmi(cl)
    prob.solve(solver="CLARABEL")
    assert prob.status == "optimal"
    assert np.linalg.eigvalsh(mean_square_matrix(cl, Pb.value, Qm.value))[-1] < 0


def test_bad_names_are_input_errors(f18_example):
    ex = f18_example
    for kw in (dict(formulation="printed"), dict(structure="none")):
        with pytest.raises(InputError) as err:
            DesignLMI(ex.plant, ex.mrc, ex.eid, **kw)
        assert err.value.argument == next(iter(kw))
    prob = DesignLMI(ex.plant, ex.mrc, ex.eid)
    with pytest.raises(InputError):
        prob.gains()  # not solved yet
    with pytest.raises(InputError):
        prob.set_parameters(wm_scale=2.0)  # not parametric
