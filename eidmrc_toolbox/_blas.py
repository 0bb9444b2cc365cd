"""One BLAS thread for the analysis' small dense eigenproblems, without a new dependency.

OpenBLAS threads its level-3 kernels from about 65 x 65 on. Inside the
eigensolvers of :mod:`~eidmrc_toolbox.spectrum` and
:mod:`~eidmrc_toolbox.delay_margin` (matrices of order 100 to a few hundred)
that costs far more than it gains on a machine with few cores and other work:
a complex 122-square ``eigvals`` measured 170 ms with OpenBLAS's default two
threads against 33 ms with one (load 6 on 2 cores; benchmarks/README.md,
section Delay spectrum).

:func:`single_blas_thread` sets the OpenBLAS libraries that NumPy and SciPy
already loaded to one thread for the duration of a block, through OpenBLAS's
own ``openblas_set_num_threads_local`` (OpenBLAS 0.3.27 and later), and
restores the previous count on exit. In the pthreads builds of the wheels that
setting is process-wide despite its name, so while any thread is inside a block
every BLAS call of the process runs on one thread; nested and concurrent blocks
share one save and one restore (a lock and a depth count). With another BLAS
(MKL, Accelerate) or an older OpenBLAS it does nothing.
"""

from __future__ import annotations

import ctypes
import functools
import os
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import ClassVar

__all__ = ["single_blas_thread"]


@functools.cache
def _thread_setters() -> tuple[Callable[[int], int], ...]:
    """``openblas_set_num_threads_local`` of every OpenBLAS already loaded by NumPy or SciPy."""
    import numpy
    import scipy

    folders = []
    for package in (numpy, scipy):
        root = Path(str(package.__file__)).parent
        # wheel layouts: <site-packages>/<name>.libs (Linux, Windows), <name>/.dylibs (macOS)
        folders += [root.parent / f"{root.name}.libs", root / ".dylibs"]
    mode = getattr(os, "RTLD_NOLOAD", 0) | getattr(os, "RTLD_LAZY", 0)  # never load a copy
    setters = []
    for folder in folders:
        for path in sorted(folder.glob("*openblas*")) if folder.is_dir() else ():
            try:
                lib = ctypes.CDLL(str(path), mode=mode)
                setter = lib.openblas_set_num_threads_local
            except (OSError, AttributeError):
                continue
            setter.argtypes, setter.restype = [ctypes.c_int], ctypes.c_int
            setters.append(setter)
    return tuple(setters)


class _Limit:
    """The one save/restore of the thread counts shared by every block (process-wide)."""

    lock: ClassVar[threading.Lock] = threading.Lock()
    depth: ClassVar[int] = 0
    saved: ClassVar[list[int]] = []


@contextmanager
def single_blas_thread() -> Iterator[None]:
    """Run the block with one OpenBLAS thread (see the module notes).

    Yields
    ------
    None

    Examples
    --------
    >>> import numpy as np
    >>> with single_blas_thread():
    ...     ev = np.linalg.eigvals(np.diag([1.0, 2.0]))
    >>> sorted(ev.tolist())
    [1.0, 2.0]
    """
    setters = _thread_setters()
    with _Limit.lock:
        if _Limit.depth == 0:
            _Limit.saved = [setter(1) for setter in setters]
        _Limit.depth += 1
    try:
        yield
    finally:
        with _Limit.lock:
            _Limit.depth -= 1
            if _Limit.depth == 0:
                for setter, count in zip(setters, _Limit.saved, strict=True):
                    setter(count)
