"""Specifications: plant, MRC, EID filter, gains, scenario — values and validation."""

import dataclasses
import pickle

import numpy as np
import pytest

from eidmrc_toolbox import (
    MRC,
    DimensionError,
    EIDFilter,
    Gains,
    InputError,
    LinearStateCoupling,
    Scenario,
    StochasticPlant,
)
from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.signals import Constant, Ramp, Signal, Sinusoid, Stack, Zero, as_signal
from eidmrc_toolbox.simulate import simulate


def test_plant_dimensions_defaults_and_pinv():
    A = np.diag([-1.0, -2.0, -3.0])
    B1 = np.array([[1.0], [0.0], [1.0]])
    C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
    plant = StochasticPlant(A, B1, C)
    assert (plant.n, plant.m, plant.q, plant.p) == (3, 1, 2, 1)
    np.testing.assert_array_equal(plant.B2, B1)
    np.testing.assert_array_equal(plant.AS, np.zeros((3, 3)))
    np.testing.assert_allclose(plant.B1_pinv @ B1, [[1.0]])
    np.testing.assert_allclose(plant.B1_pinv, [[0.5, 0.0, 0.5]])
    assert not plant.is_controllable  # x[1] is not reached by B1 in a diagonal A
    assert plant.is_observable
    sys = plant.to_statespace()
    assert sys.input_labels == ["u[0]", "wd[0]"]
    assert sys.output_labels == ["y[0]", "y[1]"]
    np.testing.assert_allclose(sys.dcgain()[:, 0], C @ np.linalg.solve(-A, B1)[:, 0])


