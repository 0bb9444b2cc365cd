"""The compiled (numba) block engine against the NumPy loop engine and exact moments."""

import subprocess
import sys

import control
import numpy as np
import pytest

from eidmrc_toolbox import MRC, EIDFilter, Gains, InputError, Scenario, StochasticPlant
from eidmrc_toolbox.engines import select_engine
from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.signals import Sinusoid, Stack
from eidmrc_toolbox.simulate import _PATH_FIELDS, eid_mrc_system, simulate

# The documented bounds of engines/compiled.py: the two engines' states agree to
# this fraction of their largest magnitude, outputs that are differences of
# large terms (w_hat, u) to the second. The EID filter state xe is w_hat
# filtered, so it inherits w_hat's cancellation (1.2e-12 of its magnitude
# measured with SciPy 1.17's OpenBLAS on F-18): it is held to the second bound.
STATE_AGREEMENT = 1e-12
OUTPUT_AGREEMENT = 1e-10
STATES = ("x", "x_hat")


@pytest.fixture(scope="module")
def compiled():
    """The compiled engine's module; the tests using it skip without numba."""
    pytest.importorskip("numba")
    from eidmrc_toolbox.engines import compiled

    return compiled


def three_state_case(AS):
    """n = 3, m = 1, q = 2 (non-square), P = 1: LQR/observer gains, a stable loop."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -3.0, -3.0]])
    B1 = np.array([[0.0], [0.0], [1.0]])
    C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    K, _, _ = control.lqr(A, B1, np.eye(3), 1.0)
    Lt, _, _ = control.lqr(A.T, C.T, np.eye(3), np.eye(2))
    sc = Scenario(
        plant=StochasticPlant(A, B1, C, AS=AS),
        mrc=MRC(period=1.0, cutoff=[20.0, 10.0]),
        eid=EIDFilter(Ae=[[-6.0]], Be=[[5.0]], Ce=[[1.0]]),
        reference=Stack((Sinusoid(0.5, 2 * np.pi), Sinusoid(0.4, 2 * np.pi, phase=1.0))),
        disturbance=Sinusoid(0.4, 3.0),
        x0=[0.1, 0.0, 0.0],
        xo0=[0.0, 0.0, 0.0],
        t_final=3.0,
        tracking="output",
    )
    return sc, Gains(Ko=-K, Km=np.full((1, 2), 0.3), L=Lt.T)


def assert_engines_agree(a, b):
    """Every recorded path signal of two results equal to its bound x its largest magnitude."""
    for name in _PATH_FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        bound = STATE_AGREEMENT if name in STATES else OUTPUT_AGREEMENT
        scale = max(np.abs(y).max(), 1e-300)
        assert np.abs(x - y).max() <= bound * scale, (name, np.abs(x - y).max() / scale)


def test_auto_picks_the_compiled_engine(compiled):
    assert select_engine("auto", 1) is compiled.advance_block
    assert select_engine("numba", 1000) is compiled.advance_block
    assert select_engine("loop", 1) is not compiled.advance_block


def test_f18_single_path_60_s_matches_the_loop_engine(compiled):
    """The paper's run (ramps on at 15 s and off at 45 s, delay line active from 2 s)."""
    ex = f18()
    fast = simulate(ex, ex.paper_gains, seed=1, engine="numba")
    ref = simulate(ex, ex.paper_gains, seed=1, engine="loop")
    assert fast.t[-1] == pytest.approx(60.0)
    assert np.abs(fast.x).max() > 0.1  # the run did something
    assert_engines_agree(fast, ref)


@pytest.mark.parametrize("noise", [True, False])
def test_f18_several_paths_split_delay_start_match_the_loop_engine(compiled, noise):
    """5 paths, P / dt = 6666.67 (interpolated delay line, the step containing t = P split)."""
    ex = f18()
    kw = dict(dt=3e-4, t_final=4.5, n_paths=5, seed=3, noise=noise, record_every=5)
    fast = simulate(ex, ex.paper_gains, engine="numba", **kw)
    ref = simulate(ex, ex.paper_gains, engine="loop", **kw)
    assert_engines_agree(fast, ref)
    if not noise:
        np.testing.assert_array_equal(fast.x[:, 0], fast.x[:, 4])


def test_nonsquare_large_noise_plant_matches_and_is_independent_of_chunking(compiled):
    """n = 3, AS = 1.5 I, past the delay start (P / dt = 333.3): the loop engine agrees;
    a path's states are bitwise the same whether integrated alone or with others."""
    sc, gains = three_state_case(AS=1.5 * np.eye(3))
    kw = dict(dt=3e-3, n_paths=6, seed=4, record_every=1)
    together = simulate(sc, gains, engine="numba", chunk_size=6, **kw)
    alone = simulate(sc, gains, engine="numba", chunk_size=1, **kw)
    ref = simulate(sc, gains, engine="loop", chunk_size=6, **kw)
    assert_engines_agree(together, ref)
    np.testing.assert_array_equal(together.x, alone.x)


