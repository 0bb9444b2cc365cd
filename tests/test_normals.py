"""The per-path normals: NumPy's bit generators, exact tables, two equal samplers, statistics."""

import math

import numpy as np
import pytest
from scipy import integrate, special, stats

from eidmrc_toolbox import DimensionError, InputError, normals
from eidmrc_toolbox.normals import PathNormals, philox4x64, sfc64_states, ziggurat_tables
from eidmrc_toolbox.seeding import PathSeeds


def seeds(n, entropy=11):
    return [np.random.SeedSequence(entropy, spawn_key=(i,)) for i in range(n)]


@pytest.fixture(scope="module")
def compiled_sampler():
    """Skip without numba (the NumPy sampler is tested either way)."""
    pytest.importorskip("numba")


def test_layers_have_equal_area_and_the_top_one_closes():
    """Each layer's area from the exact density; the base layer's tail by quadrature."""
    z = ziggurat_tables()
    x, f = z.edges, lambda t: math.exp(-0.5 * t * t)
    tail, _ = integrate.quad(f, z.r, np.inf, epsabs=1e-15, epsrel=1e-14)
    assert z.area == pytest.approx(z.r * f(z.r) + tail, rel=1e-12)
    assert x[0] * f(z.r) == pytest.approx(z.area, rel=1e-13)  # base layer: rectangle + tail
    tops = [1.0] + [f(t) for t in x[1:-1]]  # layer i spans y in [f(x_i), f(x_{i-1})], f(x_0) := 1
    for i in range(1, normals.LAYERS):
        assert x[i] * (tops[i - 1] - f(x[i])) == pytest.approx(z.area, rel=1e-12), i
    assert z.r == 3.6541528853610088  # Marsaglia and Tsang's value, the correctly rounded root
    np.testing.assert_array_equal(z.f[1:], [f(t) for t in x[1:]])
    assert z.f[0] == 1.0
    # fast acceptance: a candidate below k[i] lies left of the layer above's edge
    scale = 2.0**52
    assert np.all(z.k[2:] / scale <= x[1:-1] / x[2:]) and z.k[1] == 0
    assert z.k[0] / scale <= z.r / x[0]


def test_philox_is_numpys_philox():
    rng = np.random.default_rng(3)
    key = rng.integers(0, 2**64, size=(5, 2), dtype=np.uint64)
    ctr = rng.integers(1, 2**63, size=(5, 4), dtype=np.uint64)
    ours = philox4x64(ctr, key)
    for k, c, row in zip(key, ctr, ours, strict=True):
        ref = np.random.Philox(key=k, counter=c - np.array([1, 0, 0, 0], np.uint64)).random_raw(4)
        assert np.array_equal(row, ref)


def test_sfc64_seeding_is_numpys():
    s = seeds(20)
    words = np.array([q.generate_state(3, np.uint64) for q in s])
    states = sfc64_states(words)
    for q, st in zip(s, states, strict=True):
        assert np.array_equal(st, np.random.SFC64(q).state["state"]["state"])


def fast_path_reference(raw):
    """The ziggurat's fast path written out from the module docstring, on NumPy's raw bits."""
    z = ziggurat_tables()
    layer = (raw & np.uint64(255)).astype(np.int64)
    a = raw >> np.uint64(12)
    x = a.astype(np.float64) * z.w[layer]
    x[((raw >> np.uint64(8)) & np.uint64(1)) == 1] *= -1.0
    return x, a < z.k[layer], layer


def test_fast_path_uses_numpys_sfc64_bits():
    s = seeds(3)
    n = PathNormals(s, 2)
    out = np.empty((5000, 2, 3))
    n.take(out)
    for p, q in enumerate(s):
        raw = np.random.SFC64(q).random_raw(10000)
        x, ok, _ = fast_path_reference(raw)
        got = out[:, :, p].ravel()
        assert np.array_equal(got[ok], x[ok])
        assert ok.mean() == pytest.approx(0.985, abs=0.01) and not ok.all()


