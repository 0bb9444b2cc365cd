"""verify(): every rejection path, by perturbing gains or certificates; a saved certificate
is checked in a process that cannot import cvxpy."""

import dataclasses
import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from eidmrc_toolbox import MRC, EIDFilter, Gains, InputError, StochasticPlant, closed_loop
from eidmrc_toolbox.design import verification
from eidmrc_toolbox.design.designer import design_eid_mrc
from eidmrc_toolbox.design.options import DesignOptions
from eidmrc_toolbox.design.verification import verify


def siso_output():
    """n = 2, m = q = k = 1, output tracking: a small loop whose spectrum converges."""
    plant = StochasticPlant(
        A=[[0.0, 1.0], [-2.0, -0.5]],
        B1=[[0.0], [1.0]],
        C=[[1.0, 0.2]],
        AS=[[0.0, 0.0], [0.1, 0.05]],
    )
    return plant, MRC(2.0, 10.0), EIDFilter.first_order(50.0)


@pytest.fixture(scope="module")
def design():
    plant, mrc, eid = siso_output()
    res = design_eid_mrc(plant, mrc, eid, tracking="output", verify=False)
    return plant, mrc, eid, res


def loop(design, gains):
    plant, mrc, eid, _ = design
    return closed_loop(plant, mrc, eid, gains, tracking="output")


def observer_error_roots(plant, eid, L):
    """Eigenvalues of the (xd, xe) block written from the specifications.

    Its rows involve no delay and no other state (xd' = (A - L C) xd - B1 Ce xe,
    xe' = Be B1+ L C xd + (Ae + Be Ce) xe), so they are roots of the delay system
    whatever the period: an independent lower bound on its spectral abscissa.
    """
    M = np.block(
        [
            [plant.A - L @ plant.C, -plant.B1 @ eid.Ce],
            [eid.Be @ plant.B1_pinv @ L @ plant.C, eid.Ae + eid.Be @ eid.Ce],
        ]
    )
    return np.linalg.eigvals(M)


def test_the_design_passes(design):
    _, _, _, res = design
    rep = verify(res.closed_loop, res.certificate, DesignOptions(spectrum=True))
    assert rep.passed and rep.reasons == ()
    assert rep.lmi_max_eig <= -0.5 * rep.margin and rep.full_lmi_max_eig < 0


def test_lmi_eigenvalue_above_half_the_margin(design):
    """A certificate claiming a margin larger than its LMI has is refused for exactly that."""
    _, _, _, res = design
    lam = verify(res.closed_loop, res.certificate).lmi_max_eig
    claim = dataclasses.replace(res.certificate, margin=-4.0 * lam)  # needs lam <= 2 lam
    rep = verify(res.closed_loop, claim)
    assert not rep.passed
    assert any("> -margin/2" in r for r in rep.reasons)
    assert rep.lmi_max_eig == pytest.approx(lam, rel=1e-12)


def test_perturbed_gains_fail_the_rebuilt_lmi(design):
    _, _, _, res = design
    g = res.gains
    rep = verify(loop(design, Gains(Ko=1.5 * g.Ko, Km=g.Km, L=g.L)), res.certificate)
    assert any("rebuilt from the closed loop has max eigenvalue" in r for r in rep.reasons)


def test_completed_y_blocks_are_checked_against_the_full_lmi(design):
    """Shrinking Y1..Y3 leaves the reduced rows untouched but breaks the full LMI (E)."""
    _, _, _, res = design
    cert = res.certificate
    lam = verify(res.closed_loop, cert).lmi_max_eig
    Y = cert.Y_tilde.copy()
    lead = Y.shape[0] - cert.Y4.shape[0]
    # X~i Yi^{-1} X~i = (delta / 2) I grows to 10 |lam| I: far more than the reduced rows spare
    Y[:lead, :lead] *= cert.delta / (20.0 * abs(lam))
    rep = verify(res.closed_loop, dataclasses.replace(cert, Y_tilde=Y))
    assert rep.lmi_max_eig == pytest.approx(lam, rel=1e-12)
    assert rep.full_lmi_max_eig > 0
    assert [r for r in rep.reasons if "full exact LMI" in r] == list(rep.reasons)


def test_certificate_not_positive_definite(design):
    _, _, _, res = design
    cert = res.certificate
    Y = cert.Y_tilde.copy()
    Y[0, 0] = -abs(Y[0, 0])
    rep = verify(res.closed_loop, dataclasses.replace(cert, Y_tilde=Y))
    assert any("certificate not positive definite" in r for r in rep.reasons)
    assert rep.certificate_min_eig < 0


def test_coupled_dropped_rows(design):
    """A delayed term on xo breaks reduction 1 (Bhat acts on xm only)."""
    _, _, _, res = design
    cl = res.closed_loop
    Ad = np.array(cl.Ad)
    Ad[0, 0] = 0.1
    rep = verify(dataclasses.replace(cl, Ad=Ad), res.certificate)
    assert rep.decoupled_residual == pytest.approx(0.1)
    assert any("rows dropped by the reductions are coupled" in r for r in rep.reasons)


def test_unstable_loop_fails_on_its_spectrum(design):
    """Negating L makes the delay-free (xd, xe) block unstable: a root known in closed form."""
    plant, _, eid, res = design
    g = res.gains
    bad = Gains(Ko=g.Ko, Km=g.Km, L=-g.L)
    root = observer_error_roots(plant, eid, bad.L).real.max()
    assert root > 1.0
    rep = verify(loop(design, bad), res.certificate, DesignOptions(spectrum=True))
    assert rep.spectrum_converged
    assert rep.spectral_abscissa >= root - 1e-9
    assert any("is not below -decay_rate" in r for r in rep.reasons)


