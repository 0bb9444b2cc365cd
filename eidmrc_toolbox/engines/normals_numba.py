"""The compiled sampler of :mod:`eidmrc_toolbox.normals` (the ``fast`` extra).

It computes the same function ``N(seed, m)`` as the NumPy sampler, bit for bit
(``tests/test_normals.py`` compares them, and the raw bits with NumPy's own
SFC64 and Philox): SFC64 and the ziggurat's fast path inline, and the rare
slow path with Philox4x64-10 (its 64 x 64 -> 128-bit products as single LLVM
multiplications) and the C library's ``exp`` and ``log1p``, as in the NumPy
sampler. It fills a
range of paths so that threads can share a chunk (``nogil``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from llvmlite import ir
from numba import njit, types, uint64
from numba.extending import intrinsic

from ..normals import ziggurat_tables

__all__ = ["fill_normals"]

_M0, _M1 = uint64(0xD2E7470EE14C6C93), uint64(0xCA5A826395121157)
_W0, _W1 = uint64(0x9E3779B97F4A7C15), uint64(0xBB67AE8584CAA73B)
_U53 = 2.0**-53


@intrinsic
def _mulhilo_intrinsic(typingctx, a, b):  # pragma: no cover - compiled
    """``(hi, lo)`` of the 128-bit product of two uint64."""
    if a != types.uint64 or b != types.uint64:
        return None
    sig = types.UniTuple(types.uint64, 2)(types.uint64, types.uint64)

    def codegen(context, builder, signature, args):
        wide = ir.IntType(128)
        p = builder.mul(builder.zext(args[0], wide), builder.zext(args[1], wide))
        lo = builder.trunc(p, ir.IntType(64))
        hi = builder.trunc(builder.lshr(p, ir.Constant(wide, 64)), ir.IntType(64))
        return context.make_tuple(builder, signature.return_type, [hi, lo])

    return sig, codegen


_mulhilo: Any = _mulhilo_intrinsic  # called in kernels: typed by numba, not by mypy


@njit(cache=True, nogil=True, inline="always")
def _philox(c0, c1, c2, c3, k0, k1):  # pragma: no cover - compiled
    for _ in range(10):
        hi0, lo0 = _mulhilo(c0, _M0)
        hi1, lo1 = _mulhilo(c2, _M1)
        c0, c1, c2, c3 = hi1 ^ c1 ^ k0, lo1, hi0 ^ c3 ^ k1, lo0
        k0 = k0 + _W0
        k1 = k1 + _W1
    return c0, c1, c2, c3


@njit(cache=True, nogil=True)
def _slow(u, k0, k1, m, kt, wt, ft, r):  # pragma: no cover - compiled
    """The normal of a rejected candidate ``u`` (index ``m``): wedge and tail attempts."""
    layer = np.intp(u & uint64(255))
    negative = (u >> uint64(8)) & uint64(1)
    x = np.float64(u >> uint64(12)) * wt[layer]
    attempt = uint64(0)
    while True:
        v0, v1, _, v3 = _philox(m, attempt, uint64(1), uint64(0), k0, k1)
        attempt += uint64(1)
        u0 = np.float64(v0 >> uint64(11)) * _U53
        if layer == 0:
            u1 = np.float64(v1 >> uint64(11)) * _U53
            xi = -np.log1p(-u0) / r
            y = -np.log1p(-u1)
            if y + y > xi * xi:
                x = r + xi
                break
            continue
        fw = ft[layer] + u0 * (ft[layer - 1] - ft[layer])
        if fw < np.exp(-0.5 * x * x):
            break
        layer = np.intp(v3 & uint64(255))
        negative = (v3 >> uint64(8)) & uint64(1)
        a = v3 >> uint64(12)
        x = np.float64(a) * wt[layer]
        if a < kt[layer]:
            break
    return -x if negative else x


@njit(cache=True, nogil=True)
def _fill(state, keys, m0, out, p0, p1, kt, wt, ft, r):  # pragma: no cover - compiled
    b, rank = out.shape[0], out.shape[1]
    one, three, eleven = uint64(1), uint64(3), uint64(11)
    for p in range(p0, p1):
        k0, k1 = keys[p, 0], keys[p, 1]
        sa, sb, sc, sw = state[p, 0], state[p, 1], state[p, 2], state[p, 3]
        m = uint64(m0)
        for s in range(b):
            for j in range(rank):
                # SFC64, as numpy.random.SFC64.random_raw
                u = sa + sb + sw
                sw += one
                sa = sb ^ (sb >> eleven)
                sb = sc + (sc << three)
                sc = ((sc << uint64(24)) | (sc >> uint64(40))) + u
                layer = np.intp(u & uint64(255))
                a = u >> uint64(12)
                if a < kt[layer]:
                    # a < 2^52: the signed conversion is exact; the sign as a factor, no branch
                    sign = np.float64(np.int64((u >> uint64(8)) & one))
                    x = np.float64(np.int64(a)) * wt[layer] * (1.0 - 2.0 * sign)
                else:
                    x = _slow(u, k0, k1, m, kt, wt, ft, r)
                out[s, j, p] = x
                m += one
        state[p, 0], state[p, 1], state[p, 2], state[p, 3] = sa, sb, sc, sw


def fill_normals(
    state: np.ndarray, keys: np.ndarray, m0: int, out: np.ndarray, p0: int, p1: int
) -> None:
    """``out[s, j, p] = N(seed_p, m0 + s rank + j)`` for paths ``p0 <= p < p1``.

    Parameters
    ----------
    state : numpy.ndarray
        uint64 (paths, 4): each path's SFC64 state at normal ``m0``, advanced in place.
    keys : numpy.ndarray
        uint64 (paths, 2), the paths' Philox keys of the slow path.
    m0 : int
        Index of the first normal (the same for every path).
    out : numpy.ndarray
        float64 (b, rank, paths), written for the paths of the range.
    p0, p1 : int
        The range of paths.
    """
    z = ziggurat_tables()
    _fill(state, keys, m0, out, p0, p1, z.k, z.w, z.f, z.r)