@pytest.mark.parametrize(
    "case, dt, times",
    [("three-state", 1e-2, (0.3, 0.6, 0.98)), ("f18", 5e-4, (0.3,))],
)
def test_compiled_moments_match_the_moment_ode(compiled, moments, case, dt, times):
    """4000 paths through the kernel (chunks of 125) on [0, P): mean and covariance of x,
    |z| < 4.5, against the exact moment ODE (large noise AS = 1.5 I; the stiff F-18 loop,
    whose stiff mode the one-normal exponential-Euler step gets wrong here at z = 14)."""
    if case == "f18":
        sc = f18()
        gains = sc.paper_gains
    else:
        sc, gains = three_state_case(AS=1.5 * np.eye(3))
    mean, cov = moments.exact_moments(eid_mrc_system(sc, gains), times)
    res = simulate(
        sc,
        gains,
        dt=dt,
        t_final=max(times),
        n_paths=4000,
        seed=11,
        record_every=round(0.02 / dt),
        chunk_size=125,
        engine="numba",
    )
    n = sc.plant.n
    for t, m, C in zip(times, mean, cov, strict=True):
        j = int(np.argmin(np.abs(res.t - t)))
        assert res.t[j] == pytest.approx(t)  # the times are recorded ones
        z_mean, z_cov = moments.moment_z_scores(res.x[j], m[:n], C[:n, :n])
        assert np.abs(z_mean).max() < 4.5 and np.abs(z_cov).max() < 4.5, (t, z_mean, z_cov)


def test_numba_engine_without_numba_names_the_fast_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "numba", None)  # import numba now raises ImportError
    monkeypatch.delitem(sys.modules, "eidmrc_toolbox.engines.compiled", raising=False)
    with pytest.raises(InputError, match=r"fast extra") as info:
        select_engine("numba", 1)
    assert info.value.argument == "engine"
    from eidmrc_toolbox.engines import scan
    from eidmrc_toolbox.engines.loop import advance_block

    assert select_engine("auto", 1) is scan.advance_block  # the NumPy fallback for few paths
    assert select_engine("auto", scan.MAX_PATHS + 1) is advance_block


def test_importing_the_package_does_not_import_numba():
    code = "import sys, eidmrc_toolbox; assert 'numba' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_threads_change_no_state(compiled, monkeypatch):
    """600 paths of F-18 on one thread and on three: every recorded signal bit for bit."""
    import eidmrc_toolbox.integrators as integrators

    ex = f18()
    kw = dict(t_final=0.2, n_paths=600, seed=4, record_every=50, chunk_size=600, engine="numba")
    runs = []
    for n in (1, 3):
        monkeypatch.setattr(integrators, "path_threads", lambda paths, n=n: n)
        runs.append(simulate(ex, ex.paper_gains, **kw))
    for name in _PATH_FIELDS:
        a, b = getattr(runs[0], name), getattr(runs[1], name)
        assert np.array_equal(a, b), name


def test_path_threads_rule(monkeypatch):
    from eidmrc_toolbox.engines import MIN_PATHS_PER_THREAD, path_threads

    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.setattr("os.sched_getaffinity", lambda pid: {0, 1, 2, 3}, raising=False)
    assert path_threads(1) == 1
    assert path_threads(2 * MIN_PATHS_PER_THREAD - 1) == 1  # each thread gets enough paths
    assert path_threads(3 * MIN_PATHS_PER_THREAD) == 3
    assert path_threads(10_000) == 4  # one per usable CPU
    monkeypatch.setenv("OMP_NUM_THREADS", "2")  # what Dask workers and batch jobs set
    assert path_threads(10_000) == 2
    monkeypatch.setenv("OMP_NUM_THREADS", "junk")  # ignored, as OpenMP runtimes do
    assert path_threads(10_000) == 4


def test_path_threads_cover_the_paths_and_report_errors():
    from eidmrc_toolbox.engines import PathThreads

    with PathThreads(1003, 3) as threads:
        assert threads.ranges[0][0] == 0 and threads.ranges[-1][1] == 1003
        assert all(
            a[1] == b[0] for a, b in zip(threads.ranges[:-1], threads.ranges[1:], strict=True)
        )
        assert all(p0 % 8 == 0 for p0, _ in threads.ranges)
        seen = np.zeros(1003, dtype=int)

        def mark(p0, p1):
            seen[p0:p1] += 1

        threads(mark)
        assert np.all(seen == 1)

        def fail(p0, p1):
            if p0 > 0:
                raise RuntimeError(f"range {p0}")

        with pytest.raises(RuntimeError, match="range"):
            threads(fail)


