"""Engine selection: names are validated where the run options are built."""

import pytest

from eidmrc_toolbox.engines import ENGINES, check_engine, select_engine
from eidmrc_toolbox.errors import InputError
from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.simulate import simulate


def test_unknown_engine_is_refused_by_name():
    ex = f18(t_final=0.1)
    with pytest.raises(InputError, match="engine must be one of") as info:
        simulate(ex, ex.paper_gains, dt=1e-3, engine="gpu")
    assert info.value.argument == "engine"


def test_every_listed_engine_resolves_to_a_block_function():
    for name in ENGINES:
        assert check_engine(name) == name
        assert callable(select_engine(name, 1))


def test_compiled_available_names_a_bad_engine():
    from eidmrc_toolbox.engines import _compiled_engine, compiled_available

    assert compiled_available("loop") is False and compiled_available("scan") is False
    assert compiled_available("auto") is (_compiled_engine() is not None)
    with pytest.raises(InputError, match="engine"):
        compiled_available("fortran")
