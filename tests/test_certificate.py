"""The certificate: completion with a fixed delta, independent of verification; JSON."""

import numpy as np

from eidmrc_toolbox.design.certificate import Certificate, complete_y_tilde, completion_delta
from eidmrc_toolbox.design.designer import design_eid_mrc


def test_completion_adds_exactly_delta_over_two(rng):
    """``X~i Yi^{-1} X~i = (delta / 2) I`` for the completed blocks (reduction 2)."""
    n_lead, k, delta = 5, 2, 3e-4
    G = rng.normal(size=(n_lead + k, n_lead + k))
    X = G @ G.T + np.eye(n_lead + k)
    X[:n_lead, n_lead:] = X[n_lead:, :n_lead] = 0.0
    Y4 = np.diag([2.0, 3.0])
    Y = complete_y_tilde(X, Y4, delta)
    np.testing.assert_array_equal(Y[n_lead:, n_lead:], Y4)
    Xo = X[:n_lead, :n_lead]
    added = Xo @ np.linalg.solve(Y[:n_lead, :n_lead], Xo)
    np.testing.assert_allclose(added, 0.5 * delta * np.eye(n_lead), rtol=1e-9, atol=1e-15)


def test_certificate_does_not_depend_on_verification(f18_example):
    ex = f18_example
    checked = design_eid_mrc(ex.plant, ex.mrc, ex.eid)
    unchecked = design_eid_mrc(ex.plant, ex.mrc, ex.eid, verify=False)
    np.testing.assert_array_equal(checked.certificate.Y_tilde, unchecked.certificate.Y_tilde)
    np.testing.assert_array_equal(checked.certificate.X_tilde, unchecked.certificate.X_tilde)
    assert checked.certificate.delta == completion_delta(checked.options.margin)


def test_json_round_trip(tmp_path, f18_example):
    ex = f18_example
    cert = design_eid_mrc(ex.plant, ex.mrc, ex.eid, verify=False).certificate
    cert.save(tmp_path / "c.json")
    back = Certificate.load(tmp_path / "c.json")
    np.testing.assert_array_equal(back.Y_tilde, cert.Y_tilde)
    assert back.formulation == cert.formulation and back.margin == cert.margin
    assert set(back.blocks) == set(cert.blocks)