@pytest.mark.parametrize("threads", [None, 2])
def test_compiled_and_numpy_samplers_agree_bit_for_bit(compiled_sampler, threads):
    """2.4e6 normals with and without threads; then blocks of odd sizes."""
    s = seeds(300, entropy=2024)
    pool = None
    if threads:
        from eidmrc_toolbox.engines import PathThreads

        pool = PathThreads(300, threads)
    a, b = PathNormals(s, 4), PathNormals(s, 4, compiled=True, threads=pool)
    oa, ob = np.empty((2000, 4, 300)), np.empty((2000, 4, 300))
    a.take(oa)
    b.take(ob)
    if pool is not None:
        pool.close()
    assert np.array_equal(oa.view(np.uint64), ob.view(np.uint64))  # -0.0 and 0.0 told apart
    assert (np.abs(oa) > ziggurat_tables().r).sum() > 300  # tail draws (expected about 640)
    # blocks of odd sizes continue the same streams
    a2, b2 = PathNormals(s[:7], 3), PathNormals(s[:7], 3, compiled=True)
    pieces_a, pieces_b = [], []
    for steps in (1, 5, 2, 13):
        pa, pb = np.empty((steps, 3, 7)), np.empty((steps, 3, 7))
        a2.take(pa)
        b2.take(pb)
        pieces_a.append(pa)
        pieces_b.append(pb)
    whole = np.empty((21, 3, 7))
    PathNormals(s[:7], 3).take(whole)
    assert np.array_equal(np.concatenate(pieces_a), whole)
    assert np.array_equal(np.concatenate(pieces_b), whole)


def test_slow_path_cases_agree_bit_for_bit(compiled_sampler):
    """Every candidate that misses the fast path, both samplers, counted by case."""
    s = seeds(40, entropy=99)
    a, b = PathNormals(s, 1), PathNormals(s, 1, compiled=True)
    oa, ob = np.empty((50_000, 1, 40)), np.empty((50_000, 1, 40))
    a.take(oa)
    b.take(ob)
    assert np.array_equal(oa, ob)
    raw = np.stack([np.random.SFC64(q).random_raw(50_000) for q in s])
    x, ok, layer = fast_path_reference(raw)
    slow = ~ok
    assert slow.sum() > 20_000
    assert (slow & (layer == 0)).sum() > 50  # tail
    got = oa[:, 0, :].T
    # refused wedges: the returned value differs from the first candidate
    assert (slow & (layer > 0) & (got != x)).sum() > 100
    assert (slow & (layer > 0) & (got == x)).sum() > 100  # accepted wedges


def test_chunks_and_seed_ranges_give_each_path_its_own_stream():
    ps = PathSeeds(5, (), 0, 30)
    whole = np.empty((10, 2, 30))
    PathNormals(ps, 2).take(whole)
    part = np.empty((10, 2, 10))
    PathNormals(PathSeeds(5, (), 10, 20), 2).take(part)
    assert np.array_equal(whole[:, :, 10:20], part)
    listed = np.empty((10, 2, 30))
    PathNormals(list(ps), 2).take(listed)
    assert np.array_equal(whole, listed)


def test_normals_are_standard_normal():
    """2e6 draws, fixed seed: moments, KS, fine-binned chi-square and tails, honest z-scores."""
    out = np.empty((100_000, 4, 5))
    PathNormals(seeds(5, entropy=7), 4).take(out)
    a = out.ravel()
    n = a.size
    assert abs(a.mean()) * math.sqrt(n) < 4.5
    assert abs(a.var() - 1.0) / math.sqrt(2.0 / n) < 4.5
    assert abs(np.mean(a**4) - 3.0) / math.sqrt(96.0 / n) < 4.5
    assert stats.kstest(a, "norm").pvalue > 1e-4
    edges = np.concatenate([np.linspace(0.0, 4.0, 801), [np.inf]])
    counts, _ = np.histogram(np.abs(a), edges)
    p = np.diff(special.erf(edges / math.sqrt(2.0)))
    chi2 = np.sum((counts - n * p) ** 2 / (n * p))
    assert stats.chi2.sf(chi2, len(p) - 1) > 1e-4
    for level in (ziggurat_tables().r, 4.0, 4.5):
        q = math.erfc(level / math.sqrt(2.0))
        k = np.sum(np.abs(a) > level)
        assert abs(k - n * q) / math.sqrt(n * q * (1 - q)) < 4.5, level


