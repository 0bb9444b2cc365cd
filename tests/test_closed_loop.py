"""The augmented matrices (14) against a hand-built case and a direct simulation step."""

import numpy as np
import pytest

from eidmrc_toolbox import MRC, DimensionError, EIDFilter, Gains, StochasticPlant, closed_loop


def scalar_case():
    a, b, c, s, w, ae, be, ce, ko, km, lg = 0.5, 2.0, 3.0, 0.2, 7.0, -4.0, 3.0, 1.5, -1.0, 0.25, 0.4
    plant = StochasticPlant(A=[[a]], B1=[[b]], C=[[c]], AS=[[s]])
    mrc = MRC(period=1.0, cutoff=w)
    eid = EIDFilter(Ae=[[ae]], Be=[[be]], Ce=[[ce]])
    g = Gains(Ko=[[ko]], Km=[[km]], L=[[lg]])
    return plant, mrc, eid, g, (a, b, c, s, w, ae, be, ce, ko, km, lg)


def test_scalar_state_tracking_by_hand():
    plant, mrc, eid, g, (a, b, c, s, w, ae, be, ce, ko, km, lg) = scalar_case()
    cl = closed_loop(plant, mrc, eid, g)
    binv = 1 / b
    expected = np.array(
        [
            [a + b * ko, lg * c, 0, b * km],
            [0, a - lg * c, -b * ce, 0],
            [0, be * binv * lg * c, ae + be * ce, 0],
            [-w - a - b * ko, -(w + a), b * ce, -w - b * km],
        ]
    )
    np.testing.assert_allclose(cl.A, expected)
    np.testing.assert_allclose(cl.Ad, np.diag([0, 0, 0, w]))
    np.testing.assert_allclose(cl.As, [[0, 0, 0, 0], [s, s, 0, 0], [0, 0, 0, 0], [-s, -s, 0, 0]])
    assert cl.delay == 1.0
    assert cl.state_labels == ["xo[0]", "xd[0]", "xe[0]", "xm[0]"]


def test_output_tracking_rows_pick_up_C():
    plant, mrc, eid, g, (a, b, c, s, w, _ae, _be, ce, ko, km, _lg) = scalar_case()
    cl = closed_loop(plant, mrc, eid, g, tracking="output")
    np.testing.assert_allclose(
        cl.A[3], [-(w * c + c * a + c * b * ko), -(w * c + c * a), c * b * ce, -w - c * b * km]
    )
    np.testing.assert_allclose(cl.As[3], [-c * s, -c * s, 0, 0])


def test_drift_matches_signal_equations_for_random_mimo(rng):
    """Ahat psi + Bhat psi_d must equal the loop equations written signal by signal."""
    n, m, q = 4, 2, 3
    plant = StochasticPlant(
        rng.normal(size=(n, n)),
        rng.normal(size=(n, m)),
        rng.normal(size=(q, n)),
        AS=rng.normal(size=(n, n)),
    )
    eid = EIDFilter(
        Ae=-np.diag([5.0, 6.0, 7.0]), Be=rng.normal(size=(3, m)), Ce=rng.normal(size=(m, 3))
    )
    for tracking, k in (("state", n), ("output", q)):
        mrc = MRC(2.0, rng.uniform(1, 5, size=k))
        g = Gains(rng.normal(size=(m, n)), rng.normal(size=(m, k)), rng.normal(size=(n, q)))
        cl = closed_loop(plant, mrc, eid, g, tracking=tracking)
        T = np.eye(n) if tracking == "state" else plant.C
        xo, xd, xe, xm, xmd = (rng.normal(size=d) for d in (n, n, 3, k, k))
        x = xo + xd
        u = g.Km @ xm + g.Ko @ xo - eid.Ce @ xe
        w_hat = plant.B1_pinv @ g.L @ plant.C @ xd + eid.Ce @ xe
        dx = plant.A @ x + plant.B1 @ u
        dxo = plant.A @ xo + g.L @ plant.C @ xd + plant.B1 @ (g.Km @ xm + g.Ko @ xo)
        dxe = eid.Ae @ xe + eid.Be @ w_hat
        e = -T @ x
        dxm = -T @ dx - mrc.wm @ (xm - e) + mrc.wm @ xmd
        psi = np.concatenate([xo, xd, xe, xm])
        psid = np.concatenate([np.zeros(2 * n + 3), xmd])
        np.testing.assert_allclose(
            cl.A @ psi + cl.Ad @ psid, np.concatenate([dxo, dx - dxo, dxe, dxm]), atol=1e-10
        )
        diff = cl.As @ psi
        np.testing.assert_allclose(diff[n : 2 * n], plant.AS @ x)
        np.testing.assert_allclose(diff[-k:], -T @ plant.AS @ x)


