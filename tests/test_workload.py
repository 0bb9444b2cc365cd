"""Workload estimates: absurd runs are refused in milliseconds, with the estimate.

The memory estimate is checked against the truth: the peak traced by
``tracemalloc`` during a run whose kept paths dominate.
"""

import time
import tracemalloc

import numpy as np
import pytest

from eidmrc_toolbox import InputError
from eidmrc_toolbox.ensemble import run_options
from eidmrc_toolbox.integrators import discretise
from eidmrc_toolbox.simulate import _PATH_FIELDS, eid_mrc_system, simulate, simulate_ensemble
from eidmrc_toolbox.workload import (
    MAX_SECONDS,
    Workload,
    available_memory,
    check_step_count,
    check_workload,
    simulation_workload,
)


@pytest.mark.parametrize(
    "call, kwargs, argument, fragment",
    [
        pytest.param(simulate, dict(n_paths=10**7, dt=1e-3), "n_paths", "GiB", id="paths-1e7"),
        pytest.param(
            simulate_ensemble, dict(n_paths=10**9, dt=1e-3), "n_paths", "paths", id="ens-paths-1e9"
        ),
        pytest.param(simulate, dict(dt=1e-9), "dt", "GiB", id="dt-1e-9"),
        pytest.param(simulate, dict(dt=1e-300), "dt", "steps", id="dt-1e-300"),
        pytest.param(simulate, dict(t_final=1e9, dt=1e-4), "t_final", "steps", id="t_final-1e9"),
        pytest.param(
            simulate_ensemble, dict(t_final=1e9, dt=1e-4), "t_final", "days", id="ens-t_final-1e9"
        ),
    ],
)
def test_issue_11_runaway_workloads_are_refused_early(
    f18_example, call, kwargs, argument, fragment
):
    ex = f18_example
    start = time.perf_counter()
    with pytest.raises(InputError, match=fragment) as info:
        call(ex, ex.paper_gains, **kwargs)
    assert time.perf_counter() - start < 2.0
    assert info.value.argument == argument


def test_memory_estimate_bounds_the_traced_peak(f18_example):
    ex = f18_example
    system = eid_mrc_system(ex, ex.paper_gains)
    kw = dict(dt=1e-3, t_final=1.0, n_paths=120, record_every=1, seed=1)
    opts = run_options(**kw)
    dims = sum(system.outputs[k][0].shape[0] for k in _PATH_FIELDS)
    est = simulation_workload(
        system, discretise(system, 1e-3, "exponential"), opts, record_dims=dims, moment_dims=0
    )
    tracemalloc.start()
    try:
        simulate(ex, ex.paper_gains, **kw)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # kept paths: 1001 times x 120 paths x dims x 8 bytes, twice, plus ~16 MB of buffers
    assert peak <= est.memory_bytes <= 2.0 * peak + 20e6


def test_check_workload_against_a_given_memory():
    small = Workload(n_steps=1e3, n_paths=10, memory_bytes=1e9, seconds=1.0)
    assert check_workload(small, memory=2 * 10**9) is small
    with pytest.raises(InputError, match="GiB") as info:
        check_workload(small, memory=10**9)
    assert info.value.argument == "n_paths"
    slow = Workload(n_steps=1e12, n_paths=1, memory_bytes=1.0, seconds=2 * MAX_SECONDS)
    with pytest.raises(InputError, match="days"):
        check_workload(slow, memory=10**9)


def test_step_count_and_available_memory():
    assert check_step_count(60.0, 1e-4) == pytest.approx(6e5)
    with pytest.raises(InputError, match="steps") as info:
        check_step_count(1e10, 1e-300)  # the ratio overflows to inf
    assert info.value.argument == "dt"
    mem = available_memory()
    assert mem is None or mem > 0


def test_ordinary_runs_are_not_refused(f18_example):
    ex = f18_example
    opts = run_options(dt=1e-4, t_final=60.0, n_paths=1000, seed=0)
    system = eid_mrc_system(ex, ex.paper_gains)
    w = simulation_workload(
        system, discretise(system, 1e-4, "exponential"), opts, record_dims=2, moment_dims=16
    )
    assert w.memory_bytes < 2**30 and w.seconds < 3600
    assert np.isfinite(w.seconds)
