"""The seeds of a range of paths, hashed for all paths at once.

Path ``i`` of a run seeded with ``entropy`` (and a run's own ``spawn_key``)
draws from ``numpy.random.SeedSequence(entropy, spawn_key=(*spawn_key, i))``.
Building one :class:`~numpy.random.SeedSequence` object per path and asking
it for its state costs about 25 us, which is a sixth of a 1000-path, 5000-step
ensemble. :class:`PathSeeds` gives the same state words for a whole range of
paths with a few vectorised passes: the paths' entropy differs only in the
last word, so the hash of everything before it is computed once.

The hash is NumPy's ``SeedSequence`` (Melissa O'Neill's ``seed_seq_fe``
mixing of 32-bit words); ``tests/test_seeding.py`` checks the words against
``SeedSequence.generate_state`` itself. Paths whose index needs more than one
32-bit word (``i >= 2^32``) fall back to NumPy's objects.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from .errors import InputError

__all__ = ["PathSeeds", "path_words", "seed_words"]

_U32 = np.uint32
_MASK = 0xFFFFFFFF
_INIT_A, _MULT_A = 0x43B0D7E5, 0x931E8875
_INIT_B, _MULT_B = 0x8B51F9DD, 0x58F38DED
_MIX_L, _MIX_R = 0xCA01F9DD, 0x4973F715
_SHIFT = 16


def _flat_ints(value) -> bool:
    """An int or a flat sequence of ints (the entropy this module hashes itself)."""
    if isinstance(value, int | np.integer):
        return True
    return isinstance(value, Sequence | np.ndarray) and all(
        isinstance(v, int | np.integer) for v in value
    )


def _words32(value: int | Sequence[int]) -> list[int]:
    """An entropy value as 32-bit words, least significant first (NumPy's convention)."""
    values = [value] if isinstance(value, int | np.integer) else list(value)
    words: list[int] = []
    for v in values:
        v = int(v)
        if v < 0:
            raise ValueError("entropy and spawn keys must be non-negative")
        part = [v & _MASK]
        v >>= 32
        while v:
            part.append(v & _MASK)
            v >>= 32
        words.extend(part)
    return words


class _Hash:
    """The running multiplier of ``hashmix``, shared by scalars and arrays."""

    def __init__(self) -> None:
        self.const = _INIT_A

    def __call__(self, value):
        value = value ^ self.const
        self.const = (self.const * _MULT_A) & _MASK
        value = (value * self.const) & _MASK
        return value ^ (value >> _SHIFT)


def _mix(x, y):
    result = (_MIX_L * x - _MIX_R * y) & _MASK
    return result ^ (result >> _SHIFT)


def _pool(words: list[int], last: np.ndarray | None, pool_size: int) -> np.ndarray:
    """The entropy pool of ``words`` (+ one varying last word per path): (paths, pool_size)."""
    h = _Hash()
    mixer: list = [h(words[i] if i < len(words) else 0) for i in range(pool_size)]
    for src in range(pool_size):
        for dst in range(pool_size):
            if src != dst:
                mixer[dst] = _mix(mixer[dst], h(mixer[src]))
    for src in range(pool_size, len(words)):
        for dst in range(pool_size):
            mixer[dst] = _mix(mixer[dst], h(words[src]))
    if last is None:
        return np.array([mixer], dtype=np.uint64)
    out = np.empty((last.size, pool_size), dtype=np.uint64)
    lw = last.astype(np.uint64)
    for dst in range(pool_size):
        m = h(lw)  # one hashmix per destination, in NumPy's order
        out[:, dst] = _mix(np.uint64(mixer[dst]), m)
    return out


def _generate(pool: np.ndarray, n_words: int) -> np.ndarray:
    """``generate_state(n_words, uint64)`` from pools (paths, pool_size) -> (paths, n_words)."""
    n32 = 2 * n_words
    const = _INIT_B
    state = np.empty((pool.shape[0], n32), dtype=np.uint64)
    for i in range(n32):
        v = pool[:, i % pool.shape[1]] ^ np.uint64(const)
        const = (const * _MULT_B) & _MASK
        v = (v * np.uint64(const)) & np.uint64(_MASK)
        state[:, i] = v ^ (v >> np.uint64(_SHIFT))
    return state[:, 0::2] | (state[:, 1::2] << np.uint64(32))


def seed_words(seed: np.random.SeedSequence, n_words: int) -> np.ndarray:
    """``seed.generate_state(n_words, numpy.uint64)``.

    Parameters
    ----------
    seed : numpy.random.SeedSequence
        The seed.
    n_words : int
        Number of 64-bit words.

    Returns
    -------
    numpy.ndarray
        uint64 (n_words,).
    """
    return np.asarray(seed.generate_state(n_words, np.uint64))


@dataclass(frozen=True)
class PathSeeds:
    """The seeds of paths ``start .. stop-1``: ``SeedSequence(entropy, spawn_key=(*spawn_key, i))``.

    Parameters
    ----------
    entropy : int or sequence of int
        The run's entropy.
    spawn_key : tuple of int
        The run's own spawn key (the path index is appended).
    start, stop : int
        The range of path indices.
    pool_size : int
        The seed sequences' pool size (NumPy's default and minimum is 4).

    Raises
    ------
    InputError
        No entropy, a pool below 4 words, or not ``0 <= start <= stop``.
    """

    entropy: int | Sequence[int]
    spawn_key: tuple
    start: int
    stop: int
    pool_size: int = 4

    def __post_init__(self) -> None:
        if self.entropy is None:
            raise InputError("entropy must be given (a run's seed entropy)", argument="entropy")
        if self.pool_size < 4:  # NumPy's minimum
            raise InputError(
                f"pool_size must be at least 4; got {self.pool_size}", argument="pool_size"
            )
        if not 0 <= self.start <= self.stop:
            raise InputError(
                f"need 0 <= start <= stop; got start={self.start}, stop={self.stop}",
                argument="stop",
            )

    def __len__(self) -> int:
        return self.stop - self.start

    def __getitem__(self, k: int) -> np.random.SeedSequence:
        if not 0 <= k < len(self):
            raise IndexError(k)
        return np.random.SeedSequence(
            self.entropy, spawn_key=(*self.spawn_key, self.start + k), pool_size=self.pool_size
        )

    def __iter__(self) -> Iterator[np.random.SeedSequence]:
        return (self[k] for k in range(len(self)))

    def words(self, n_words: int) -> np.ndarray:
        """Every path's ``generate_state(n_words, uint64)``.

        Parameters
        ----------
        n_words : int
            Number of 64-bit words per path.

        Returns
        -------
        numpy.ndarray
            uint64 (paths, n_words).
        """
        if self.stop <= self.start:
            return np.empty((0, n_words), dtype=np.uint64)
        if self.stop > 2**32 or not _flat_ints(self.entropy):  # NumPy's own objects
            return np.array([seed_words(s, n_words) for s in self]).reshape(len(self), n_words)
        run = _words32(self.entropy)
        if len(run) < self.pool_size:  # NumPy pads the run entropy when there is a spawn key
            run = run + [0] * (self.pool_size - len(run))
        prefix = run + _words32(self.spawn_key)
        index = np.arange(self.start, self.stop, dtype=np.uint64)
        return _generate(_pool(prefix, index, self.pool_size), n_words)


def path_words(seeds: Sequence[np.random.SeedSequence] | PathSeeds, n_words: int) -> np.ndarray:
    """Each seed's ``generate_state(n_words, uint64)``; a PathSeeds range at once.

    Parameters
    ----------
    seeds : sequence of numpy.random.SeedSequence, or PathSeeds
        One seed per path.
    n_words : int
        Number of 64-bit words per path.

    Returns
    -------
    numpy.ndarray
        uint64 (paths, n_words).
    """
    if isinstance(seeds, PathSeeds):
        return seeds.words(n_words)
    out = np.empty((len(seeds), n_words), dtype=np.uint64)
    for row, seed in zip(out, seeds, strict=True):
        row[:] = seed_words(seed, n_words)
    return out
