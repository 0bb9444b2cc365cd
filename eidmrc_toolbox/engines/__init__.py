"""Block engines: how a block of steps of a linear delay SDE is advanced.

:func:`~eidmrc_toolbox.integrators.integrate_blocks` prepares, for a block of
``b`` steps, everything that does not depend on the current state (step
matrices with the held inputs, delayed outputs, normals) and hands the
recurrence itself to an engine. Every engine computes the same recurrence::

    Z[s+1, :N] = W[s] @ Z[s]        for s = 0 .. b-1,

where ``Z[s]`` (K, paths) is step ``s``'s slot ``[z; z_w η_1; ..; z_w η_r; 1;
delayed values]``: the engine writes the noise products
``Z[s, N:N+nw] = (z[s, cols] η[s, j])_j`` (``nw = rank * width(cols)``,
block ``j`` of ``width(cols)`` rows multiplies normal ``j``) before the
product. Engines differ only in how they evaluate it, so their results agree
to rounding (see each engine's module for its bound).

Engines
-------
``"loop"``
    :mod:`~eidmrc_toolbox.engines.loop`: one BLAS ``dgemm`` per step over all
    paths (NumPy/SciPy only), always available. Best for many paths.
``"scan"``
    :mod:`~eidmrc_toolbox.engines.scan`: the block's affine recurrence as a
    two-level blocked scan, a few Python iterations per block and path
    (NumPy/SciPy only). Best for few paths without numba; it needs the
    columns of ``Φ`` and ``Ψ`` equal in every step.
``"numba"``
    :mod:`~eidmrc_toolbox.engines.compiled`: the whole block as one compiled
    kernel (needs the ``fast`` extra, ``pip install eidmrc_toolbox[fast]``):
    about 7x faster than the loop for one path; chunks of more than
    :data:`~eidmrc_toolbox.engines.compiled.KERNEL_MAX_PATHS` paths use the
    loop's ``dgemm``, faster there.
``"auto"``
    The fastest engine available for the run (:func:`select_engine`): the
    compiled one when numba imports; else scan for chunks of up to
    :data:`~eidmrc_toolbox.engines.scan.MAX_PATHS` paths, the loop for wider ones.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..errors import InputError

__all__ = ["ENGINES", "BlockAdvance", "check_engine", "select_engine"]

#: ``advance(Z, W, eta, b, N, cols, rank)``; ``eta`` is ``None`` without noise.
BlockAdvance = Callable[[np.ndarray, np.ndarray, "np.ndarray | None", int, int, slice, int], None]

ENGINES = ("auto", "loop", "scan", "numba")


def _compiled_engine() -> BlockAdvance | None:
    """The numba kernel, or ``None`` when numba is not installed (imported lazily)."""
    try:
        from .compiled import advance_block
    except ImportError:
        return None
    return advance_block


def check_engine(engine: str) -> str:
    """Validate an engine name.

    Parameters
    ----------
    engine : str
        One of :data:`ENGINES`.

    Returns
    -------
    str
        ``engine``.

    Raises
    ------
    InputError
        ``engine`` is not a known engine name.
    """
    if engine not in ENGINES:
        raise InputError(f"engine must be one of {ENGINES}; got {engine!r}", argument="engine")
    return engine


def select_engine(engine: str, n_paths: int) -> BlockAdvance:
    """The block-advance function of ``engine`` for a chunk of ``n_paths`` paths.

    Parameters
    ----------
    engine : str
        One of :data:`ENGINES`; ``"auto"`` picks the fastest available.
    n_paths : int
        Paths integrated together.

    Returns
    -------
    callable
        ``advance(Z, W, eta, b, N, cols, rank)`` (see the module docstring).

    Raises
    ------
    InputError
        Unknown engine, or ``"numba"`` without numba installed.
    """
    check_engine(engine)
    if engine in ("auto", "numba"):
        compiled = _compiled_engine()
        if compiled is not None:
            return compiled
        if engine == "numba":
            raise InputError(
                "engine='numba' needs numba: install the fast extra "
                "(pip install 'eidmrc_toolbox[fast]') or use engine='auto', 'scan' or 'loop'",
                argument="engine",
            )
    if engine in ("auto", "scan"):
        from . import scan

        if engine == "scan" or n_paths <= scan.MAX_PATHS:
            return scan.advance_block
    from .loop import advance_block

    return advance_block
