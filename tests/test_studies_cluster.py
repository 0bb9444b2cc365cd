"""Studies on a real Dask cluster: two worker processes started by the test itself.

Everything is compared bit for bit with the serial run of the same seed and
block size, including a run during which a worker process is killed.
"""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from eidmrc_toolbox.examples import f18  # noqa: E402
from eidmrc_toolbox.studies import PlantUncertainty, robustness_study, run_ensemble  # noqa: E402

EX = f18(t_final=1.5)
RUN = dict(dt=1e-3, n_paths=24, seed=21, windows=[(0.5, 1.5)], block_size=3)


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(
        processes=True, n_workers=2, threads_per_worker=1, dashboard_address=None
    )
    cl = distributed.Client(cluster)
    yield cl
    cl.close()
    cluster.close()


def _same(a, b):
    for group in ("mean", "std", "rms", "peak"):
        for k, v in getattr(a, group).items():
            assert np.array_equal(v, getattr(b, group)[k]), (group, k)


def test_ensemble_on_dask_is_bitwise_serial(client):
    serial = run_ensemble(EX, EX.paper_gains, **RUN)
    _same(serial, run_ensemble(EX, EX.paper_gains, executor=client, **RUN))
    # a scheduler address: the study connects its own client and closes it
    address = client.scheduler.address
    _same(serial, run_ensemble(EX, EX.paper_gains, executor=address, **RUN))


def test_killed_worker_does_not_change_the_result(client, tmp_path):
    serial = run_ensemble(EX, EX.paper_gains, **RUN)
    pids = list(client.run(os.getpid).values())
    killed = []

    def kill_after_first_block(fraction):
        if not killed:
            os.kill(pids[0], signal.SIGKILL)
            killed.append(fraction)

    result = run_ensemble(
        EX,
        EX.paper_gains,
        executor=client,
        progress=kill_after_first_block,
        checkpoint=tmp_path / "run",
        **RUN,
    )
    assert killed and killed[0] < 1.0
    _same(serial, result)
    client.wait_for_workers(2, timeout=60)  # the nanny restarts the worker


def test_robustness_study_on_dask_is_bitwise_serial(client, tmp_path):
    u = PlantUncertainty(A=0.02, period=0.05, disturbance=0.3)
    kw = dict(n_samples=8, seed=4, windows=[(0.5, 1.5)], block_size=2)
    serial = robustness_study(EX, EX.paper_gains, u, **kw)
    dask = robustness_study(EX, EX.paper_gains, u, executor=client, checkpoint=tmp_path / "r", **kw)
    for name in ("rms", "peak", "cost", "abscissa", "status", "delay_independent"):
        assert np.array_equal(
            getattr(serial, name), getattr(dask, name), equal_nan=name in ("abscissa",)
        ), name
    for k, v in serial.delta.items():
        assert np.array_equal(v, dask.delta[k])


def test_cutoff_sweep_on_dask_is_bitwise_serial(client):
    from eidmrc_toolbox.studies import cutoff_sweep

    ex = f18()
    scales = np.geomspace(0.01, 1.0, 6)
    kw = dict(gain_bound=100.0, decay_rate=1e-3, n_blocks=2)
    serial = cutoff_sweep(ex.plant, ex.mrc, ex.eid, scales, **kw)
    dask = cutoff_sweep(ex.plant, ex.mrc, ex.eid, scales, executor=client, **kw)
    for a, b in zip(serial, dask, strict=True):
        assert (a.scale, a.feasible, a.status, a.gain_norms) == (
            b.scale,
            b.feasible,
            b.status,
            b.gain_norms,
        )
        if a.gains is not None:
            assert all(
                np.array_equal(getattr(a.gains, k), getattr(b.gains, k)) for k in ("Ko", "Km", "L")
            )