def test_paper_gains_have_the_stiff_mode(f18_example):
    """``Ahat`` is block triangular: rows xd, xe see only xd, xe (the observer error and the
    filter), so its spectrum is that of two blocks written here from the specifications.
    The stiff mode is the one the paper notes quote (near -5.5e4, docs/paper_notes.md)."""
    ex = f18_example
    plant, mrc, eid, g = ex.plant, ex.mrc, ex.eid, ex.paper_gains
    A, B1, C = plant.A, plant.B1, plant.C
    wm = mrc.wm
    tracking = np.block([[A + B1 @ g.Ko, B1 @ g.Km], [-(wm + A + B1 @ g.Ko), -wm - B1 @ g.Km]])
    error = np.block(
        [
            [A - g.L @ C, -B1 @ eid.Ce],
            [eid.Be @ plant.B1_pinv @ g.L @ C, eid.Ae + eid.Be @ eid.Ce],
        ]
    )
    expected = np.concatenate([np.linalg.eigvals(tracking), np.linalg.eigvals(error)])
    eig = np.linalg.eigvals(closed_loop(plant, mrc, eid, g).A)
    scale = np.abs(expected).max()
    np.testing.assert_allclose(np.sort_complex(eig), np.sort_complex(expected), atol=1e-9 * scale)
    assert eig.real.min() == pytest.approx(-5.5e4, rel=0.01)


def test_gain_shape_errors(f18_example):
    ex = f18_example
    bad = Gains(Ko=np.ones((2, 2)), Km=np.ones((2, 2)), L=np.ones((2, 3)))
    with pytest.raises(DimensionError, match="L"):
        closed_loop(ex.plant, ex.mrc, ex.eid, bad)


def test_linear_hf_matches_the_simulator_loop(rng):
    """hf='linear' is the loop the simulator integrates: same spectrum as eid_mrc_system."""
    import dataclasses

    from eidmrc_toolbox import LinearStateCoupling, Scenario
    from eidmrc_toolbox.simulate import eid_mrc_system

    n, m, q = 3, 1, 2
    plant = StochasticPlant(
        rng.normal(size=(n, n)),
        rng.normal(size=(n, m)),
        rng.normal(size=(q, n)),
        nonlinearity=LinearStateCoupling(2.5, 1, [1.0, -1.0, 0.5]),
    )
    eid = EIDFilter.first_order([8.0])
    for tracking, k in (("state", n), ("output", q)):
        mrc = MRC(1.5, rng.uniform(1, 5, size=k))
        g = Gains(rng.normal(size=(m, n)), rng.normal(size=(m, k)), rng.normal(size=(n, q)))
        sc = Scenario(plant=plant, mrc=mrc, eid=eid, tracking=tracking)
        sysm = eid_mrc_system(sc, g)
        with_h = closed_loop(plant, mrc, eid, g, tracking=tracking, hf="linear")
        without = closed_loop(plant, mrc, eid, g, tracking=tracking)
        eig_sim = np.sort_complex(np.linalg.eigvals(sysm.M + sysm.Bd @ sysm.Cy))
        np.testing.assert_allclose(
            np.sort_complex(np.linalg.eigvals(with_h.A + with_h.Ad)), eig_sim, atol=1e-9
        )
        assert not np.allclose(
            np.sort_complex(np.linalg.eigvals(without.A + without.Ad)), eig_sim, atol=1e-3
        )
        # Without a nonlinearity the two modes agree.
        bare = dataclasses.replace(plant, nonlinearity=None)
        np.testing.assert_array_equal(
            closed_loop(bare, mrc, eid, g, tracking=tracking, hf="linear").A,
            closed_loop(bare, mrc, eid, g, tracking=tracking).A,
        )


def test_closed_loop_rejects_wrong_types_and_general_hf(f18_example):
    import dataclasses

    from eidmrc_toolbox import InputError

    ex = f18_example
    for args, name in (
        ((ex.plant.A, ex.mrc, ex.eid, ex.paper_gains), "plant"),
        ((ex.plant, None, ex.eid, ex.paper_gains), "mrc"),
        ((ex.plant, ex.mrc, "eid", ex.paper_gains), "eid"),
        ((ex.plant, ex.mrc, ex.eid, ex.paper_gains.as_dict()), "gains"),
    ):
        with pytest.raises(InputError) as info:
            closed_loop(*args)
        assert info.value.argument == name
    with pytest.raises(InputError, match="hf must be"):
        closed_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains, hf="yes")
    general = dataclasses.replace(ex.plant, nonlinearity=lambda t, x: x**3)
    with pytest.raises(InputError, match="general callable"):
        closed_loop(general, ex.mrc, ex.eid, ex.paper_gains, hf="linear")
