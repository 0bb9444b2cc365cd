"""The one-BLAS-thread block: one thread inside, the previous count restored after."""

import threading

import numpy as np
import pytest

from eidmrc_toolbox._blas import _thread_setters, single_blas_thread

pytestmark = pytest.mark.skipif(
    not _thread_setters(), reason="no OpenBLAS with openblas_set_num_threads_local loaded"
)


def counts() -> list[int]:
    """The thread count of each OpenBLAS (the setter returns the previous one: set it back)."""
    out = [setter(1) for setter in _thread_setters()]
    for setter, count in zip(_thread_setters(), out, strict=True):
        setter(count)
    return out


@pytest.fixture
def two_threads():
    """Every OpenBLAS at two threads during the test (else 1 inside proves nothing)."""
    original = [setter(2) for setter in _thread_setters()]
    yield [2] * len(original)
    for setter, count in zip(_thread_setters(), original, strict=True):
        setter(count)


def test_one_thread_inside_nested_blocks_and_restored_after(two_threads):
    ones = [1] * len(two_threads)
    with single_blas_thread():
        assert counts() == ones
        with single_blas_thread():
            assert counts() == ones
        assert counts() == ones  # the inner exit does not restore
    assert counts() == two_threads


def test_restored_after_an_exception(two_threads):
    with pytest.raises(ZeroDivisionError), single_blas_thread():
        _ = 1 / 0
    assert counts() == two_threads


def test_overlapping_blocks_of_several_threads_restore_once(two_threads):
    """Threads entering and leaving in interleaved order: the count of the first entry comes
    back only when the last one leaves."""
    inside, leave = threading.Barrier(4), threading.Event()
    seen = []

    def work():
        with single_blas_thread():
            inside.wait()
            leave.wait()
            seen.append(counts())

    workers = [threading.Thread(target=work) for _ in range(3)]
    for w in workers:
        w.start()
    inside.wait()  # all three are inside
    leave.set()
    for w in workers:
        w.join()
    assert all(c == [1] * len(two_threads) for c in seen)
    assert counts() == two_threads


def test_results_do_not_depend_on_the_block(rng):
    M = rng.normal(size=(120, 120))
    with single_blas_thread():
        inside = np.sort_complex(np.linalg.eigvals(M))
    np.testing.assert_allclose(inside, np.sort_complex(np.linalg.eigvals(M)), rtol=1e-10)
