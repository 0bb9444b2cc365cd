"""Studies on one machine: executors, checkpoint/resume, ensembles, robustness sampling.

Expected values come from outside the code under test: the kept paths of
``simulate`` (a second method for the streamed moments), the loop-at-a-time gain
margin of ``loop_shape`` (frequency domain) for the stability boundary found by
the spectrum, ``closed_loop`` for the nominal mismatched loop, the moments of the
uniform distribution for the sampler.
"""

from __future__ import annotations

import json
import os
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest

from eidmrc_toolbox import closed_loop, delay_spectrum, simulate, simulate_ensemble
from eidmrc_toolbox.errors import EidMrcError, InputError
from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.loop_response import loop_shape
from eidmrc_toolbox.signals import Ramp, Stack
from eidmrc_toolbox.spectrum import delay_spectrum_matrices
from eidmrc_toolbox.studies import (
    PlantUncertainty,
    TaskError,
    WorkerLostError,
    mismatched_system,
    open_runner,
    robustness_study,
    run_ensemble,
    sample_perturbation,
)

EX = f18(t_final=1.5)
RUN = dict(dt=1e-3, n_paths=11, seed=7, windows=[(0.5, 1.5)], block_size=4)


def _zero_delta(scenario):
    d = sample_perturbation(PlantUncertainty(), scenario, np.random.SeedSequence(0))
    return {k: np.zeros_like(v) for k, v in d.items()} | {"choice": np.array([-1])}


def _same(a, b):
    assert a.n_paths == b.n_paths
    for group in ("mean", "std", "rms", "peak"):
        ga, gb = getattr(a, group), getattr(b, group)
        assert ga.keys() == gb.keys()
        for k in ga:
            assert np.array_equal(ga[k], gb[k]), (group, k)


# ------------------------------------------------------------------ executors --
def _times(shared, x):
    return shared * x


def _fail(shared, x):
    raise RuntimeError("boom")


def _die_once(marker, x):
    if x == 2 and not os.path.exists(marker):
        open(marker, "w").close()
        os._exit(1)  # the worker process dies mid-run
    return x * x


def _die_always(shared, x):
    if x == 1:
        os._exit(1)
    return x


def test_runner_serial_threads_and_errors():
    with open_runner(None) as r:
        assert r.run(_times, 3, [1, 2]) == [3, 6]
    with ThreadPoolExecutor(2) as pool, open_runner(pool) as r:
        assert r.run(_times, 3, list(range(9))) == [3 * i for i in range(9)]
        with pytest.raises(TaskError, match="boom"):
            r.run(_fail, 0, [1])
    with pytest.raises(InputError, match="executor"):
        with open_runner(42):
            pass


def test_broken_process_pool_is_retried_then_reported(tmp_path):
    marker = str(tmp_path / "died")
    with ProcessPoolExecutor(2) as pool, open_runner(pool) as r:
        assert r.run(_die_once, marker, list(range(5))) == [0, 1, 4, 9, 16]
    assert os.path.exists(marker)
    with ProcessPoolExecutor(1) as pool, open_runner(pool, retries=1) as r:
        with pytest.raises(WorkerLostError) as info:
            r.run(_die_always, None, [0, 1, 2])
    assert 1 in info.value.lost and isinstance(info.value, EidMrcError)


# ------------------------------------------------------------------ ensembles --
def test_run_ensemble_matches_the_kept_paths_and_simulate_ensemble():
    st = run_ensemble(EX, EX.paper_gains, fields=("x", "e"), **RUN)
    kw = {k: v for k, v in RUN.items() if k not in ("block_size", "windows")}
    paths = simulate(EX, EX.paper_gains, record_every=1, **kw)  # every path, every step
    assert np.allclose(st.mean["x"], paths.x.mean(axis=1), rtol=0, atol=1e-13)
    assert np.allclose(st.std["e"], paths.e.std(axis=1, ddof=1), rtol=1e-9, atol=1e-14)
    win = (paths.t >= 0.5) & (paths.t < 1.5)
    rms = np.sqrt((paths.e[win] ** 2).mean(axis=0))
    assert np.allclose(st.rms["e"][0], rms, rtol=1e-12)
    ref = simulate_ensemble(
        EX,
        EX.paper_gains,
        chunk_size=4,
        fields=("x", "e"),
        quantile_fields=(),
        **{k: v for k, v in RUN.items() if k != "block_size"},
    )
    _same(st, ref)  # same blocks, same merge order: bitwise


