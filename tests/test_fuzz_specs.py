"""Property-based tests of the specification constructors and the simulator's arguments.

Every junk value must give a typed error naming the argument it was passed as,
never another exception and never an accepted value; every accepted
specification must agree with a second method (numpy's pinv and inv).
"""

import datetime

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from eidmrc_toolbox import MRC, EIDFilter, EidMrcError, Gains, InputError, StochasticPlant
from eidmrc_toolbox._validation import MAX_CONDITION
from eidmrc_toolbox.signals import Constant, Ramp, Sinusoid, Stack
from eidmrc_toolbox.simulate import _PATH_FIELDS, simulate, simulate_ensemble

FUZZ = settings(
    max_examples=40,
    deadline=2000,  # every case answers within 2 s
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

#: Values that are never a real finite number (or matrix of them).
JUNK = st.one_of(
    st.none(),
    st.booleans(),
    st.text(max_size=5),
    st.sampled_from(["1.5", "2", "1e3", "nan", "-0"]),
    st.complex_numbers(allow_nan=False, allow_infinity=False).filter(lambda z: z.imag != 0),
    st.just(np.datetime64("2020-01-01")),
    st.just(np.timedelta64(3, "s")),
    st.just(datetime.datetime(2020, 1, 1)),
    st.just(np.ma.array([[1.0]], mask=[[True]])),
    st.just(np.array([[object()]], dtype=object)),
    st.just([[1.0], [1.0, 2.0]]),
    st.just({"a": 1.0}),
    st.sampled_from([np.nan, np.inf, -np.inf]),
    st.integers(min_value=10**309, max_value=10**400),
    st.lists(st.booleans(), min_size=1, max_size=3),
    st.just([[1.0, "2"]]),
    st.just([[1.0, None]]),
)


def _raises_naming(build, argument):
    with pytest.raises(EidMrcError) as info:
        build()
    assert isinstance(info.value, InputError), repr(info.value)
    assert info.value.argument == argument, (argument, str(info.value))


PLANT = dict(A=[[-1.0, 0.0], [0.0, -2.0]], B1=[[1.0], [0.5]], C=[[1.0, 0.0]])


@FUZZ
@given(junk=JUNK, key=st.sampled_from(["A", "B1", "C", "B2", "AS"]))
def test_plant_refuses_junk_under_its_name(junk, key):
    _raises_naming(lambda: StochasticPlant(**{**PLANT, key: junk}), key)


@FUZZ
@given(junk=JUNK, key=st.sampled_from(["period", "cutoff"]))
def test_mrc_refuses_junk_under_its_name(junk, key):
    kwargs = {"period": 2.0, "cutoff": 5.0, key: junk}
    _raises_naming(lambda: MRC(**kwargs), key)


@FUZZ
@given(junk=JUNK, key=st.sampled_from(["Ae", "Be", "Ce"]))
def test_eid_filter_refuses_junk_under_its_name(junk, key):
    kwargs = {"Ae": [[-3.0]], "Be": [[1.0]], "Ce": [[1.0]], key: junk}
    _raises_naming(lambda: EIDFilter(**kwargs), key)


@FUZZ
@given(junk=JUNK, key=st.sampled_from(["Ko", "Km", "L"]))
def test_gains_refuse_junk_under_their_name(junk, key):
    kwargs = {"Ko": [[1.0]], "Km": [[1.0]], "L": [[1.0]], key: junk}
    _raises_naming(lambda: Gains(**kwargs), key)


@FUZZ
@given(junk=JUNK, which=st.integers(0, 4))
def test_signals_refuse_junk_under_their_name(junk, which):
    cases = [
        (lambda: Constant(junk), "value"),
        (lambda: Sinusoid(1.0, junk), "omega"),
        (lambda: Sinusoid(junk, 1.0), "amplitude"),
        (lambda: Ramp(junk), "slope"),
        (lambda: Stack(junk), "channels"),
    ]
    build, argument = cases[which]
    _raises_naming(build, argument)


def _well_conditioned(draw, rows, cols):
    M = draw(hnp.arrays(float, (rows, cols), elements=st.floats(-10, 10, allow_subnormal=False)))
    return M


@FUZZ
@given(
    data=st.data(),
    n=st.integers(1, 5),
    m=st.integers(1, 5),
    scale=st.sampled_from([1e-150, 1.0, 1e150]),
)
def test_accepted_B1_has_an_accurate_pseudo_inverse(data, n, m, scale):
    m = min(m, n)
    B1 = scale * _well_conditioned(data.draw, n, m)
    kwargs = dict(A=-np.eye(n), B1=B1, C=np.eye(n))
    s = np.linalg.svd(B1 / scale, compute_uv=False)
    if s[-1] == 0 or s[0] / s[-1] > MAX_CONDITION:
        _raises_naming(lambda: StochasticPlant(**kwargs), "B1")
        return
    plant = StochasticPlant(**kwargs)
    ref = np.linalg.pinv(B1 / scale) / scale  # second method, on the unscaled matrix
    np.testing.assert_allclose(plant.B1_pinv, ref, rtol=1e-6, atol=1e-9 * np.abs(ref).max())
    np.testing.assert_allclose(plant.B1_pinv @ B1, np.eye(m), atol=1e-6)


@FUZZ
@given(data=st.data(), k=st.integers(1, 4))
def test_accepted_cutoff_matrix_is_a_unit_dc_low_pass(data, k):
    W = _well_conditioned(data.draw, k, k) + 20.0 * np.eye(k)
    eig = np.linalg.eigvals(W)
    if np.any(eig.real <= 1e-6 * np.linalg.norm(W, 2)):
        _raises_naming(lambda: MRC(1.0, W), "cutoff")
        return
    mrc = MRC(1.0, W)
    # Mrc(0) = wm (0 I + wm)^-1 = I exactly, whatever wm
    np.testing.assert_allclose(mrc.lowpass_response([1e-9])[:, :, 0], np.eye(k), atol=1e-6)


@FUZZ
@given(data=st.data(), ne=st.integers(1, 4), m=st.integers(1, 3))
def test_accepted_eid_filter_has_a_finite_dc_gain(data, ne, m):
    Ae = _well_conditioned(data.draw, ne, ne) - 25.0 * np.eye(ne)
    Be = _well_conditioned(data.draw, ne, m)
    Ce = _well_conditioned(data.draw, m, ne)
    if np.any(np.linalg.eigvals(Ae).real >= -1e-6 * np.linalg.norm(Ae, 2)):
        _raises_naming(lambda: EIDFilter(Ae=Ae, Be=Be, Ce=Ce), "Ae")
        return
    f = EIDFilter(Ae=Ae, Be=Be, Ce=Ce)
    np.testing.assert_allclose(f.dc_gain, -Ce @ np.linalg.inv(Ae) @ Be, rtol=1e-8, atol=1e-10)


SIM_ARGS = {
    "dt": st.one_of(JUNK, st.sampled_from([0.0, -1e-3, 1e-300, 1e-12, 1e9])),
    "t_final": st.one_of(JUNK, st.sampled_from([0.0, -1.0, 1e12, 1e300])),
    "n_paths": st.one_of(JUNK, st.sampled_from([0, -3, 2.5, 10**7, 10**12])),
    "record_every": st.one_of(JUNK, st.sampled_from([0, -1, 1.5, 10**9])),
    "seed": st.one_of(st.sampled_from([-1, 1.5, "3", True, [1, 2j]])),
    "method": st.one_of(JUNK, st.sampled_from(["rk4", "EULER", ""])),
    "chunk_size": st.one_of(JUNK, st.sampled_from([0, -2, 1.0])),
    "noise": st.sampled_from([None, 1, "yes", np.array([True, False])]),
}


@FUZZ
@given(data=st.data(), key=st.sampled_from(sorted(SIM_ARGS)), ensemble=st.booleans())
def test_simulator_refuses_bad_arguments_under_their_name(f18_example, data, key, ensemble):
    value = data.draw(SIM_ARGS[key])
    assume(not (key in {"record_every", "t_final"} and value is None))  # None: the default
    huge_count = isinstance(value, int) and not isinstance(value, bool) and value > 0
    assume(not (key == "chunk_size" and huge_count))  # any chunk >= n_paths is one chunk
    call = simulate_ensemble if ensemble else simulate
    kwargs = {"dt": 1e-3, "t_final": 0.05, key: value}
    with pytest.raises(InputError) as info:
        call(f18_example, f18_example.paper_gains, **kwargs)
    # dt and t_final are judged together (dt > t_final, steps = t_final / dt)
    allowed = {"dt", "t_final"} if key in {"dt", "t_final"} else {key}
    assert info.value.argument in allowed, (key, value, str(info.value))


@FUZZ
@given(
    fields=st.one_of(
        st.none(),
        st.just("e"),
        st.integers(),
        st.lists(
            st.text(max_size=3).filter(lambda s: s not in _PATH_FIELDS), min_size=1, max_size=2
        ),
    )
)
def test_ensemble_fields_must_be_names(f18_example, fields):
    with pytest.raises(InputError) as info:
        simulate_ensemble(
            f18_example, f18_example.paper_gains, dt=1e-3, t_final=0.05, fields=fields
        )
    assert info.value.argument == "fields"