@pytest.mark.parametrize("threads", [None, 3])
def test_normals_drawn_in_the_kernel_equal_normals_drawn_before(compiled, threads):
    """advance_block(normals=...) draws and advances in one call per thread: same bits.

    The same blocks (odd sizes, one of them a single step) advanced from a
    sampler that fills ``eta`` first and from one the kernel draws itself;
    the states and the normals left in ``eta`` are equal bit for bit.
    """
    from eidmrc_toolbox.engines import PathThreads
    from eidmrc_toolbox.integrators import discretise
    from eidmrc_toolbox.normals import PathNormals
    from eidmrc_toolbox.seeding import PathSeeds

    ex = f18()
    disc = discretise(eid_mrc_system(ex, ex.paper_gains), 1e-4, "exponential")
    N, nw, rank, cols = disc.Phi.shape[0], disc.noise_rows, disc.noise_rank, disc.noise_cols
    n_paths, K = 389, N + nw + 1 + 4
    rng = np.random.default_rng(7)
    W = np.empty((40, N, K))
    W[:, :, :N], W[:, :, N : N + nw] = disc.Phi, disc.Psi
    W[:, :, N + nw :] = 1e-3 * rng.standard_normal((40, N, K - N - nw))
    seeds = PathSeeds(11, (), 0, n_paths)
    z_start = rng.standard_normal((N, n_paths))
    pool = None if threads is None else PathThreads(n_paths, threads)
    runs = []
    try:
        for in_kernel in (False, True):
            noise = PathNormals(seeds, rank, compiled=True, threads=pool)
            Z = np.zeros((41, K, n_paths))
            Z[:, N + nw] = 1.0
            Z[0, :N] = z_start
            eta = np.empty((40, rank, n_paths))
            states = []
            for b in (40, 1, 17):
                Z[:b, N + nw + 1 :] = 0.1 * np.sin(np.arange(b * 4 * n_paths)).reshape(b, 4, -1)
                if in_kernel:
                    compiled.advance_block(Z, W, eta, b, N, cols, rank, pool, normals=noise)
                else:
                    noise.take(eta[:b])
                    compiled.advance_block(Z, W, eta, b, N, cols, rank, pool)
                states.append((Z[1 : b + 1, :N].copy(), eta[:b].copy()))
                Z[0, :N] = Z[b, :N]
            runs.append((states, noise.drawn))
    finally:
        if pool is not None:
            pool.close()
    (before, drawn_before), (inside, drawn_inside) = runs
    assert drawn_before == drawn_inside == 58 * rank
    for (za, ea), (zb, eb) in zip(before, inside, strict=True):
        assert np.array_equal(ea.view(np.uint64), eb.view(np.uint64))
        assert np.array_equal(za, zb)


def test_sub_blocks_and_threads_change_no_state_with_normals_in_the_kernel(compiled, monkeypatch):
    """Step matrices in sub-blocks of 7 steps (several kernel calls per block), 2 threads."""
    import eidmrc_toolbox.integrators as integrators

    ex = f18()
    kw = dict(t_final=0.05, n_paths=300, seed=9, record_every=3, chunk_size=300, engine="numba")
    monkeypatch.setattr(integrators, "path_threads", lambda paths: 1)
    reference = simulate(ex, ex.paper_gains, **kw)
    monkeypatch.setattr(integrators, "path_threads", lambda paths: 2)
    monkeypatch.setattr(integrators, "_STEP_MATRIX_ELEMENTS", 7 * 8 * 21)
    split = simulate(ex, ex.paper_gains, **kw)
    for name in _PATH_FIELDS:
        assert np.array_equal(getattr(reference, name), getattr(split, name)), name


def test_path_threads_a_pool_thread_that_starts_late_leaves_its_range_to_the_caller():
    """The pool's only thread is busy elsewhere: the caller runs both ranges and returns."""
    import threading

    from eidmrc_toolbox.engines import PathThreads

    with PathThreads(1000, 2) as threads:
        (a0, a1), (b0, b1) = threads.ranges  # contiguous, on multiples of 8
        assert a0 == 0 and a1 == b0 and b1 == 1000 and a1 % 8 == 0 and 400 < a1 < 600
        release = threading.Event()
        busy = threads._pool.submit(release.wait, 30)  # occupies the pool's thread
        caller, done = threading.get_ident(), []
        threads(lambda p0, p1: done.append((p0, p1, threading.get_ident())))
        assert [(p0, p1) for p0, p1, _ in done] == threads.ranges
        assert all(ident == caller for *_, ident in done)
        release.set()
        assert busy.result(timeout=30)


def test_aligned_zeros_start_on_a_cache_line():
    from eidmrc_toolbox.engines import aligned_zeros

    for shape in [(3, 5, 7), (50, 21, 1000), (1,)]:
        a = aligned_zeros(shape)
        assert a.shape == shape and a.flags.c_contiguous and a.dtype == np.float64
        assert a.ctypes.data % 64 == 0 and not a.any()