def test_ensemble_on_a_process_pool_is_bitwise_serial():
    serial = run_ensemble(EX, EX.paper_gains, **RUN)
    with ProcessPoolExecutor(2) as pool:
        _same(serial, run_ensemble(EX, EX.paper_gains, executor=pool, **RUN))


def test_resume_equals_uninterrupted_and_refuses_another_run(tmp_path):
    full = run_ensemble(EX, EX.paper_gains, **RUN)
    folder = tmp_path / "run"
    run_ensemble(EX, EX.paper_gains, checkpoint=folder, **RUN)
    blocks = sorted(folder.glob("block_*.npz"))
    assert len(blocks) == 3 and json.loads((folder / "manifest.json").read_text())["n_blocks"] == 3
    blocks[1].unlink()  # an interrupted run: one block missing
    stamp = blocks[0].stat().st_mtime_ns
    seen = []
    resumed = run_ensemble(
        EX, EX.paper_gains, checkpoint=folder, resume=True, progress=seen.append, **RUN
    )
    _same(full, resumed)
    assert seen == [1.0] and blocks[0].stat().st_mtime_ns == stamp  # only the lost block ran
    with pytest.raises(InputError, match="already holds a run"):
        run_ensemble(EX, EX.paper_gains, checkpoint=folder, **RUN)
    with pytest.raises(InputError, match="different run"):
        run_ensemble(EX, EX.paper_gains, checkpoint=folder, resume=True, **(RUN | {"seed": 8}))
    with pytest.raises(InputError, match="checkpoint"):
        run_ensemble(EX, EX.paper_gains, resume=True, **RUN)


def test_run_ensemble_bad_input():
    with pytest.raises(InputError, match="fields"):
        run_ensemble(EX, EX.paper_gains, fields=("nope",), **RUN)
    with pytest.raises(InputError, match=r"block_size|chunk_size"):
        run_ensemble(EX, EX.paper_gains, **(RUN | {"block_size": 0}))
    with pytest.raises(InputError, match="scenario"):
        run_ensemble("f18", EX.paper_gains)


# ----------------------------------------------------------------- robustness --
def test_uncertainty_validation():
    with pytest.raises(InputError, match="actuator"):
        PlantUncertainty(actuator=1.0)
    with pytest.raises(InputError, match="A"):
        PlantUncertainty(A=-0.1)
    with pytest.raises(InputError, match="distribution"):
        PlantUncertainty(distribution="cauchy")
    with pytest.raises(InputError, match="disturbances"):
        PlantUncertainty(disturbances=("ramp",))
    with pytest.raises(InputError, match="actuator"):  # truncated to (-1, 1): std below 1
        PlantUncertainty(actuator=1.5, distribution="normal")
    PlantUncertainty(A=1.5, distribution="normal")  # unbounded entries: a std may exceed 1


def test_sampler_moments_and_per_sample_seeds():
    u = PlantUncertainty(A=0.2, actuator=0.05)
    root = np.random.SeedSequence(11)
    draws = [
        sample_perturbation(u, EX, child.spawn(2)[0])["A"].ravel() for child in root.spawn(2000)
    ]
    a = np.concatenate(draws)
    assert np.abs(a).max() <= 0.2
    z_mean = a.mean() / np.sqrt(0.2**2 / 3 / a.size)  # U(-r, r): variance r^2 / 3
    var_sd = np.sqrt((0.2**4 / 5 - (0.2**2 / 3) ** 2) / a.size)
    z_var = (a.var() - 0.2**2 / 3) / var_sd
    assert abs(z_mean) < 4 and abs(z_var) < 4


def test_nominal_mismatched_loop_is_closed_loop_14():
    s = mismatched_system(EX, EX.paper_gains, PlantUncertainty(), _zero_delta(EX))
    sp = delay_spectrum_matrices(s.M, s.Bd @ s.Cy, s.delay, count=2)
    ref = delay_spectrum(closed_loop(EX.plant, EX.mrc, EX.eid, EX.paper_gains, hf="linear"))
    assert sp.abscissa == pytest.approx(ref.abscissa, abs=1e-9)


