"""Signal names and units of the plant, and python-control systems in (from_ss, as_plant)."""

import control
import numpy as np
import pytest

from eidmrc_toolbox import InputError
from eidmrc_toolbox.plant import StochasticPlant, as_plant


def three_state_two_input():
    # non-square (n=3, m=2, q=1), a stiff mode and named signals with units
    A = np.array([[-1.0, 1.0, 0.0], [0.0, -2.0, 1.0], [0.0, 0.0, -1e4]])
    B = np.array([[0.0, 1.0], [1.0, 0.0], [0.0, 3.0]])
    C = np.array([[1.0, 0.0, 2.0]])
    return control.ss(
        A,
        B,
        C,
        0,
        states=["pos", "vel", "coil"],
        inputs=["force", "volt"],
        outputs=["meas"],
        name="rig",
    )


def test_from_ss_carries_matrices_and_names():
    sys = three_state_two_input()
    AS = 0.1 * np.eye(3)
    plant = StochasticPlant.from_ss(sys, AS=AS, units={"force": "N", "pos": "m"})
    np.testing.assert_array_equal(plant.A, sys.A)
    np.testing.assert_array_equal(plant.B1, sys.B)
    np.testing.assert_array_equal(plant.B2, sys.B)  # default B2 = B1
    np.testing.assert_array_equal(plant.AS, AS)
    assert plant.name == "rig"
    assert plant.states == ("pos", "vel", "coil") and plant.inputs == ("force", "volt")
    assert plant.outputs == ("meas",) and plant.disturbances == ("wd[0]", "wd[1]")
    assert plant.label("force") == "force [N]" and plant.label("vel") == "vel"
    back = plant.to_statespace()
    assert back.input_labels == ["force", "volt", "wd[0]", "wd[1]"]
    assert back.state_labels == ["pos", "vel", "coil"] and back.output_labels == ["meas"]
    # same transfer function from the control inputs as the original system
    for w in (0.0, 1.0, 1e4):
        np.testing.assert_allclose(back(1j * w)[:, :2], sys(1j * w), rtol=1e-12)


def test_from_ss_refuses_feedthrough_discrete_time_and_non_statespace():
    sys = three_state_two_input()
    with pytest.raises(InputError, match="D = 0") as err:
        StochasticPlant.from_ss(control.ss(sys.A, sys.B, sys.C, [[0.0, 1e-9]]))
    assert err.value.argument == "sys"
    with pytest.raises(InputError, match="continuous"):
        StochasticPlant.from_ss(control.ss(sys.A, sys.B, sys.C, 0, dt=0.1))
    with pytest.raises(InputError, match="StateSpace"):
        StochasticPlant.from_ss(control.tf([1], [1, 1]))


def test_as_plant_converts_at_the_entry():
    plant = StochasticPlant([[-1.0]], [[1.0]], [[1.0]])
    assert as_plant(plant) is plant
    converted = as_plant(three_state_two_input())
    assert isinstance(converted, StochasticPlant) and converted.inputs == ("force", "volt")
    with pytest.raises(InputError) as err:
        as_plant("plant")
    assert err.value.argument == "plant"
    with pytest.raises(InputError, match="D = 0") as err:
        as_plant(control.ss([[-1.0]], [[1.0]], [[1.0]], [[1.0]]), argument="model")
    assert err.value.argument == "model"


def test_names_and_units_are_checked():
    kw = dict(A=-np.eye(2), B1=np.eye(2), C=np.eye(2))
    for bad, argument in (
        ({"states": ["a"]}, "states"),  # wrong count
        ({"inputs": ["u", ""]}, "inputs"),  # empty name
        ({"states": ["a", "b"], "outputs": ["a", "c"]}, "states"),  # repeated across kinds
        ({"units": {"nope": "m"}}, "units"),
        ({"units": ["m"]}, "units"),
    ):
        with pytest.raises(InputError) as err:
            StochasticPlant(**kw, **bad)
        assert err.value.argument == argument


def test_a_statespace_plant_goes_through_design_and_closed_loop(f18_example):
    from eidmrc_toolbox import closed_loop
    from eidmrc_toolbox.design import design_eid_mrc

    ex = f18_example
    sys = control.ss(ex.plant.A, ex.plant.B1, ex.plant.C, 0, states=["alpha", "q"])
    spec = StochasticPlant(ex.plant.A, ex.plant.B1, ex.plant.C)  # the same linear plant, by hand
    params = ex.paper_parameters.as_kwargs()
    from_sys = design_eid_mrc(sys, ex.mrc, ex.eid, **params)
    by_hand = design_eid_mrc(spec, ex.mrc, ex.eid, **params)
    assert from_sys.success
    for key in ("Ko", "Km", "L"):
        np.testing.assert_allclose(
            getattr(from_sys.gains, key), getattr(by_hand.gains, key), rtol=1e-9
        )
    cl_sys = closed_loop(sys, ex.mrc, ex.eid, from_sys.gains)
    cl_spec = closed_loop(spec, ex.mrc, ex.eid, from_sys.gains)
    for key in ("A", "Ad", "As"):
        np.testing.assert_array_equal(getattr(cl_sys, key), getattr(cl_spec, key))