def test_normals_are_uncorrelated_across_draws_steps_and_paths():
    out = np.empty((200_000, 4, 3))
    PathNormals(seeds(3, entropy=8), 4).take(out)
    pairs = [
        (out[:, 0, 0], out[:, 1, 0]),  # two normals of one step
        (out[:, 0, 0], out[:, 3, 0]),
        (out[1:, 0, 0], out[:-1, 3, 0]),  # consecutive steps
        (out[:, 0, 0], out[:, 0, 1]),  # two paths
        (out[:, 2, 1], out[:, 2, 2]),
    ]
    for u, v in pairs:
        assert abs(np.corrcoef(u, v)[0, 1]) * math.sqrt(u.size) < 4.5
        assert abs(np.corrcoef(u * u, v * v)[0, 1]) * math.sqrt(u.size) < 4.5


def test_numpy_sampler_refills_its_read_ahead_in_the_middle_of_a_block(monkeypatch):
    """Takes that straddle the read-ahead buffer's end continue every stream exactly."""
    monkeypatch.setattr(normals, "_RAW_WORDS", 700)
    s = seeds(6, entropy=3)
    pieces = []
    sampler = PathNormals(s, 1)
    for steps in (500, 650, 1, 900):
        piece = np.empty((steps, 1, 6))
        sampler.take(piece)
        pieces.append(piece)
    whole = np.empty((2051, 1, 6))
    PathNormals(s, 1).take(whole)
    assert np.array_equal(np.concatenate(pieces), whole)
    raw = np.random.SFC64(s[2]).random_raw(2051)
    x, ok, _ = fast_path_reference(raw)
    assert np.array_equal(whole[ok, 0, 2], x[ok])


def _philox_block(key, m, attempt):
    """NumPy's own Philox at counter (m, attempt, 1, 0): the slow path's four words."""
    ctr = np.array([m, attempt, 1, 0], dtype=np.uint64) - np.array([1, 0, 0, 0], np.uint64)
    if m == 0:  # borrow: (0, t, 1, 0) - 1 = (2^64 - 1, t - 1, 1, 0), or (.., 0, 0) when t = 0
        ctr = np.array(
            [2**64 - 1, attempt - 1 if attempt else 2**64 - 1, 1 if attempt else 0, 0], np.uint64
        )
    return [int(v) for v in np.random.Philox(key=key, counter=ctr).random_raw(4)]


def _normal_reference(u, key, m):
    """N(seed, m) for a candidate u that misses the fast path, scalar, from the module docstring."""
    z = ziggurat_tables()

    def split(bits):
        layer, negative, a = bits & 255, (bits >> 8) & 1, bits >> 12
        return layer, negative, a, float(a) * float(z.w[layer])

    def uniform(v):
        return (v >> 11) * 2.0**-53

    layer, negative, a, x = split(u)
    attempt = 0
    while True:
        v0, v1, _, v3 = _philox_block(key, m, attempt)
        attempt += 1
        if layer == 0:  # the tail beyond r
            xi = -math.log1p(-uniform(v0)) / z.r
            if 2.0 * -math.log1p(-uniform(v1)) > xi * xi:
                x = z.r + xi
                break
            continue
        lo, hi = float(z.f[layer]), float(z.f[layer - 1])
        if lo + uniform(v0) * (hi - lo) < math.exp(-0.5 * x * x):
            break
        layer, negative, a, x = split(v3)
        if a < int(z.k[layer]):
            break
    return -x if negative else x


@pytest.mark.parametrize("compiled", [False, True])
def test_every_slow_case_matches_a_scalar_reference(compiled, request):
    """Both samplers against N written out from the docstring on NumPy's own SFC64 and Philox.

    16 paths x 40 000 normals: about 9600 slow cases (tail, tail retried, wedge accepted,
    wedge refused and a fresh candidate), each compared bit for bit.
    """
    if compiled:
        request.getfixturevalue("compiled_sampler")
    ps = PathSeeds(31337, (2, 9), 1000, 1016)
    out = np.empty((10_000, 4, 16))
    PathNormals(ps, 4, compiled=compiled).take(out)
    slow = 0
    for p, seed in enumerate(ps):
        key = np.asarray(seed.generate_state(5, np.uint64)[3:], dtype=np.uint64)
        raw = np.random.SFC64(seed).random_raw(40_000)
        got = out[:, :, p].ravel()
        x, ok, _ = fast_path_reference(raw)
        assert np.array_equal(got[ok].view(np.uint64), x[ok].view(np.uint64))
        for m in np.flatnonzero(~ok):
            ref = _normal_reference(int(raw[m]), key, int(m))
            assert np.float64(ref).view(np.uint64) == got[m].view(np.uint64), (p, m)
            slow += 1
    assert slow > 8000


