"""The ker-C condition of the structural check, and modes by geometric multiplicity."""

import numpy as np
import pytest

from eidmrc_toolbox import MRC, EIDFilter, InfeasibleDesignError, StochasticPlant
from eidmrc_toolbox.design import design_eid_mrc
from eidmrc_toolbox.design.structure import _uncontrollable_modes, check_structure

# integrators in directions C does not measure; each observable, controllable, rank(C B1) = q
INTEGRATOR_IN_KER_C = {
    "double_integrator": ([[0.0, 1.0], [0.0, 0.0]], [[0.5], [1.0]], [[1.0, 0.0]]),
    # Astrom & Murray's vehicle steering at v0 = 10 m/s (lateral position, heading)
    "vehicle_steering": ([[0.0, 10.0], [0.0, 0.0]], [[5.0], [10.0 / 3.0]], [[1.0, 0.0]]),
    # servo: angle, speed, current; angle and current measured, the speed is not
    "servo": (
        [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]],
        [[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]],
        [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
    ),
}


@pytest.mark.parametrize("name", sorted(INTEGRATOR_IN_KER_C))
def test_integrator_in_ker_c_is_refused_before_solving(name, monkeypatch):
    A, B1, C = INTEGRATOR_IN_KER_C[name]
    plant = StochasticPlant(A, B1, C)
    q = plant.q
    mrc, eid = MRC(1.0, [5.0] * q), EIDFilter.first_order([20.0] * q)
    # the plant itself passes the old checks: observable, controllable, rank(C B1) = q
    assert np.linalg.matrix_rank(np.asarray(plant.C) @ np.asarray(plant.B1)) == q
    assert _uncontrollable_modes(plant.A.T, plant.C.T, -1.0).size == 0

    def no_solver(*args, **kwargs):
        raise AssertionError("the solver must not be reached")

    import eidmrc_toolbox.design.designer as designer

    monkeypatch.setattr(designer, "build_problem", no_solver, raising=False)
    with pytest.raises(InfeasibleDesignError) as err:
        design_eid_mrc(plant, mrc, eid, tracking="output")
    assert err.value.status == "structural" and "ker C" in str(err.value)
    assert "cutoff" in err.value.hint and "cannot help" in err.value.hint


def test_ker_c_condition_matches_its_lmi_block():
    """A stable compression passes; a decay rate beyond it is refused with the true knob."""
    A = np.array([[-1.0, 1.0], [0.0, -0.4]])  # V2' A V2 = -0.4 on ker C = span(e2)
    plant = StochasticPlant(A, [[0.5], [1.0]], [[1.0, 0.0]])
    mrc, eid = MRC(1.0, 5.0), EIDFilter.first_order(20.0, leak=2.0)
    check_structure(plant, mrc, eid, tracking="output")
    with pytest.raises(InfeasibleDesignError) as err:
        check_structure(plant, mrc, eid, tracking="output", decay_rate=0.5)
    assert "decay_rate below 0.4" in err.value.hint
    check_structure(plant, mrc, eid, tracking="output", formulation="paper", decay_rate=0.5)


def test_unobservable_modes_are_listed_by_geometric_multiplicity():
    """A 2x2 Jordan block at 0 seen through its top: one unobservable chain, listed once;
    two independent integrators with neither seen: listed twice."""
    jordan = np.array([[0.0, 1.0], [0.0, 0.0]])
    modes = _uncontrollable_modes(jordan.T, np.array([[0.0], [1.0]]), -1.0)  # C = [0, 1]
    assert modes.size == 1 and modes[0] == 0
    modes = _uncontrollable_modes(np.zeros((2, 2)), np.zeros((2, 1)), -1.0)
    assert modes.size == 2
