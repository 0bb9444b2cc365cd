"""Property-based tests of the TOML and JSON loaders and of the command line.

Whatever the bytes of a file, a loader raises :class:`ConfigError` (exit 2 in the
CLI) or returns a valid specification; never another exception.
"""

import datetime
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from eidmrc_toolbox import Gains
from eidmrc_toolbox.cli import EXIT_INPUT, build_parser, main
from eidmrc_toolbox.config import ConfigError, load_config, load_gains, loads_config, parse_config

FUZZ = settings(
    max_examples=40,
    deadline=2000,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

_BASE = {
    "plant": {"A": [[-1.0, 0.5], [0.0, -2.0]], "B1": [[1.0], [0.3]], "C": [[1.0, 0.0]]},
    "mrc": {"period": 1.0, "cutoff": 10.0},
    "eid": {"cutoff": 5.0},
    "scenario": {"tracking": "output", "x0": [0.1, 0.0], "t_final": 2.0},
}
_NUMERIC = [
    ("plant", "A"),
    ("plant", "B1"),
    ("plant", "C"),
    ("mrc", "period"),
    ("mrc", "cutoff"),
    ("eid", "cutoff"),
    ("scenario", "x0"),
    ("scenario", "t_final"),
]
# What a TOML file can hold that is never a real finite number or matrix of them.
TOML_JUNK = st.one_of(
    st.text(max_size=4),
    st.sampled_from(["2.0", "1e3", "nan"]),
    st.booleans(),
    st.just(datetime.datetime(2020, 1, 1)),
    st.just(datetime.date(2020, 1, 1)),
    st.just(datetime.time(12, 0)),
    st.integers(min_value=2**1024, max_value=2**1100),
    st.sampled_from([math.nan, math.inf, -math.inf]),
    st.just([1.0, 2.0, 3.0]),  # a vector where a scalar, a matrix or 2 entries belong
    st.just([[1.0], [1.0, 2.0]]),
    st.just({"kind": [1]}),
    st.just([]),
    st.just([[]]),
)


def test_the_base_file_is_valid():
    cfg = parse_config(_BASE)
    assert cfg.scenario.plant.n == 2 and cfg.scenario.mrc.channels == 1


@FUZZ
@given(junk=TOML_JUNK, where=st.sampled_from(_NUMERIC))
def test_junk_in_a_numeric_key_is_a_config_error(junk, where):
    table, key = where
    data = {t: dict(v) for t, v in _BASE.items()}
    data[table][key] = junk
    with pytest.raises(ConfigError) as info:
        parse_config(data)
    assert table in str(info.value).lower()


@FUZZ
@given(kind=st.one_of(st.integers(), st.lists(st.integers(), max_size=2), st.text(max_size=3)))
def test_signal_kind_must_be_a_known_string(kind):
    data = {**_BASE, "signals": {"reference": [{"kind": kind}]}}
    with pytest.raises(ConfigError, match="kind"):
        parse_config(data)


@FUZZ
@given(text=st.text(max_size=200))
def test_arbitrary_text_is_a_config_error_or_a_scenario(text):
    try:
        loads_config(text)
    except ConfigError:
        pass


@FUZZ
@given(data=st.binary(max_size=200))
def test_arbitrary_bytes_in_a_scenario_file(tmp_path, data):
    path = tmp_path / "s.toml"
    path.write_bytes(data)
    with pytest.raises(ConfigError):
        load_config(path)


JSON = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.integers(),
        st.floats(allow_nan=False),
        st.text(max_size=3),
    ),
    lambda children: st.one_of(
        st.lists(children, max_size=3), st.dictionaries(st.text(max_size=3), children, max_size=3)
    ),
    max_leaves=12,
)


@FUZZ
@given(ko=JSON, wrap=st.booleans())
def test_gains_json_with_any_content(tmp_path, ko, wrap):
    body = {"Ko": ko, "Km": [[1.0]], "L": [[1.0]]}
    path = tmp_path / "g.json"
    path.write_text(json.dumps({"gains": body} if wrap else body))
    try:
        gains = load_gains(path)
    except ConfigError:
        return
    assert isinstance(gains, Gains)
    np.testing.assert_array_equal(gains.Ko, np.asarray(ko, dtype=float).reshape(gains.Ko.shape))


@FUZZ
@given(data=st.binary(max_size=100))
def test_gains_file_of_arbitrary_bytes(tmp_path, data):
    path = tmp_path / "g.json"
    path.write_bytes(data)
    with pytest.raises(ConfigError):
        load_gains(path)


@FUZZ
@given(
    option=st.sampled_from(["--dt", "--paths", "--seed", "--t-final"]),
    value=st.one_of(
        st.text(max_size=6).filter(lambda s: not s.startswith("-") or s[1:2].isdigit()),
        st.sampled_from(["0", "-1", "nan", "inf", "1e-400", "1e400", "2.5", "1_0", " 3"]),
    ),
)
def test_numeric_options_parse_or_exit_2(option, value):
    argv = ["simulate", "--example", "f18", "--gains", "paper", "--out", "o", option, value]
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:
        assert exc.code == EXIT_INPUT
        return
    parsed = getattr(args, option.lstrip("-").replace("-", "_"))
    if option == "--seed":
        assert isinstance(parsed, int) and parsed >= 0
    else:
        assert math.isfinite(parsed) and parsed > 0


@FUZZ
@given(data=st.binary(max_size=100))
def test_design_on_arbitrary_bytes_exits_2(tmp_path, capsys, data):
    path = tmp_path / "s.toml"
    path.write_bytes(data)
    assert main(["design", str(path)]) == EXIT_INPUT
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
