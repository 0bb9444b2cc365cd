"""Scenario files: round trip, strictness about keys, clear errors."""

import numpy as np
import pytest

from eidmrc_toolbox.config import (
    ConfigError,
    load_config,
    loads_config,
    parse_config,
    scenario_to_toml,
    tomllib,
)
from eidmrc_toolbox.errors import InputError


@pytest.fixture
def f18_toml(f18_example):
    return scenario_to_toml(f18_example, f18_example.paper_parameters.as_kwargs())


def test_round_trip_reproduces_the_scenario(f18_example, f18_toml, tmp_path):
    path = tmp_path / "f18.toml"
    path.write_text(f18_toml)
    cfg = load_config(path)
    s, ex = cfg.scenario, f18_example
    for key in ("A", "B1", "C", "B2", "AS"):
        np.testing.assert_array_equal(getattr(s.plant, key), getattr(ex.plant, key))
    np.testing.assert_array_equal(s.mrc.wm, ex.mrc.wm)
    np.testing.assert_array_equal(s.eid.Ae, ex.eid.Ae)
    t = np.linspace(0, 60, 301)
    np.testing.assert_allclose(s.reference(t), ex.reference(t))
    np.testing.assert_allclose(s.disturbance(t), ex.disturbance(t))
    x = np.array([[0.3, -1.0]])
    np.testing.assert_allclose(s.plant.nonlinearity(0.0, x), ex.plant.nonlinearity(0.0, x))
    assert cfg.design["gamma"] == 1e-6
    assert s.t_final == 60.0 and s.tracking == "state"
    np.testing.assert_array_equal(s.x0, [0.1, 0.2])


def test_minimal_file_and_first_order_filter():
    cfg = loads_config(
        """
        [plant]
        A = [[0.0, 1.0], [-2.0, -3.0]]
        B1 = [[0.0], [1.0]]
        C = [[1.0, 0.0]]
        [mrc]
        period = 1.0
        cutoff = 30.0
        [eid]
        cutoff = 20.0
        [scenario]
        tracking = "output"
        """
    )
    s = cfg.scenario
    assert s.mrc.channels == 1 and s.tracking == "output"
    np.testing.assert_allclose(s.eid.dc_gain, [[20.0 / 21.0]])  # first_order, leak 1
    np.testing.assert_allclose(s.reference(1.0), [0.0])
    assert cfg.design == {}


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda d: d["plant"].update(Q=[[1.0]]), "unknown key"),
        (lambda d: d.update(solver={}), "unknown key"),
        (lambda d: d["mrc"].pop("period"), "missing key"),
        (lambda d: d["mrc"].update(period=-2.0), r"\[mrc\].*period must be positive"),
        (lambda d: d["plant"].update(B1=[[1.0, 2.0]]), r"\[plant\].*B1"),
        (lambda d: d["signals"]["reference"][0].update(kind="square"), "kind must be one of"),
        (lambda d: d["signals"]["reference"][0].update(amp=1.0), "unknown key"),
        (lambda d: d["signals"].update(reference=[{"kind": "zero"}]), "must have 2 channels"),
        (lambda d: d["design"].update(gama=1.0), "unknown key"),
        (lambda d: d["eid"].update(cutoff=[1.0, 2.0]), "either cutoff"),
        (lambda d: d["plant"]["nonlinearity"].update(kind="cubic"), "linear_state_coupling"),
        (lambda d: d.update(plant=3), "must be a table"),
    ],
)
def test_malformed_files_raise_config_errors(f18_toml, edit, match):
    data = tomllib.loads(f18_toml)
    edit(data)
    with pytest.raises(ConfigError, match=match) as info:
        parse_config(data)
    assert isinstance(info.value, InputError)


def test_unreadable_and_invalid_toml(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant\nA = 1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_callable_nonlinearity_cannot_be_written(f18_example):
    import dataclasses

    plant = dataclasses.replace(f18_example.plant, nonlinearity=lambda t, x: 0 * x)
    with pytest.raises(ConfigError, match="LinearStateCoupling"):
        scenario_to_toml(dataclasses.replace(f18_example, plant=plant))


def test_module_docstring_example_parses():
    import textwrap

    import eidmrc_toolbox.config as config

    block = config.__doc__.split("::", 1)[1].split('"""')[0]
    cfg = loads_config(textwrap.dedent(block))
    assert cfg.design == {"gamma": 1e-6}
    assert cfg.scenario.mrc.channels == 2
    np.testing.assert_allclose(cfg.scenario.reference(0.5), [0.5, 0.0], atol=1e-12)


def test_design_keys_follow_the_designer_options():
    from eidmrc_toolbox.config import DESIGN_KEYS
    from eidmrc_toolbox.design.designer import design_eid_mrc
    from eidmrc_toolbox.design.options import DesignOptions

    assert DESIGN_KEYS == set(DesignOptions.field_names()) - {"tracking"}
    # every key a [design] table may set is documented by the designer (numpydoc names lines)
    names = set()
    for line in design_eid_mrc.__doc__.splitlines():
        if line.startswith("    ") and not line.startswith("     ") and " : " in line:
            names |= {n.strip() for n in line.split(" : ")[0].split(",")}
    assert names >= DESIGN_KEYS