def test_tail_draws_follow_the_normal_tail():
    """Base-layer candidates past the core go to the tail: KS against the tail beyond r, signs."""
    z = ziggurat_tables()
    rng = np.random.default_rng(12)
    n = 100_000
    a = rng.integers(int(z.k[0]), 2**52, n, dtype=np.uint64)
    sign = rng.integers(0, 2, n, dtype=np.uint64)
    u = (a << np.uint64(12)) | (sign << np.uint64(8))  # layer 0
    keys = rng.integers(0, 2**64, (n, 2), dtype=np.uint64)
    index = rng.integers(0, 2**40, n, dtype=np.uint64)
    layer, negative, x, _ = normals._candidates(u, z)
    out = normals._slow_path(keys, index, layer, negative, x, z)
    tail = special.erfc(z.r / math.sqrt(2.0))

    def tail_cdf(s):
        return 1.0 - special.erfc(s / math.sqrt(2.0)) / tail

    assert stats.kstest(np.abs(out), tail_cdf).pvalue > 1e-4
    assert np.abs(out).min() > z.r
    assert np.array_equal(np.signbit(out), sign == 1)


def test_take_refuses_an_out_it_cannot_fill():

    sampler = PathNormals(seeds(3), 2)
    for bad in (
        np.empty((4, 2, 5)),  # more paths than seeds
        np.empty((4, 3, 3)),  # another rank
        np.empty((4, 2, 6))[:, :, ::2],  # not contiguous
        np.empty((4, 2, 3), dtype=np.float32),
    ):
        with pytest.raises(DimensionError, match="out"):
            sampler.take(bad)


def test_philox_and_seeding_refuse_arrays_of_the_wrong_kind():
    from eidmrc_toolbox.errors import DimensionError

    key = np.ones((2, 2), dtype=np.uint64)
    with pytest.raises(DimensionError, match="counter"):
        philox4x64(np.ones((2, 3), dtype=np.uint64), key)
    with pytest.raises(DimensionError, match="key"):
        philox4x64(np.ones((2, 4), dtype=np.uint64), np.ones((2, 2)))  # float keys
    with pytest.raises(DimensionError, match="one row each"):
        philox4x64(np.ones((3, 4), dtype=np.uint64), key)
    with pytest.raises(DimensionError, match="words"):
        sfc64_states(np.ones((4, 2), dtype=np.uint64))


def test_reserve_hands_the_next_normals_to_a_kernel(compiled_sampler):
    """reserve(b) + fill_normals give what take() gives; the NumPy sampler refuses."""
    from eidmrc_toolbox.engines.normals_numba import fill_normals

    s = seeds(20, entropy=5)
    a, b = PathNormals(s, 3, compiled=True), PathNormals(s, 3, compiled=True)
    oa, ob = np.empty((9, 3, 20)), np.empty((9, 3, 20))
    a.take(oa[:4])
    b.take(ob[:4])
    state, keys, m0 = b.reserve(ob[4:])
    assert m0 == 12 and b.drawn == 27
    fill_normals(state, keys, m0, ob[4:], 0, 20)
    a.take(oa[4:])
    assert np.array_equal(oa.view(np.uint64), ob.view(np.uint64))
    with pytest.raises(InputError, match="compiled"):
        PathNormals(s, 3).reserve(ob[:1])
    for bad in (np.empty((2, 3, 19)), np.empty((2, 3, 20), np.float32), ob[:, :, ::2], 5):
        with pytest.raises(DimensionError):  # the kernel would write out of bounds
            b.reserve(bad)
    assert b.drawn == 27  # a refused call counts nothing
