"""The controller as a python-control system, checked against an independent loop builder."""

import warnings

import control
import numpy as np
import pytest

from eidmrc_toolbox import InputError, PadeRangeWarning
from eidmrc_toolbox.controller import controller_system
from eidmrc_toolbox.eid import EIDFilter
from eidmrc_toolbox.gains import Gains
from eidmrc_toolbox.loop_response import cut_loop
from eidmrc_toolbox.mrc import MRC
from eidmrc_toolbox.plant import StochasticPlant


def plant_with_states(plant):
    """The plant with its states as extra outputs (the state-tracking controller measures x)."""
    sys = plant.to_statespace()
    return control.ss(
        sys.A,
        sys.B,
        np.vstack([sys.C, np.eye(plant.n)]),
        0,
        inputs=sys.input_labels,
        outputs=[*plant.outputs, *plant.states],
        name="plant",
    )


def closed_with_cut_delay(plant, ctrl):
    return control.interconnect(
        [plant_with_states(plant), ctrl.lti],
        inputs=[
            *(f"xmd[{i}]" for i in range(ctrl.mrc.channels)),
            *ctrl.reference_inputs,
            *plant.disturbances,
        ],
        outputs=[*(f"xm[{i}]" for i in range(ctrl.mrc.channels)), *plant.inputs],
    )


@pytest.mark.parametrize("with_eid", [True, False])
def test_f18_controller_and_plant_equal_the_cut_loop(f18_example, with_eid):
    ex = f18_example
    ctrl = controller_system(ex.plant, ex.mrc, ex.eid, ex.paper_gains, with_eid=with_eid)
    assert ctrl.control_outputs == ("deltaE", "deltaPTV")
    ours = closed_with_cut_delay(ex.plant, ctrl)
    ref = cut_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains, with_eid=with_eid)
    # ref: inputs xmd, r, wd; outputs xm, e, u -> drop e
    rows = list(range(2)) + list(range(4, 6))
    for w in (0.0, 0.7, 3.0, 250.0, 5e4):  # 5e4: the paper gains' fast mode
        np.testing.assert_allclose(ours(1j * w), ref(1j * w)[rows], rtol=1e-7, atol=1e-9)


def test_output_tracking_non_square_plant_from_statespace():
    # n = 3, m = 1, q = 2, output tracking: e = r - y, no state is measured
    sys = control.ss(
        [[-1.0, 1.0, 0.0], [0.0, -2.0, 1.0], [0.0, 0.0, -3.0]],
        [[0.0], [0.0], [1.0]],
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        0,
        states=["a", "b", "c"],
        inputs=["F"],
        outputs=["ya", "yb"],
    )
    plant = StochasticPlant.from_ss(sys)
    mrc = MRC(1.0, [2.0, 3.0])
    gains = Gains(Ko=[[1.0, 2.0, 3.0]], Km=[[0.5, -0.5]], L=np.ones((3, 2)))
    ctrl = controller_system(sys, mrc, EIDFilter.first_order(20.0), gains, tracking="output")
    assert ctrl.lti.input_labels == ["r_ya", "r_yb", "ya", "yb", "xmd[0]", "xmd[1]"]
    assert ctrl.lti.output_labels == ["F", "xm[0]", "xm[1]"]
    ref = cut_loop(plant, mrc, EIDFilter.first_order(20.0), gains, tracking="output")
    ours = control.interconnect(
        [plant.to_statespace(), ctrl.lti],
        inputs=["xmd[0]", "xmd[1]", "r_ya", "r_yb", "wd[0]"],
        outputs=["xm[0]", "xm[1]", "F"],
    )
    for w in (0.0, 1.0, 10.0):
        np.testing.assert_allclose(ours(1j * w), ref(1j * w)[[0, 1, 4]], rtol=1e-9, atol=1e-12)


def test_pade_controller_matches_the_exact_delay_where_pade_is_valid():
    # slow MRC so that a Padé order covers the band; compare with the exact delay closed by hand
    plant = StochasticPlant([[-1.0]], [[1.0]], [[1.0]])
    mrc = MRC(1.0, 2.0)
    gains = Gains(Ko=[[-0.5]], Km=[[-1.0]], L=[[2.0]])
    ctrl = controller_system(plant, mrc, EIDFilter.first_order(10.0), gains)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PadeRangeWarning)
        pade = ctrl.with_pade(order=8)
    assert pade.input_labels == ["r_x[0]", "x[0]", "y[0]"] and pade.output_labels == ["u[0]"]
    for w in (0.1, 1.0, 2.0):
        G = ctrl.lti(1j * w)  # outputs (u, xm), inputs (r, x, y, xmd)
        d = np.exp(-1j * w * mrc.period)
        # close xmd = d xm: xm = G_xm,ext + G_xm,xmd d xm
        xm = G[1, :3] / (1 - G[1, 3] * d)
        exact = G[0, :3] + G[0, 3] * d * xm
        np.testing.assert_allclose(pade(1j * w)[0], exact, rtol=1e-6)


def test_controller_arguments_are_checked(f18_example):
    ex = f18_example
    with pytest.raises(InputError) as err:
        controller_system(ex.plant, ex.mrc, ex.eid, "gains")
    assert err.value.argument == "gains"
    with pytest.raises(InputError) as err:
        controller_system(ex.plant, MRC(2.0, 1.0), ex.eid, ex.paper_gains)
    assert err.value.argument == "mrc"
    assert len(repr(controller_system(ex.plant, ex.mrc, ex.eid, ex.paper_gains))) < 300
