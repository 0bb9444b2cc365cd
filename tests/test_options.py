"""DesignOptions: one validated list of options, floors and caps that stop runaway work."""

import numpy as np
import pytest

from eidmrc_toolbox import InputError
from eidmrc_toolbox.config import DESIGN_KEYS
from eidmrc_toolbox.design.options import (
    MAX_SPECTRUM_NODES,
    RELATIVE_TOLERANCE_FLOOR,
    DesignOptions,
)


@pytest.mark.parametrize(
    ("kw", "argument"),
    [
        (dict(min_gain_rtol=1e-17), "min_gain_rtol"),  # 1 + 1e-17 == 1: the bisection never ends
        (dict(min_gain_rtol=0.5 * RELATIVE_TOLERANCE_FLOOR), "min_gain_rtol"),
        (dict(spectrum_max_nodes=10**9), "spectrum_max_nodes"),
        (dict(spectrum_max_nodes=MAX_SPECTRUM_NODES + 1), "spectrum_max_nodes"),
        (dict(spectrum_max_nodes=1), "spectrum_max_nodes"),
        (dict(solver=3), "solver"),
        (dict(solver_options="fast"), "solver_options"),
        (dict(bogus=1), "bogus"),
    ],
)
def test_unmeetable_or_runaway_options_are_refused(kw, argument):
    with pytest.raises(InputError) as err:
        DesignOptions.from_mapping(kw)
    assert err.value.argument == argument


def test_limits_themselves_are_accepted():
    opts = DesignOptions(
        min_gain_rtol=RELATIVE_TOLERANCE_FLOOR, spectrum_max_nodes=MAX_SPECTRUM_NODES
    )
    assert opts.min_gain_rtol == RELATIVE_TOLERANCE_FLOOR


def test_normalisation_and_round_trip():
    opts = DesignOptions(solver="scs", gain_bound=5, formulation="paper")
    assert opts.solver == "SCS" and opts.structure == "relaxed"
    assert opts.gain_bound == (5.0, 5.0, 5.0)
    again = DesignOptions.from_mapping(opts.to_dict())
    assert again == opts
    assert opts.replace(margin=1e-5).margin == 1e-5 and opts.margin == 1e-6


def test_config_design_keys_are_the_option_fields():
    assert DESIGN_KEYS | {"tracking"} == set(DesignOptions.field_names())


def test_resolve_merges_overrides_into_the_base_or_the_defaults():
    from eidmrc_toolbox.design.options import DesignOptions

    base = DesignOptions(margin=1e-3)
    assert DesignOptions.resolve(None, {}) == DesignOptions()
    assert DesignOptions.resolve(base, {}) is base
    merged = DesignOptions.resolve(base, {"decay_rate": 0.5})
    assert (merged.margin, merged.decay_rate) == (1e-3, 0.5)
    with pytest.raises(InputError) as err:
        DesignOptions.resolve({"margin": 1e-3}, {})
    assert err.value.argument == "options"


def test_cutoff_scales_are_positive_and_keep_the_cutoff_finite(f18_example):
    from eidmrc_toolbox.design.cutoff import cutoff_scales

    grid = cutoff_scales(f18_example.mrc, (0.5, 2))
    assert grid.dtype == float and grid.tolist() == [0.5, 2.0]
    assert float(np.abs(f18_example.mrc.wm).max()) * 1e306 == np.inf  # 250 x 1e306 overflows
    for bad in ([], [0.0], [-1.0], [True], [[0.5]], ["1"], [1e306]):
        with pytest.raises(InputError) as err:
            cutoff_scales(f18_example.mrc, bad)
        assert err.value.argument == "scales"
