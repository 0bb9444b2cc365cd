"""PathSeeds against NumPy's SeedSequence itself."""

import numpy as np
import pytest

from eidmrc_toolbox.errors import InputError
from eidmrc_toolbox.seeding import PathSeeds, path_words


@pytest.mark.parametrize(
    "entropy, spawn_key, pool_size",
    [
        (0, (), 4),
        (1, (), 4),
        (2**32 - 1, (), 4),
        (2**100 + 7, (3,), 4),  # a multi-word entropy
        (123456789, (2**40, 5), 8),  # a multi-word spawn key and a bigger pool
        ([1, 2, 3, 4, 5, 6], (), 4),  # more entropy words than the pool
        (2**127 - 1, (1, 2, 3), 5),
    ],
)
def test_words_are_seed_sequence_states(entropy, spawn_key, pool_size):
    ps = PathSeeds(entropy, spawn_key, 10, 410, pool_size)
    ref = np.array(
        [
            np.random.SeedSequence(
                entropy, spawn_key=(*spawn_key, i), pool_size=pool_size
            ).generate_state(5, np.uint64)
            for i in range(10, 410)
        ]
    )
    assert np.array_equal(ps.words(5), ref)
    assert np.array_equal(path_words(list(ps), 5), ref)  # the objects it stands for


def test_indices_past_one_word_and_empty_ranges():
    ps = PathSeeds(9, (), 2**32 - 2, 2**32 + 2)
    ref = np.array([s.generate_state(3, np.uint64) for s in ps])
    assert np.array_equal(ps.words(3), ref)
    assert ps.words(3).shape == (4, 3)
    assert PathSeeds(9, (), 5, 5).words(2).shape == (0, 2)
    assert len(ps) == 4 and ps[1].spawn_key == (2**32 - 1,)
    with pytest.raises(IndexError):
        ps[4]


def test_array_and_nested_entropy_and_bad_ranges():
    arr = np.array([1, 2, 3], dtype=np.uint32)
    ps = PathSeeds(arr, (), 0, 3)
    ref = [
        np.random.SeedSequence(arr, spawn_key=(i,)).generate_state(2, np.uint64) for i in range(3)
    ]
    assert np.array_equal(ps.words(2), ref)
    nested = PathSeeds([[1, 2], [3]], (), 0, 2)  # NumPy's own objects hash what they accept
    ref = [
        np.random.SeedSequence([[1, 2], [3]], spawn_key=(i,)).generate_state(2, np.uint64)
        for i in range(2)
    ]
    assert np.array_equal(nested.words(2), ref)
    for kwargs, name in (
        (dict(entropy=None), "entropy"),
        (dict(pool_size=3), "pool_size"),
        (dict(start=5, stop=4), "stop"),
    ):
        args = dict(entropy=1, spawn_key=(), start=0, stop=3) | kwargs
        with pytest.raises(InputError, match=name):
            PathSeeds(**args)
