"""Per-path standard normals: an SFC64 stream, a 256-layer ziggurat, Philox for the rare rest.

Every simulation path ``p`` draws its normals from its own
:class:`numpy.random.SeedSequence` ``seed_p``, and its ``m``-th standard normal
is a fixed function ``N(seed_p, m)``. The simulator draws ``rank`` normals per
step, so step ``s``'s normal ``j`` is ``N(seed_p, s * rank + j)``. A path's
noise therefore depends neither on how paths are chunked, how steps are
blocked, nor on which engine or thread computes it. There are two
implementations of ``N`` that give the same numbers bit for bit: the NumPy one
here (:class:`PathNormals`) and the compiled one of the ``fast`` extra
(:mod:`eidmrc_toolbox.engines.normals_numba`).

The function ``N(seed, m)``
---------------------------
Bits: ``u = raw[m]``, the ``m``-th 64-bit output of ``numpy.random.SFC64(seed)``
(``random_raw()``; Doty-Humphrey's small fast chaotic generator, which passes
PractRand and BigCrush).

Ziggurat (Marsaglia and Tsang, 2000) with 256 layers of equal area ``v``
(:func:`ziggurat_tables`): layer ``i = u & 255``, sign bit ``(u >> 8) & 1``,
``a = u >> 12`` (52 bits), candidate ``x = a w_i``. If ``a < k_i`` the point
lies inside the density and ``±x`` is returned (98.5 % of draws). Otherwise
attempts ``t = 0, 1, ...`` each take the four outputs ``(v0, v1, v2, v3)`` of
Philox4x64-10 (Salmon et al., SC'11) at counter ``(m, t, 1, 0)`` with the key
``seed.generate_state(5, uint64)[3:]`` (words 0-2 seed SFC64; counter-based, so each rejected
normal has streams of its own), and uniforms ``U(v) = (v >> 11) 2^-53``:

* wedge of layer ``i >= 1``: accept ``±x`` if
  ``f_i + U(v0) (f_{i-1} - f_i) < exp(-x^2 / 2)``; else a new candidate from
  ``v3`` (layer, sign and ``a`` as above), accepted if ``a < k_i``, otherwise
  the next attempt tests it;
* base layer ``i = 0`` (the tail beyond ``r``): ``ξ = -log1p(-U(v0)) / r``,
  ``y = -log1p(-U(v1))``; accept ``±(r + ξ)`` if ``2 y > ξ^2``, else the next
  attempt samples the tail again.

Exactness: the layers have equal area to about 1e-13 of it (``r`` is solved
so that the top layer closes at ``x = 0``; one ulp of ``r`` moves the top
layer's area by 2.5e-13), so the accepted points are uniform under the density
and the result is standard normal to that rounding of the tables (about
1e-15 of probability).
The two implementations agree bit for bit: the fast path is one integer
comparison and exact float multiplications, and the rare slow path calls the C
library's ``exp`` and ``log1p`` in both (``math`` here, the same libm calls in
numba's kernel). So ``N`` is fixed for a given C math library; on another
platform's library a tail or wedge value (about 1.5 % of draws go there)
could differ in its last bit.

Cost: the NumPy sampler takes each path's raw bits from NumPy's own SFC64 (C
speed) and sends only the 1.5 % of rejected candidates through the vectorised
slow path (about 28 ns a normal here); the compiled sampler inlines all of it
(about 3 ns a normal, against 13 ns for ``Generator.standard_normal``).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.random.bit_generator import ISeedSequence

from .errors import DimensionError, InputError
from .seeding import PathSeeds, path_words

__all__ = [
    "LAYERS",
    "PathNormals",
    "ZigguratTables",
    "philox4x64",
    "sfc64_states",
    "ziggurat_tables",
]

LAYERS = 256
_BITS = 52  # mantissa bits of the candidate
_U64 = np.uint64
_MASK32 = _U64(0xFFFFFFFF)
# Philox4x64 multipliers and Weyl key increments (Salmon et al., 2011)
_M0, _M1 = _U64(0xD2E7470EE14C6C93), _U64(0xCA5A826395121157)
_W0, _W1 = _U64(0x9E3779B97F4A7C15), _U64(0xBB67AE8584CAA73B)
_ROUNDS = 10
_U53 = 2.0**-53
_EXP52 = _U64(0x4330000000000000)  # the bits of 2^52: (2^52 | a) as a double is 2^52 + a
_TWO52 = 2.0**52
_SIGN = _U64(1 << 63)
_RAW_WORDS = 4096  # raw bits read ahead per path (NumPy sampler)
_RAW_ELEMENTS = 1 << 21  # at most this many buffered over a chunk's paths (16 MB)


@dataclass(frozen=True)
class ZigguratTables:
    """The 256-layer ziggurat of ``f(x) = exp(-x^2/2)`` on ``x >= 0``.

    Attributes
    ----------
    k : numpy.ndarray
        uint64 (256,): a candidate ``a < k[i]`` of layer ``i`` is accepted at once.
    w : numpy.ndarray
        float64 (256,): ``x = a w[i]``, ``w[i] = x_i / 2^52``.
    f : numpy.ndarray
        float64 (256,): ``f(x_i)``; ``f[0] = 1`` (the top of layer 1).
    r : float
        Start of the tail (right edge of the base layer's density part).
    area : float
        Common area ``v`` of the layers.
    edges : numpy.ndarray
        ``x_i``: ``x_0 = v / f(r)`` (the base layer's width), ``x_255 = r``,
        decreasing towards the top layer ``x_1``.
    """

    k: np.ndarray
    w: np.ndarray
    f: np.ndarray
    r: float
    area: float
    edges: np.ndarray


def _density(x: float) -> float:
    return math.exp(-0.5 * x * x)


def _layer_area(r: float) -> float:
    """``v(r)``: the base layer's rectangle below ``f(r)`` plus the tail beyond ``r``."""
    return r * _density(r) + math.sqrt(math.pi / 2) * math.erfc(r / math.sqrt(2.0))


def _edges(r: float) -> tuple[np.ndarray, float]:
    """Layer edges for tail start ``r`` and the top layer's misfit ``f(x_1) + v/x_1 - 1``."""
    v = _layer_area(r)
    x = np.empty(LAYERS)
    x[0] = v / _density(r)
    x[LAYERS - 1] = r
    for i in range(LAYERS - 1, 1, -1):
        top = _density(x[i]) + v / x[i]
        if top >= 1.0:  # r too small: the layers reach the peak before the top one
            return x, top - 1.0 + (i - 1)
        x[i - 1] = math.sqrt(-2.0 * math.log(top))
    return x, _density(x[1]) + v / x[1] - 1.0


@functools.cache
def ziggurat_tables() -> ZigguratTables:
    """The ziggurat's tables, with ``r`` solved so that the top layer closes exactly.

    Returns
    -------
    ZigguratTables
        Tables shared by both samplers (computed once).
    """
    lo, hi = 3.5, 3.8  # the misfit changes sign once in between (r = 3.6541528853...)
    for _ in range(200):  # bisection to the last bit: the misfit is monotone in r
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if _edges(mid)[1] > 0.0:
            lo = mid
        else:
            hi = mid
    r = lo if abs(_edges(lo)[1]) < abs(_edges(hi)[1]) else hi  # the closer end of the bracket
    x, _ = _edges(r)
    scale = 2.0**_BITS
    k = np.zeros(LAYERS, dtype=np.uint64)
    k[0] = _U64(math.floor(r / x[0] * scale))
    k[2:] = np.floor(x[1:-1] / x[2:] * scale).astype(np.uint64)  # k[1] = 0: layer 1 has no core
    f = np.exp(-0.5 * x * x)
    f[0] = 1.0
    for arr in (k, x, f):
        arr.setflags(write=False)
    w = x / scale
    w.setflags(write=False)
    return ZigguratTables(k=k, w=w, f=f, r=r, area=_layer_area(r), edges=x)


def _uint64_rows(name: str, value, width: int) -> np.ndarray:
    """``value`` as a uint64 array of shape (n, >= width), else a DimensionError naming it."""
    arr = np.asarray(value)
    if arr.dtype != np.uint64 or arr.ndim != 2 or arr.shape[1] < width:
        raise DimensionError(
            f"{name} must be a uint64 array of shape (n, {width}); got {arr.dtype} {arr.shape}",
            argument=name,
        )
    return arr


def _mulhilo(a: np.ndarray, b: np.uint64) -> tuple[np.ndarray, np.ndarray]:
    """High and low 64 bits of ``a * b`` (uint64 arrays, 32-bit halves)."""
    lo = a * b
    a0, a1 = a & _MASK32, a >> _U64(32)
    b0, b1 = b & _MASK32, b >> _U64(32)
    t = a1 * b0 + ((a0 * b0) >> _U64(32))
    w1 = (t & _MASK32) + a0 * b1
    hi = a1 * b1 + (t >> _U64(32)) + (w1 >> _U64(32))
    return hi, lo


def philox4x64(counter: np.ndarray, key: np.ndarray) -> np.ndarray:
    """Philox4x64-10 of each counter with its key, vectorised.

    Parameters
    ----------
    counter : numpy.ndarray
        uint64 (n, 4).
    key : numpy.ndarray
        uint64 (n, 2).

    Returns
    -------
    numpy.ndarray
        uint64 (n, 4): ``numpy.random.Philox(key=key, counter=c - 1)``'s first
        four raw outputs for counter ``c``.

    Raises
    ------
    DimensionError
        ``counter`` or ``key`` is not a uint64 array of that shape, or their rows differ.
    """
    counter, key = _uint64_rows("counter", counter, 4), _uint64_rows("key", key, 2)
    if len(counter) != len(key):
        raise DimensionError(
            f"counter and key need one row each per block; got {len(counter)} and {len(key)}",
            argument="key",
        )
    c0, c1, c2, c3 = (np.array(counter[:, i], dtype=np.uint64) for i in range(4))
    k0, k1 = (np.array(key[:, i], dtype=np.uint64) for i in range(2))
    with np.errstate(over="ignore"):
        for _ in range(_ROUNDS):
            hi0, lo0 = _mulhilo(c0, _M0)
            hi1, lo1 = _mulhilo(c2, _M1)
            c0, c1, c2, c3 = hi1 ^ c1 ^ k0, lo1, hi0 ^ c3 ^ k1, lo0
            k0 = k0 + _W0
            k1 = k1 + _W1
    return np.stack([c0, c1, c2, c3], axis=1)


def sfc64_states(words: np.ndarray) -> np.ndarray:
    """SFC64 states seeded with ``words``, as ``numpy.random.SFC64`` seeds them.

    NumPy's seeding: ``(a, b, c) = words``, counter 1, then twelve outputs
    discarded; vectorised over paths.

    Parameters
    ----------
    words : numpy.ndarray
        uint64 (paths, >= 3): each path's seed words (the first three are used).

    Returns
    -------
    numpy.ndarray
        uint64 (paths, 4): ``(a, b, c, counter)``.

    Raises
    ------
    DimensionError
        ``words`` is not a uint64 array of shape (paths, >= 3).
    """
    words = _uint64_rows("words", words, 3)
    a, b, c = (np.array(words[:, i], dtype=np.uint64) for i in range(3))
    w = np.ones_like(a)
    for _ in range(12):
        u = a + b + w
        w += _U64(1)
        a = b ^ (b >> _U64(11))
        b = c + (c << _U64(3))
        c = ((c << _U64(24)) | (c >> _U64(40))) + u
    return np.stack([a, b, c, w], axis=1)


class _RawBits:
    """Each path's SFC64 stream (NumPy's own generator), read ahead in long runs.

    A ``random_raw`` call costs about a microsecond besides its bits, as much
    as 200 bits: a block of many paths and few steps would pay it per path
    and block, so each path's next bits are drawn :data:`_RAW_WORDS` at a time.
    """

    def __init__(self, words: np.ndarray):
        self.streams = [np.random.SFC64(_Words(w)) for w in words]  # type: ignore[arg-type]
        self.length = max(1, min(_RAW_WORDS, _RAW_ELEMENTS // max(1, len(self.streams))))
        self.buf = np.empty((len(self.streams), 0), dtype=np.uint64)
        self.pos = 0

    def take(self, out: np.ndarray) -> None:
        """Fill ``out`` (paths, count) with every path's next ``count`` bits."""
        count = out.shape[1]
        left = self.buf.shape[1] - self.pos
        if left < count:
            fresh = max(self.length, count) - left
            buf = np.empty((len(self.streams), left + fresh), dtype=np.uint64)
            buf[:, :left] = self.buf[:, self.pos :]
            for row, stream in zip(buf, self.streams, strict=True):
                row[left:] = stream.random_raw(fresh)
            self.buf, self.pos = buf, 0
        out[:] = self.buf[:, self.pos : self.pos + count]
        self.pos += count


class _Words(ISeedSequence):
    """Precomputed seed words handed to a NumPy bit generator."""

    def __init__(self, words: np.ndarray):
        self._words = words

    def generate_state(self, n_words, dtype=np.uint32):
        assert np.dtype(dtype) == np.uint64 and n_words <= self._words.size
        return self._words[:n_words]


def _candidates(u: np.ndarray, z: ZigguratTables):
    """Layer, sign, ``|x|`` and fast acceptance of raw candidates ``u``."""
    layer = (u & _U64(LAYERS - 1)).view(np.intp)  # < 256: the same bits; astype is slow
    negative = ((u >> _U64(8)) & _U64(1)).astype(bool)
    a = u >> _U64(12)
    x = a.astype(np.float64) * z.w[layer]
    return layer, negative, x, a < z.k[layer]


class _Scratch:
    """Work arrays of the NumPy fast path, kept between blocks.

    Fresh arrays of a block's size cost a page fault per 4 kB, several times
    the arithmetic; these are allocated once per size and reused.
    """

    def __init__(self) -> None:
        self.size = -1

    def views(self, shape: tuple[int, int]):
        n = shape[0] * shape[1]
        if n > self.size:
            self.u, self.a = np.empty(n, np.uint64), np.empty(n, np.uint64)
            self.layer, self.t = np.empty(n, np.intp), np.empty(n, np.uint64)
            self.x, self.ok = np.empty(n), np.empty(n, bool)
            self.size = n
        return tuple(
            arr[:n].reshape(shape) for arr in (self.u, self.a, self.layer, self.t, self.x, self.ok)
        )


def _fast_path(u: np.ndarray, z: ZigguratTables, scratch: _Scratch):
    """Signed candidates ``±a w_i`` of raw bits ``u``, their layers and fast acceptance.

    The same numbers as :func:`_candidates` without temporaries: ``a < 2^52``
    becomes a float by the exponent trick, and the sign bit is set directly.
    Returns views of ``scratch``.
    """
    _, a, layer, t, x, ok = scratch.views(u.shape)
    np.bitwise_and(u, _U64(LAYERS - 1), out=t)
    layer[...] = t.view(np.intp)  # < 256: the same bits (astype is slow)
    np.right_shift(u, _U64(12), out=a)
    np.take(z.k, layer, out=t)
    np.less(a, t, out=ok)
    a |= _EXP52
    xa = a.view(np.float64)
    xa -= _TWO52
    np.take(z.w, layer, out=x)
    x *= xa
    np.left_shift(u, _U64(55), out=t)  # bit 8 (the sign) to bit 63
    t &= _SIGN
    x.view(np.uint64)[...] |= t
    return x, layer, ok


def _slow_path(
    keys: np.ndarray,
    index: np.ndarray,
    layer: np.ndarray,
    negative: np.ndarray,
    x: np.ndarray,
    z: ZigguratTables,
) -> np.ndarray:
    """Finish rejected candidates (see the module docstring); returns their normals.

    ``keys`` (n, 2) and ``index`` (n,) are each candidate's path key and normal
    index; all n are worked on together, attempt by attempt.
    """
    exp, log1p = np.frompyfunc(math.exp, 1, 1), np.frompyfunc(math.log1p, 1, 1)
    out = np.empty(index.size)
    todo = np.arange(index.size)
    layer, negative, x = layer.copy(), negative.copy(), x.copy()
    attempt = 0
    while todo.size:
        ctr = np.zeros((todo.size, 4), dtype=np.uint64)
        ctr[:, 0], ctr[:, 1], ctr[:, 2] = index[todo], attempt, 1
        v = philox4x64(ctr, keys[todo])
        u0 = (v[:, 0] >> _U64(11)).astype(np.float64) * _U53
        li = layer[todo]
        tail = li == 0
        done = np.zeros(todo.size, dtype=bool)
        if tail.any():
            u1 = (v[tail, 1] >> _U64(11)).astype(np.float64) * _U53
            xi = -log1p(-u0[tail]).astype(np.float64) / z.r
            y = -log1p(-u1).astype(np.float64)
            ok = y + y > xi * xi
            sel = todo[tail][ok]
            out[sel] = z.r + xi[ok]
            done[np.flatnonzero(tail)[ok]] = True
        wedge = ~tail
        if wedge.any():
            lw, xw = li[wedge], x[todo[wedge]]
            fw = z.f[lw] + u0[wedge] * (z.f[lw - 1] - z.f[lw])
            ok = fw < exp(-0.5 * xw * xw).astype(np.float64)
            out[todo[wedge][ok]] = xw[ok]
            done[np.flatnonzero(wedge)[ok]] = True
            # the rest draw a fresh candidate from v3
            fresh = np.flatnonzero(wedge)[~ok]
            if fresh.size:
                nl, nn, nx, nok = _candidates(v[fresh, 3], z)
                ids = todo[fresh]
                layer[ids], negative[ids], x[ids] = nl, nn, nx
                out[ids[nok]] = nx[nok]
                done[fresh[nok]] = True
        todo = todo[~done]
        attempt += 1
    return np.where(negative, -out, out)


class PathNormals:
    """The normals ``N(seed_p, m)`` of a chunk of paths, ``rank`` per step, in blocks of steps.

    Parameters
    ----------
    seeds : sequence of numpy.random.SeedSequence, or PathSeeds
        One seed per path (:class:`~eidmrc_toolbox.seeding.PathSeeds` hashes
        a range of them at once).
    rank : int
        Normals per step and path.
    compiled : bool
        Use the compiled sampler (needs numba); the values are the same.
    threads : callable, optional
        ``threads(task)`` runs ``task(p0, p1)`` over ranges of the paths
        (:class:`~eidmrc_toolbox.engines.PathThreads`); compiled sampler only.
    """

    def __init__(
        self,
        seeds: Sequence[np.random.SeedSequence] | PathSeeds,
        rank: int,
        *,
        compiled: bool = False,
        threads=None,
    ):
        words = path_words(seeds, 5)  # 0-2 seed the SFC64 stream, 3-4 key the slow path
        self.keys = np.ascontiguousarray(words[:, 3:])
        self.rank = rank
        self.drawn = 0  # normals drawn per path so far: the next index m
        self._fill = None
        if compiled:
            from .engines.normals_numba import fill_normals

            self._fill = fill_normals
            self._state = sfc64_states(words)
            self._threads = threads
        else:
            # NumPy takes any ISeedSequence; its stubs name only SeedSequence
            self._bits = _RawBits(words)
            self._scratch = _Scratch()

    def reserve(self, out: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
        """Hand the next ``b`` steps of normals, for ``out``, to a kernel that draws them itself.

        For the compiled engine, which draws a range of paths' normals and
        advances them in one call per thread
        (:func:`~eidmrc_toolbox.engines.compiled.advance_block`). The sampler
        checks ``out`` as :meth:`take` does and counts its ``b`` steps as
        drawn; the kernel must fill exactly ``out`` for every path, as
        :func:`~eidmrc_toolbox.engines.normals_numba.fill_normals` does (which
        advances the states in place), so the values are those :meth:`take`
        would have given.

        Parameters
        ----------
        out : numpy.ndarray
            float64, C-contiguous, shape (b, rank, paths): where the kernel
            writes the normals.

        Returns
        -------
        state : numpy.ndarray
            uint64 (paths, 4), each path's SFC64 state at the first of these normals.
        keys : numpy.ndarray
            uint64 (paths, 2), the Philox keys of the slow path.
        m0 : int
            Index of the first of these normals (the same for every path).

        Raises
        ------
        InputError
            The sampler is not the compiled one (the NumPy sampler keeps
            read-ahead bits that a kernel cannot continue).
        DimensionError
            ``out`` has another shape, dtype or layout (the kernel does not
            check bounds).
        """
        if self._fill is None:
            raise InputError(
                "only the compiled sampler hands its normals to a kernel",
                argument="compiled",
            )
        self._check_out(out)
        m0 = self.drawn
        self.drawn += out.shape[0] * self.rank
        return self._state, self.keys, m0

    def _check_out(self, out: np.ndarray) -> None:
        n = len(self.keys)
        if (
            not isinstance(out, np.ndarray)
            or out.ndim != 3
            or out.shape[1:] != (self.rank, n)
            or out.dtype != np.float64
            or not out.flags.c_contiguous
        ):
            raise DimensionError(
                f"out must be a C-contiguous float64 array of shape (steps, {self.rank}, {n}); "
                f"got {getattr(out, 'dtype', type(out).__name__)} {getattr(out, 'shape', '')}",
                argument="out",
            )

    def take(self, out: np.ndarray) -> None:
        """Fill ``out`` (b, rank, paths) with the next ``b`` steps of every path's normals.

        Parameters
        ----------
        out : numpy.ndarray
            float64, C-contiguous, shape (b, rank, paths) with this sampler's
            ``rank`` and number of paths.

        Raises
        ------
        DimensionError
            ``out`` has another shape, dtype or layout (the compiled sampler
            does not check bounds: a wrong ``out`` would corrupt memory).
        """
        self._check_out(out)
        b, rank, n_paths = out.shape
        count = b * rank
        if self._fill is not None:
            fill, state, keys, m0 = self._fill, self._state, self.keys, self.drawn

            def task(p0: int, p1: int) -> None:
                fill(state, keys, m0, out, p0, p1)

            if self._threads is None:
                task(0, n_paths)
            else:
                self._threads(task)
            self.drawn += count
            return
        z = ziggurat_tables()
        u = self._scratch.views((n_paths, count))[0]
        self._bits.take(u)
        values, layer, ok = _fast_path(u, z, self._scratch)
        rejected = np.flatnonzero(~ok.ravel())
        if rejected.size:
            _, negative, x, _ = _candidates(u.ravel()[rejected], z)
            p, q = np.divmod(rejected, count)
            values.ravel()[rejected] = _slow_path(
                self.keys[p],
                (self.drawn + q).astype(np.uint64),
                layer.ravel()[rejected],
                negative,
                x,
                z,
            )
        out.reshape(count, n_paths)[:] = values.T
        self.drawn += count