def test_actuator_stability_boundary_is_the_gain_margin():
    """The spectrum of the mismatched loop flips where loop_shape's gain margin says."""
    ex = f18()
    gm = loop_shape(ex.plant, ex.mrc, ex.eid, ex.paper_gains).channels[0].gain_margin
    assert 1.005 < gm < 1.05  # the paper's gains are fragile at the first actuator
    abscissae = []
    for factor in (gm * 0.99, gm * 1.01):
        delta = _zero_delta(ex) | {"actuator": np.array([factor - 1.0, 0.0])}
        s = mismatched_system(ex, ex.paper_gains, PlantUncertainty(), delta)
        # 160 nodes resolve |Im s| <~ 115 rad/s, where S peaks (the crossing root)
        sp = delay_spectrum_matrices(s.M, s.Bd @ s.Cy, s.delay, count=2, strict=False, nodes=160)
        abscissae.append(sp.abscissa)
    assert abscissae[0] < 0 < abscissae[1]


def test_robustness_study_reproducible_per_sample_and_resumable(tmp_path):
    u = PlantUncertainty(A=0.02, period=0.05, disturbance=0.3, AS=0.5)
    kw = dict(seed=5, windows=[(0.5, 1.5)], block_size=3)
    small = robustness_study(EX, EX.paper_gains, u, n_samples=4, **kw)
    big = robustness_study(EX, EX.paper_gains, u, n_samples=7, checkpoint=tmp_path / "r", **kw)
    assert np.array_equal(small.rms, big.rms[:4]) and np.array_equal(
        small.delta["A"], big.delta["A"][:4]
    )
    (tmp_path / "r" / "block_00001.npz").unlink()
    again = robustness_study(
        EX, EX.paper_gains, u, n_samples=7, checkpoint=tmp_path / "r", resume=True, **kw
    )
    assert np.array_equal(again.rms, big.rms) and np.array_equal(again.status, big.status)
    # small-gain certificate => stable for every delay: every sample, P(stable) = 1
    assert big.delay_independent.all() and big.probability_stable == 1.0
    assert np.isfinite(big.cost).all() and big.worst(2)[0]["cost"] == big.cost.max()
    lo, hi = big.stability_interval()
    assert lo < 1.0 == hi
    json.dumps(big.summary())


def test_robustness_noise_free_cost_is_the_simulated_rms():
    u = PlantUncertainty(disturbance=0.5)
    res = robustness_study(
        EX, EX.paper_gains, u, n_samples=2, seed=3, windows=[(0.5, 1.5)], noise=False, dt=1e-3
    )
    scale = 1.0 + res.delta["disturbance"][1]
    import dataclasses

    from eidmrc_toolbox.studies import ScaledSignal

    sc = dataclasses.replace(EX, disturbance=ScaledSignal(EX.disturbance, scale))
    path = simulate(sc, EX.paper_gains, dt=1e-3, noise=False, record_every=1)
    win = (path.t >= 0.5) & (path.t < 1.5)
    expected = np.sqrt((path.e[win, 0] ** 2).mean(axis=0))
    assert np.allclose(res.rms[1, 0], expected, rtol=1e-10)
    assert res.cost[1] == pytest.approx(expected.max(), rel=1e-10)


def test_robustness_bad_input():
    with pytest.raises(InputError, match="uncertainty"):
        robustness_study(EX, EX.paper_gains, {"A": 0.1})
    with pytest.raises(InputError, match="spectrum"):
        robustness_study(EX, EX.paper_gains, PlantUncertainty(), spectrum="some")
    with pytest.raises(InputError, match="n_samples"):
        robustness_study(EX, EX.paper_gains, PlantUncertainty(), n_samples=0)


def test_plot_robustness():
    import matplotlib

    matplotlib.use("Agg")
    import control
    import matplotlib.pyplot as plt

    from eidmrc_toolbox.plots.robustness import plot_robustness

    res = robustness_study(
        EX, EX.paper_gains, PlantUncertainty(period=0.05), n_samples=3, seed=1, windows=[(0.5, 1.5)]
    )
    cplt = plot_robustness({"paper": res, "again": res})
    assert isinstance(cplt, control.ControlPlot) and cplt.axes.shape == (1, 2)
    assert len(cplt.lines[0, 0]) == 2
    plt.close(cplt.figure)
    with pytest.raises(InputError, match="results"):
        plot_robustness([res])


