"""EID filter system and the EID estimator (observer (7), estimate (9), filter (10))."""

import control
import numpy as np
import pytest

from eidmrc_toolbox import DimensionError, EIDFilter, InputError, StochasticPlant
from eidmrc_toolbox.eid import eid_estimator

W = np.logspace(-2, 4, 121)

# 3 states, 1 input, 2 outputs; (A, C) observable, A stable
A3 = np.array([[-1.0, 1.0, 0.0], [0.0, -2.0, 1.0], [0.5, 0.0, -3.0]])
B3 = np.array([[0.0], [1.0], [1.0]])
C3 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
PLANT3 = StochasticPlant(A3, B3, C3)  # B2 = B1: the disturbance enters at the input
L3 = control.place(A3.T, C3.T, [-4.0, -5.0, -6.0]).T


def loop(plant, est):
    """Plant and estimator connected through y; external inputs u and wd."""
    # the estimator's inputs are indexed u[i], y[i]: rename the plant's (alpha, q, ...) to match
    sys = plant.to_statespace()
    sys = control.ss(
        sys,
        inputs=[f"u[{i}]" for i in range(plant.m)] + [f"wd[{i}]" for i in range(plant.p)],
        outputs=[f"y[{i}]" for i in range(plant.q)],
    )
    return control.interconnect(
        [sys, est],
        inputs=sys.input_labels,
        outputs=est.output_labels,
        check_unused=False,
    )


def steady_state_estimate(plant, eid, L):
    """Hand formula: w = -(I - (I + G) Fe(0))^{-1} G d, G = B1+ L C (A - L C)^{-1} B1."""
    G = plant.B1_pinv @ L @ plant.C @ np.linalg.solve(plant.A - L @ plant.C, plant.B1)
    eye = np.eye(plant.m)
    return -np.linalg.solve(eye - (eye + G) @ eid.dc_gain, G)


def test_filter_system_names_and_response():
    f = EIDFilter(Ae=np.diag([-101.0, -51.0]), Be=np.diag([100.0, 50.0]), Ce=np.eye(2))
    fe = f.system()
    assert fe.input_labels == ["w_hat[0]", "w_hat[1]"]
    assert fe.output_labels == ["ye[0]", "ye[1]"] and fe.state_labels == ["xe[0]", "xe[1]"]
    resp = fe(1j * W)
    np.testing.assert_allclose(resp[0, 0], 100.0 / (1j * W + 101.0), rtol=1e-12)
    np.testing.assert_allclose(resp[1, 1], 50.0 / (1j * W + 51.0), rtol=1e-12)
    np.testing.assert_array_equal(resp[0, 1], 0.0)
    np.testing.assert_allclose(fe.dcgain(), f.dc_gain)


def test_filter_system_non_diagonal_three_states_two_channels():
    Ae = np.array([[-2.0, 1.0, 0.0], [0.0, -3.0, 0.0], [1.0, 0.0, -4.0]])
    Be = np.array([[1.0, 0.0], [0.0, 2.0], [1.0, 1.0]])
    Ce = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    fe = EIDFilter(Ae, Be, Ce).system()
    for w in (0.0, 0.7, 30.0):
        np.testing.assert_allclose(
            fe(1j * w), Ce @ np.linalg.solve(1j * w * np.eye(3) - Ae, Be), rtol=1e-12
        )


def test_estimator_signals_and_dimensions():
    est = eid_estimator(PLANT3, EIDFilter.first_order(20.0, leak=0.0), L3)
    assert isinstance(est, control.StateSpace)
    assert est.input_labels == ["u[0]", "y[0]", "y[1]"]
    assert est.output_labels == ["xo[0]", "xo[1]", "xo[2]", "w_hat[0]", "ye[0]"]
    assert est.state_labels == ["xo[0]", "xo[1]", "xo[2]", "xe[0]"]


def test_estimator_matches_an_interconnection_of_its_parts():
    # Built independently from named blocks: observer (7), law (9), filter (10), ue = u + ye.
    eid = EIDFilter(Ae=[[-30.0]], Be=[[20.0]], Ce=[[1.0]])  # Fe(0) = 2/3
    n, q = 3, 2
    observer = control.ss(
        A3 - L3 @ C3,
        np.hstack([B3, L3]),
        np.vstack([np.eye(n), -C3]),
        np.vstack([np.zeros((n, 1 + q)), np.hstack([np.zeros((q, 1)), np.eye(q)])]),
        inputs=["ue[0]", "y[0]", "y[1]"],
        outputs=["xo[0]", "xo[1]", "xo[2]", "innov[0]", "innov[1]"],
        name="observer",
    )
    law = control.ss(
        [],
        [],
        [],
        np.hstack([PLANT3.B1_pinv @ L3, np.eye(1)]),
        inputs=["innov[0]", "innov[1]", "ye[0]"],
        outputs=["w_hat[0]"],
        name="law",
    )
    ue = control.summing_junction(inputs=["u", "ye"], output="ue", dimension=1, name="ue")
    parts = control.interconnect(
        [observer, law, eid.system(), ue],
        inputs=["u[0]", "y[0]", "y[1]"],
        outputs=["xo[0]", "xo[1]", "xo[2]", "w_hat[0]", "ye[0]"],
    )
    est = eid_estimator(PLANT3, eid, L3)
    for w in (0.0, 0.3, 5.0, 200.0):
        np.testing.assert_allclose(est(1j * w), parts(1j * w), rtol=1e-10, atol=1e-12)