def test_plant_arrays_are_read_only():
    plant = StochasticPlant([[0.0]], [[1.0]], [[1.0]])
    with pytest.raises(ValueError):
        plant.A[0, 0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        plant.A = np.eye(1)


@pytest.mark.parametrize(
    "kwargs, argument",
    [
        (dict(A=[[1.0, 0.0]], B1=[[1.0]], C=[[1.0]]), "A"),
        (dict(A=[[np.nan]], B1=[[1.0]], C=[[1.0]]), "A"),
        (dict(A=np.eye(2), B1=[[1.0]], C=[[1.0, 0.0]]), "B1"),
        (dict(A=np.eye(2), B1=[[1.0, 2.0], [2.0, 4.0]], C=[[1.0, 0.0]]), "B1"),
        (dict(A=np.eye(2), B1=[[1.0], [0.0]], C=[[1.0, 0.0], [2.0, 0.0]]), "C"),
        (dict(A=np.eye(2), B1=[[1.0], [0.0]], C=[[1.0, 0.0, 0.0]]), "C"),
        (dict(A=np.eye(2), B1=[[1.0], [0.0]], C=[[1.0, 0.0]], AS=np.eye(3)), "AS"),
        (dict(A=np.eye(2), B1=[[1.0], [0.0]], C=[[1.0, 0.0]], B2=[[1.0]]), "B2"),
        (dict(A=np.eye(1), B1=[[1.0]], C=[[1.0]], nonlinearity=3), "nonlinearity"),
        (dict(A=np.eye(1), B1=[[1.0]], C=[[1.0]], nonlinearity=lambda x: x), "nonlinearity"),
        (dict(A=[[-1.0]], B1=[[1e-310]], C=[[1.0]]), "B1"),  # subnormal: B1+ overflows
        (dict(A="abc", B1=[[1.0]], C=[[1.0]]), "A"),
    ],
)
def test_plant_rejects_bad_input(kwargs, argument):
    with pytest.raises(InputError) as info:
        StochasticPlant(**kwargs)
    assert info.value.argument == argument
    assert argument in str(info.value)
    assert isinstance(info.value, ValueError)


def test_mrc_cutoff_forms():
    assert np.array_equal(MRC(2.0, 5.0).wm, [[5.0]])
    np.testing.assert_array_equal(MRC(2.0, 5.0, channels=3).wm, 5.0 * np.eye(3))
    np.testing.assert_array_equal(MRC(2.0, [250, 100]).wm, np.diag([250.0, 100.0]))
    full = MRC(1.0, [[2.0, 1.0], [0.0, 3.0]])
    assert not full.is_diagonal and full.channels == 2
    assert MRC(2.0, [1, 2]).fundamental == pytest.approx(np.pi)
    np.testing.assert_allclose(MRC(2.0, 1.0).harmonics(3), np.pi * np.array([1, 2, 3]))
    np.testing.assert_allclose(MRC(2.0, [1, 2]).with_cutoff_scale(3).wm, np.diag([3.0, 6.0]))


@pytest.mark.parametrize(
    "args, kwargs, argument",
    [
        ((0.0, 1.0), {}, "period"),
        ((-1.0, 1.0), {}, "period"),
        ((np.inf, 1.0), {}, "period"),
        ((1.0, 0.0), {}, "cutoff"),
        ((1.0, [1.0, -2.0]), {}, "cutoff"),
        ((1.0, [[1.0, 0.0], [0.0, -1.0]]), {}, "cutoff"),
        ((1.0, "fast"), {}, "cutoff"),
        ((1.0, [1.0, 2.0]), {"channels": 3}, "channels"),
        ((1.0, 1.0), {"channels": 0}, "channels"),
    ],
)
def test_mrc_rejects_bad_input(args, kwargs, argument):
    with pytest.raises(InputError) as info:
        MRC(*args, **kwargs)
    assert info.value.argument == argument


def test_eid_filter_values_and_validation():
    f = EIDFilter(Ae=np.diag([-101.0, -51.0]), Be=np.diag([100.0, 50.0]), Ce=np.eye(2))
    np.testing.assert_allclose(f.dc_gain, np.diag([100 / 101, 50 / 51]))
    np.testing.assert_allclose(f.effective_A, -np.eye(2))
    g = EIDFilter.first_order([10.0, 20.0, 30.0])
    assert g.order == 3 and g.m == 3
    np.testing.assert_allclose(g.dc_gain, np.diag([10 / 11, 20 / 21, 30 / 31]))
    np.testing.assert_allclose(g.effective_A, -np.eye(3))
    paper = EIDFilter.first_order([100.0, 50.0])
    np.testing.assert_array_equal(paper.Ae, f.Ae)
    np.testing.assert_array_equal(paper.Be, f.Be)
    h = EIDFilter.first_order(10.0, leak=0.0, gain=0.9)
    np.testing.assert_allclose(h.effective_A, [[-1.0]])
    np.testing.assert_allclose(h.dc_gain, [[0.9]])
    for kwargs, name in (
        (dict(leak=-1.0), "leak"),
        (dict(gain=0.0), "gain"),
        (dict(leak=[1.0, 2.0]), "leak"),
    ):
        with pytest.raises(InputError) as info:
            EIDFilter.first_order(5.0, **kwargs)
        assert info.value.argument == name
    with pytest.raises(InputError, match="Hurwitz"):
        EIDFilter(Ae=[[0.0]], Be=[[1.0]], Ce=[[1.0]])
    with pytest.raises(DimensionError) as info:
        EIDFilter(Ae=-np.eye(2), Be=np.ones((2, 1)), Ce=np.ones((2, 2)))
    assert info.value.argument == "Ce"
    with pytest.raises(InputError):
        EIDFilter.first_order([1.0, -1.0])


def test_gains_dimensions():
    g = Gains(Ko=np.ones((1, 3)), Km=np.ones((1, 2)), L=np.ones((3, 2)))
    g.check_dimensions(n=3, m=1, q=2, k=2)
    with pytest.raises(DimensionError, match="Km"):
        g.check_dimensions(n=3, m=1, q=2, k=3)
    with pytest.raises(DimensionError):
        Gains(Ko=np.ones((1, 3)), Km=np.ones((2, 2)), L=np.ones((3, 2)))


def test_linear_state_coupling_batches():
    hf = LinearStateCoupling(0.1, 0, [1.0, 1.0])
    np.testing.assert_allclose(hf(0.0, [2.0, 5.0]), [0.2, 0.2])
    batch = np.array([[1.0, 0.0], [3.0, 1.0]])
    np.testing.assert_allclose(hf(0.0, batch), [[0.1, 0.1], [0.3, 0.3]])
    with pytest.raises(InputError):
        LinearStateCoupling(0.1, 2, [1.0, 1.0])
    for kwargs, name in (
        (dict(gain="a", source=0, direction=[1.0]), "gain"),
        (dict(gain=1.0, source=0.5, direction=[1.0, 1.0]), "source"),
        (dict(gain=1.0, source=0, direction=[np.nan]), "direction"),
    ):
        with pytest.raises(InputError) as info:
            LinearStateCoupling(**kwargs)
        assert info.value.argument == name
    np.testing.assert_array_equal(hf.matrix(2), [[0.1, 0.0], [0.1, 0.0]])


def test_f18_scenario_matches_paper_and_pickles():
    ex = f18()
    assert ex.plant.n == 2 and ex.mrc.period == 2.0
    np.testing.assert_allclose(ex.reference(0.5), [0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(
        ex.disturbance([15.0, 15.5, 45.0, 45.1]),
        [[0, 0], [2.9 * 15.5, 0.6 * 15.5], [2.9 * 45, 0.6 * 45], [0, 0]],
    )
    assert ex.paper_gains.Km[1, 0] == 1134100.0
    assert ex.paper_parameters.gamma == 1e-6
    clone = pickle.loads(pickle.dumps(ex))
    np.testing.assert_array_equal(clone.plant.A, ex.plant.A)
    short = dataclasses.replace(ex, t_final=5.0)
    assert short.t_final == 5.0 and short.paper_gains is ex.paper_gains


def test_scenario_checks_loop_dimensions(f18_example):
    ex = f18_example
    with pytest.raises(DimensionError, match="MRC"):
        Scenario(plant=ex.plant, mrc=MRC(2.0, 1.0), eid=ex.eid)
    with pytest.raises(DimensionError, match="reference"):
        Scenario(plant=ex.plant, mrc=ex.mrc, eid=ex.eid, reference=[1.0, 2.0, 3.0])
    with pytest.raises(InputError, match="tracking"):
        Scenario(plant=ex.plant, mrc=ex.mrc, eid=ex.eid, tracking="both")
    s = Scenario(plant=ex.plant, mrc=MRC(2.0, [1.0, 2.0]), eid=ex.eid, tracking="output")
    np.testing.assert_array_equal(s.T, ex.plant.C)
    np.testing.assert_array_equal(s.xo0, np.zeros(2))


def test_scenario_name_must_be_a_string(f18_example):
    ex = f18_example
    with pytest.raises(InputError) as err:
        Scenario(plant=ex.plant, mrc=ex.mrc, eid=ex.eid, name=3)
    assert err.value.argument == "name"
    assert Scenario(plant=ex.plant, mrc=ex.mrc, eid=ex.eid, name="hover").name == "hover"


@pytest.mark.parametrize("key", ["reference", "disturbance"])
def test_scenario_callable_signals_are_checked_under_their_own_name(f18_example, key):
    ex = f18_example
    base = dict(plant=ex.plant, mrc=ex.mrc, eid=ex.eid)
    with pytest.raises(DimensionError) as err:
        Scenario(**base, **{key: lambda t: np.zeros(3)})
    assert err.value.argument == key
    for bad in (lambda t: np.full(2, np.nan), lambda t: [0.0, np.inf], lambda t: ["a", "b"]):
        with pytest.raises(InputError) as err:
            Scenario(**base, **{key: bad})
        assert err.value.argument == key
    # a callable that turns non-finite later is reported when it is evaluated there
    sc = Scenario(**base, **{key: lambda t: np.array([1.0, 2.0 if t < 1.0 else np.nan])})
    np.testing.assert_allclose(getattr(sc, key)(0.5), [1.0, 2.0])
    with pytest.raises(InputError) as err:
        getattr(sc, key)(np.array([0.0, 1.0]))
    assert err.value.argument == key and "t=1.0" in str(err.value)


@pytest.mark.parametrize("time", ["a", None, [0.0, "b"], np.nan, [0.0, np.inf]])
@pytest.mark.parametrize("signal", [Sinusoid(1.0, 1.0), Zero(2), as_signal("r", lambda t: [t], 1)])
def test_signals_refuse_non_numeric_or_non_finite_times(signal, time):
    with pytest.raises(InputError) as err:
        signal(time)
    assert err.value.argument == "t"


@pytest.mark.parametrize(
    "make",
    [
        lambda dim: Constant(1.0, dim=dim),
        lambda dim: Sinusoid(1.0, 1.0, dim=dim),
        lambda dim: Ramp(1.0, dim=dim),
    ],
)
def test_scalar_channels_have_dimension_one(make):
    for dim in (2, 0, -1, True, 1.0, "1"):
        with pytest.raises(InputError) as err:
            make(dim)
        assert err.value.argument == "dim"
    sig = make(np.int64(1))
    assert sig.dim == 1 and type(sig.dim) is int and sig(0.5).shape == (1,)
    with pytest.raises(dataclasses.FrozenInstanceError):
        sig.dim = 2
    assert Stack((sig, make(1), Zero(3))).dim == 5


# --- regression cases of issue 11 (fuzzing the constructors) ----------------------------
_K = np.array([[1.0, 0.0], [0.0, 1.0]])


@pytest.mark.parametrize(
    "build, argument",
    [
        pytest.param(lambda: Gains(Ko=_K + 0.5j, Km=_K, L=_K), "Ko", id="complex-Ko-not-truncated"),
        pytest.param(lambda: MRC(period="2", cutoff=5.0), "period", id="numeric-string-period"),
        pytest.param(lambda: MRC(period=2.0, cutoff="5"), "cutoff", id="numeric-string-cutoff"),
        pytest.param(lambda: MRC(2.0, [True, 1.0]), "cutoff", id="bool-cutoff"),
        pytest.param(lambda: MRC(2.0, [[0.5, 0.5], [0.5, 0.5]]), "cutoff", id="singular-wm"),
        pytest.param(
            lambda: EIDFilter(Ae=[[-1.0, 1.0], [1.0, -1.0 - 1e-12]], Be=_K, Ce=_K),
            "Ae",
            id="nearly-singular-Ae",
        ),
        pytest.param(
            lambda: StochasticPlant(A=_K, B1=[[1.0, 1.0], [1.0, 1.0 + 1e-8]], C=_K),
            "B1",
            id="B1-condition-4e8",
        ),
        pytest.param(
            lambda: StochasticPlant(A=[[10**400]], B1=[[1.0]], C=[[1.0]]), "A", id="A-10**400"
        ),
        pytest.param(
            lambda: StochasticPlant(A="1.5", B1=[[1.0]], C=[[1.0]]), "A", id="A-string-not-B1"
        ),
        pytest.param(
            lambda: StochasticPlant(A=None, B1=[[1.0]], C=[[1.0]]), "A", id="None-not-NaN"
        ),
        pytest.param(
            lambda: StochasticPlant(A=np.datetime64("2020"), B1=[[1.0]], C=[[1.0]]),
            "A",
            id="datetime64",
        ),
        pytest.param(
            lambda: StochasticPlant(A=np.ma.array([[1.0]]), B1=[[1.0]], C=[[1.0]]),
            "A",
            id="masked",
        ),
        pytest.param(lambda: Ramp(1.0, start=None), "start", id="Ramp-start-None"),
        pytest.param(lambda: Ramp(1.0, stop="9"), "stop", id="Ramp-stop-string"),
        pytest.param(lambda: Stack(5), "channels", id="Stack-int"),
        pytest.param(lambda: Sinusoid(1.0, 1j), "omega", id="complex-omega"),
        pytest.param(lambda: Constant(True), "value", id="bool-constant"),
        pytest.param(lambda: Gains(Ko=np.zeros((3, 2)), Km=_K, L=_K), "Km", id="Ko-rows"),
    ],
)
def test_issue_11_constructor_cases(build, argument):
    with pytest.raises(InputError) as info:
        build()
    assert info.value.argument == argument
    assert argument in str(info.value)


def test_wrong_shape_ko_message_names_ko():
    with pytest.raises(DimensionError, match=r"Ko of shape \(3, 2\)"):
        Gains(Ko=np.zeros((3, 2)), Km=_K, L=_K)


def test_bool_initial_state_is_refused(f18_example):
    ex = f18_example
    with pytest.raises(InputError, match="bool") as info:
        Scenario(plant=ex.plant, mrc=ex.mrc, eid=ex.eid, x0=[True, False])
    assert info.value.argument == "x0"


def test_plant_pseudo_inverse_is_exact_for_huge_and_ill_scaled_B1():
    plant = StochasticPlant(A=np.eye(2), B1=1e160 * np.eye(2), C=np.eye(2))
    np.testing.assert_array_equal(plant.B1_pinv, 1e-160 * np.eye(2))
    B1 = np.array([[1.0, 0.0], [0.0, 1e-6], [1.0, 1.0]])  # cond ~1.7e6: accepted
    p = StochasticPlant(A=np.eye(3), B1=B1, C=np.eye(3))
    np.testing.assert_allclose(p.B1_pinv, np.linalg.pinv(B1), rtol=1e-9, atol=1e-12)


def test_a_constant_signal_must_be_real():
    with pytest.raises(InputError, match="complex") as info:
        as_signal("reference", [1.0, 1j], 2)
    assert info.value.argument == "reference"
    with pytest.raises(InputError) as info:
        as_signal("reference", lambda t: [1.0, 1j * t], 2)
    assert info.value.argument == "reference"


def test_one_sided_limits_at_the_jumps_of_a_stack():
    """evaluate_limits: both limits from the definitions, a continuous channel evaluated once."""
    from eidmrc_toolbox.signals import evaluate_limits

    s = Stack((Ramp(2.0, 1.0, 3.0), Sinusoid(0.5, 2.0), Constant(0.25)))
    t = np.array([0.5, 1.0, 2.0, 3.0, 3.5])
    left, right = evaluate_limits(s, t)
    ramp_left = np.where((t > 1.0) & (t <= 3.0), 2.0 * t, 0.0)  # g(t-): on (1, 3]
    ramp_right = np.where((t >= 1.0) & (t < 3.0), 2.0 * t, 0.0)  # g(t+): on [1, 3)
    wave = 0.5 * np.sin(2.0 * t)
    np.testing.assert_array_equal(left, np.c_[ramp_left, wave, np.full(5, 0.25)])
    np.testing.assert_array_equal(right, np.c_[ramp_right, wave, np.full(5, 0.25)])
    wave_left, wave_right = evaluate_limits(Sinusoid(0.5, 2.0), t)
    assert wave_left is wave_right  # no jumps: one evaluation


class _TwoChannels(Signal):
    """A user's own signal class (not one of the toolbox's)."""

    dim = 2

    def __init__(self, columns=2, bad_after=np.inf):
        self.columns, self.bad_after = columns, bad_after

    def _evaluate(self, t):
        out = np.c_[np.sin(t), np.cos(t), t][:, : self.columns]
        return np.where(t[:, None] > self.bad_after, np.nan, out)


def test_a_user_signal_class_is_checked_at_every_evaluation(f18_example):
    """Its values reach the loop unchanged; a wrong shape or NaN, at t = 0 or later, is an
    error naming the scenario field (it was a numpy matmul error, or a ConvergenceError
    blaming the loop)."""
    ex = dataclasses.replace(f18_example, t_final=0.2)
    mine = _TwoChannels()
    sc = dataclasses.replace(ex, reference=mine)
    assert sc.reference is mine  # the scenario keeps the user's object and its type
    res = simulate(sc, ex.paper_gains, dt=1e-3)
    np.testing.assert_array_equal(res.r[:, 0, :], np.c_[np.sin(res.t), np.cos(res.t)])
    with pytest.raises(DimensionError, match=r"reference \(_TwoChannels._evaluate\)"):
        dataclasses.replace(ex, reference=_TwoChannels(columns=3))
    late = dataclasses.replace(ex, reference=_TwoChannels(bad_after=0.1))  # fine at t = 0
    with pytest.raises(InputError) as err:
        simulate(late, ex.paper_gains, dt=1e-3)
    assert err.value.argument == "reference"
    with pytest.raises(InputError, match="called as reference"):
        dataclasses.replace(ex, reference=lambda: [0.0, 0.0])