def test_no_stability_evidence_without_spectrum(design):
    res = design[3]
    g = res.gains
    rep = verify(
        loop(design, Gains(Ko=g.Ko, Km=g.Km, L=-g.L)),
        res.certificate,
        DesignOptions(spectrum=False),
    )
    assert not rep.delay_independent
    assert any("no stability evidence" in r for r in rep.reasons)


def test_marginal_design(design, monkeypatch):
    """An exact certificate implies stability for every delay; if the delay-independent test
    still fails (only possible numerically, so it is forced here), the design is marginal."""
    _, _, _, res = design
    real = verification.delay_independent_check_matrices

    def failing(A, Ad):
        return dataclasses.replace(real(A, Ad), stable_for_all_delays=False)

    monkeypatch.setattr(verification, "delay_independent_check_matrices", failing)
    rep = verify(res.closed_loop, res.certificate, DesignOptions(spectrum=True))
    assert rep.lmi_max_eig <= -0.5 * rep.margin
    assert any("numerically marginal design" in r for r in rep.reasons)


def test_decay_rate_claim_beyond_the_rightmost_root(design):
    _, _, _, res = design
    rep0 = verify(res.closed_loop, res.certificate, DesignOptions(spectrum=True))
    alpha = -2.0 * rep0.spectral_abscissa
    claim = dataclasses.replace(res.certificate, decay_rate=alpha)
    rep = verify(res.closed_loop, claim, DesignOptions(spectrum=True))
    assert any(f"-decay_rate = {-alpha:.4g}" in r for r in rep.reasons)


def test_paper_certificate_needs_a_mean_square_certificate(design):
    _, _, _, res = design
    claim = dataclasses.replace(res.certificate, formulation="paper")
    rep = verify(res.closed_loop, claim)
    assert rep.mean_square_source == "none"
    assert any("mean-square stability not certified" in r for r in rep.reasons)


def test_unstable_loop_with_linear_hf(design):
    """The same gains on the plant with a destabilising Hf = 100 x1 (along x2)."""
    from eidmrc_toolbox.plant import LinearStateCoupling
    from eidmrc_toolbox.spectrum import delay_spectrum

    plant, mrc, eid, res = design
    coupled = dataclasses.replace(plant, nonlinearity=LinearStateCoupling(100.0, 0, [0.0, 1.0]))
    hf = closed_loop(coupled, mrc, eid, res.gains, tracking="output", hf="linear")
    assert delay_spectrum(hf, strict=False).abscissa > 1.0  # the truth: unstable
    rep = verify(res.closed_loop, res.certificate, hf_loop=hf)
    assert rep.hf_model == "linear"
    assert any("with the plant's linear Hf" in r and "unstable" in r for r in rep.reasons)


def test_certificate_of_the_wrong_size_is_an_input_error(design, f18_example):
    _, _, _, res = design
    ex = f18_example
    cl = closed_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains)
    with pytest.raises(InputError) as err:
        verify(cl, res.certificate)
    assert err.value.argument == "certificate"


def test_saved_certificate_is_verified_where_cvxpy_cannot_be_imported(tmp_path, f18_example):
    ex = f18_example
    res = design_eid_mrc(ex.plant, ex.mrc, ex.eid, verify=False)
    res.certificate.save(tmp_path / "certificate.json")
    (tmp_path / "gains.json").write_text(json.dumps(res.gains.as_dict()))
    script = textwrap.dedent(
        f"""
        import json, sys
        sys.modules["cvxpy"] = None  # any import of cvxpy now raises ImportError
        from eidmrc_toolbox import Gains, closed_loop
        from eidmrc_toolbox.design import Certificate, verify
        from eidmrc_toolbox.examples import f18

        ex = f18()
        gains = Gains(**json.load(open({str(tmp_path / "gains.json")!r})))
        cert = Certificate.load({str(tmp_path / "certificate.json")!r})
        report = verify(closed_loop(ex.plant, ex.mrc, ex.eid, gains), cert)
        assert sys.modules["cvxpy"] is None
        print(json.dumps([report.passed, report.lmi_max_eig]))
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=300, check=True
    )
    passed, lam = json.loads(out.stdout.strip().splitlines()[-1])
    assert passed is True
    assert lam == pytest.approx(verify(res.closed_loop, res.certificate).lmi_max_eig, rel=1e-9)


def test_decay_rate_claim_within_the_spectrum_accuracy_is_not_verified(design):
    """abscissa < -alpha by 1e-13 of the root's size is inside the roots' accuracy (1e-13):
    the claim is refused, as a root on the axis is not called stable."""
    _, _, _, res = design
    rep0 = verify(res.closed_loop, res.certificate, DesignOptions(spectrum=True))
    a = rep0.spectral_abscissa
    assert a < -0.1
    alpha = -a * (1.0 - 1e-13)  # -alpha lies 1e-13 |a| right of the rightmost root
    assert a < -alpha  # what the check without the tolerance accepted
    claim = dataclasses.replace(res.certificate, decay_rate=alpha)
    rep = verify(res.closed_loop, claim, DesignOptions(spectrum=True))
    assert any(f"-decay_rate = {-alpha:.4g}" in r for r in rep.reasons)