def test_constant_input_disturbance_is_estimated_exactly_with_unit_dc_filter():
    est = eid_estimator(PLANT3, EIDFilter.first_order(20.0, leak=0.0), L3)
    closed = loop(PLANT3, est)
    dc = closed.dcgain()  # rows: xo[0..2], w_hat, ye; columns: u, wd
    np.testing.assert_allclose(dc[3:, :], [[0.0, 1.0], [0.0, 1.0]], atol=1e-12)
    # xo converges to x: x_ss = -A^-1 B1 (u + d)
    x_ss = -np.linalg.solve(A3, B3)[:, 0]
    np.testing.assert_allclose(dc[:3, 0], x_ss, rtol=1e-12)
    np.testing.assert_allclose(dc[:3, 1], x_ss, rtol=1e-12)
    # and dynamically: a simulation settles on the same numbers
    t = np.linspace(0.0, 40.0, 2001)  # slowest plant mode -0.81 1/s
    u, d = 0.3, -1.7
    res = control.forced_response(closed, t, np.vstack([np.full_like(t, u), np.full_like(t, d)]))
    np.testing.assert_allclose(res.outputs[3, -1], d, atol=1e-6)
    np.testing.assert_allclose(res.outputs[:3, -1], x_ss * (u + d), atol=1e-6)


def test_steady_state_with_non_unit_dc_filter_matches_hand_formula():
    eid = EIDFilter(Ae=[[-30.0]], Be=[[20.0]], Ce=[[1.0]])  # Fe(0) = 2/3: biased estimate
    dc = loop(PLANT3, eid_estimator(PLANT3, eid, L3)).dcgain()
    expected = steady_state_estimate(PLANT3, eid, L3)
    np.testing.assert_allclose(dc[3:4, 1:], expected, rtol=1e-10)
    np.testing.assert_allclose(dc[4:5, 1:], eid.dc_gain @ expected, rtol=1e-10)
    assert not np.isclose(expected[0, 0], 1.0)


def test_f18_estimation_loop_dc_gain(f18_example):
    ex = f18_example
    L = ex.paper_gains.L
    closed = loop(ex.plant, eid_estimator(ex.plant, ex.eid, L))
    assert np.all(np.linalg.eigvals(closed.A).real < 0)
    dc = closed.dcgain()
    w_rows = [closed.output_labels.index(f"w_hat[{i}]") for i in range(2)]
    np.testing.assert_allclose(
        dc[np.ix_(w_rows, [2, 3])], steady_state_estimate(ex.plant, ex.eid, L), rtol=1e-8
    )
    np.testing.assert_allclose(dc[np.ix_(w_rows, [0, 1])], 0.0, atol=1e-9)


@pytest.mark.parametrize("L", [np.ones((3, 3)), np.ones((2, 2)), np.ones(3), np.ones((3, 2, 1))])
def test_estimator_rejects_bad_L_shape(L):
    with pytest.raises(DimensionError) as info:
        eid_estimator(PLANT3, EIDFilter.first_order(20.0), L)
    assert info.value.argument == "L" and "L" in str(info.value)


def test_estimator_rejects_bad_arguments():
    for args, argument, error in [
        ((PLANT3, EIDFilter.first_order(20.0), "abc"), "L", InputError),
        ((PLANT3, EIDFilter.first_order(20.0), np.full((3, 2), np.nan)), "L", InputError),
        ((PLANT3, EIDFilter.first_order([1.0, 2.0]), L3), "eid", DimensionError),
        (("plant", EIDFilter.first_order(20.0, leak=0.0), L3), "plant", InputError),
        ((PLANT3, np.eye(1), L3), "eid", InputError),
    ]:
        with pytest.raises(error) as info:
            eid_estimator(*args)
        assert info.value.argument == argument


def test_from_ss_realises_the_same_filter():
    # a second-order, coupled 2-channel filter from a state space
    A = np.array([[-30.0, 1.0, 0.0], [0.0, -40.0, 0.0], [2.0, 0.0, -5.0]])
    B = np.array([[30.0, 0.0], [0.0, 40.0], [0.0, 1.0]])
    C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
    sys = control.ss(A, B, C, 0)
    fe = EIDFilter.from_ss(sys)
    for w in (0.0, 3.0, 300.0):
        np.testing.assert_allclose(fe.system()(1j * w), sys(1j * w), rtol=1e-12)
    with pytest.raises(InputError, match="square"):
        EIDFilter.from_ss(control.ss(A, B, C[:1], 0))
    with pytest.raises(InputError, match="strictly proper"):
        EIDFilter.from_ss(control.ss(A, B, C, np.eye(2)))
    with pytest.raises(InputError, match="StateSpace"):
        EIDFilter.from_ss("Fe")