# --------------------------------------------------------------------- sweeps --
def _affine(state, x):
    return state["a"] * x + state["b"]


def _make_state(context):
    return {"a": context, "b": 1}


def test_parameter_sweep_setup_once_per_block_and_order():
    from eidmrc_toolbox.studies import parameter_sweep

    values = list(range(10))
    with ThreadPoolExecutor(3) as pool:
        out = parameter_sweep(
            _affine, values, setup=_make_state, context=3, executor=pool, n_blocks=4
        )
    assert out == [3 * v + 1 for v in values]
    with pytest.raises(InputError, match="values"):
        parameter_sweep(_affine, [], context=1)
    with pytest.raises(InputError, match="n_blocks"):
        parameter_sweep(_affine, [1], context={"a": 1, "b": 0}, n_blocks=0)


def test_cutoff_sweep_keeps_gains_and_agrees_with_sweep_cutoff():
    from eidmrc_toolbox.design import sweep_cutoff
    from eidmrc_toolbox.studies import cutoff_sweep

    ex = f18()
    scales = [0.01, 0.05, 0.3, 1.0]
    kw = dict(gain_bound=100.0, decay_rate=1e-3)
    ref = sweep_cutoff(ex.plant, ex.mrc, ex.eid, scales, **kw)
    pts = cutoff_sweep(ex.plant, ex.mrc, ex.eid, scales, n_blocks=2, **kw)
    assert [p.feasible for p in pts] == ref.feasible.tolist()
    for p, r in zip(pts, ref.points, strict=True):
        if r.gain_norms is not None:
            assert np.allclose(p.gain_norms, r.gain_norms, rtol=1e-6)
            assert np.linalg.norm(p.gains.Ko, 2) == pytest.approx(p.gain_norms[0])
    with pytest.raises(InputError, match="objective"):
        cutoff_sweep(ex.plant, ex.mrc, ex.eid, scales, objective="min_gain")
    with pytest.raises(InputError, match="scales"):
        cutoff_sweep(ex.plant, ex.mrc, ex.eid, [0.1, -1.0], **kw)


def test_a_scaled_disturbance_keeps_the_nominal_jumps():
    """ScaledSignal(Stack of Ramps, c) against Ramps with c-scaled slopes (a second way to
    write the same signal), jumps on the grid: a scale that dropped the one-sided limits
    smeared each jump over a step (an O(1) difference there)."""
    import dataclasses

    from eidmrc_toolbox.studies import ScaledSignal

    ex = dataclasses.replace(EX, t_final=0.3)
    nominal = Stack([Ramp(2.0, 0.05, 0.15), Ramp(-1.0, 0.1, 0.2)])
    c = np.array([1.5, -0.5])
    direct = Stack([Ramp(2.0 * c[0], 0.05, 0.15), Ramp(-1.0 * c[1], 0.1, 0.2)])
    runs = [
        simulate(dataclasses.replace(ex, disturbance=d), EX.paper_gains, dt=1e-3, noise=False)
        for d in (ScaledSignal(nominal, c), direct)
    ]
    scale = np.abs(runs[1].x).max()
    np.testing.assert_allclose(runs[0].x, runs[1].x, rtol=0, atol=1e-12 * scale)


def test_cutoff_sweep_checks_scales_and_options_as_sweep_cutoff_does():
    from eidmrc_toolbox.studies import cutoff_sweep

    for scales in ([True], [[0.1, 1.0]], [1e306], "0.1"):
        with pytest.raises(InputError) as err:
            cutoff_sweep(EX.plant, EX.mrc, EX.eid, scales, gain_bound=100.0)
        assert err.value.argument == "scales"
    with pytest.raises(InputError) as err:  # a dict is not a DesignOptions
        cutoff_sweep(EX.plant, EX.mrc, EX.eid, [0.1], options={"gain_bound": 100.0})
    assert err.value.argument == "options"
