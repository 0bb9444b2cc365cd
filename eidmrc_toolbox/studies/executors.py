"""One way to run independent tasks: serially, on any ``Executor``, or on Dask.

``executor=`` everywhere in :mod:`eidmrc_toolbox.studies` accepts

* ``None`` — run the tasks in this process, in order;
* any :class:`concurrent.futures.Executor` (``ProcessPoolExecutor``,
  ``ThreadPoolExecutor``, a Dask ``Client.get_executor()``);
* a ``dask.distributed.Client``;
* a scheduler address string such as ``"tcp://10.0.0.5:8786"`` (a client is
  connected for the run and closed afterwards).

Tasks are ``fn(shared, item)``: ``shared`` is the large, read-only part of the
work (the compiled loop, the design), sent once per worker on Dask (scattered
with ``broadcast=True``) and pickled per task for other executors; ``item`` is
small (a block of path or sample indices). Results come back in item order
whatever the completion order, so a reduction over them is the same, bit for
bit, on every executor. A task that raises does so the same way everywhere,
serial runs included: a toolbox error (:class:`~eidmrc_toolbox.errors.EidMrcError`,
e.g. ``InputError``, ``ConvergenceError``) unchanged, anything else as a
:class:`TaskError` naming the task, the original chained as ``__cause__``.

A lost worker is retried, not fatal: Dask reschedules the tasks of a dead
worker by itself; a broken ``ProcessPoolExecutor`` is replaced by a fresh pool
of the same size and the unfinished tasks resubmitted (``retries`` times).
When the retries are spent, :class:`WorkerLostError` names the tasks that
were lost; with a checkpoint folder the finished ones are already on disk.
"""

from __future__ import annotations

import contextlib
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import CancelledError, Executor, ProcessPoolExecutor
from concurrent.futures import as_completed as futures_completed
from concurrent.futures.process import BrokenProcessPool
from typing import Any, NoReturn

from ..errors import EidMrcError, InputError

__all__ = ["Runner", "TaskError", "WorkerLostError", "open_runner"]


class WorkerLostError(EidMrcError):
    """Workers died and the retries were spent; ``lost`` lists the unfinished tasks.

    Parameters
    ----------
    message : str
        What happened.
    lost : sequence of int
        Indices of the tasks without a result.
    finished : int
        Tasks that did finish.

    Attributes
    ----------
    lost : tuple of int
        Indices of the tasks without a result.
    finished : int
        Tasks that did finish (written to the checkpoint folder, if any).
    """

    def __init__(self, message: str, *, lost: Sequence[int], finished: int):
        super().__init__(message)
        self.lost = tuple(lost)
        self.finished = finished


class TaskError(EidMrcError):
    """A task raised an exception that is not one of the toolbox's own."""


def _is_client(obj) -> bool:
    try:
        from distributed import Client
    except ImportError:  # dask is an optional extra
        return False
    return isinstance(obj, Client)


def _is_killed_worker(exc: BaseException) -> bool:
    try:
        from distributed.scheduler import KilledWorker
    except ImportError:
        return False
    return isinstance(exc, KilledWorker)


def _reraise(exc: BaseException, index: int) -> NoReturn:
    """Toolbox errors pass through; anything else becomes a :class:`TaskError`."""
    if isinstance(exc, EidMrcError):
        raise exc
    raise TaskError(f"task {index} failed: {type(exc).__name__}: {exc}") from exc


class Runner:
    """Runs ``fn(shared, item)`` for every item; see :func:`open_runner`.

    Parameters
    ----------
    executor : None, concurrent.futures.Executor or dask.distributed.Client
    retries : int
        Fresh process pools to try after a ``BrokenProcessPool``.
    """

    def __init__(self, executor=None, *, retries: int = 2):
        self.executor = executor
        self.retries = retries

    @property
    def kind(self) -> str:
        """``"serial"``, ``"dask"`` or ``"executor"``."""
        if self.executor is None:
            return "serial"
        return "dask" if _is_client(self.executor) else "executor"

    @property
    def workers(self) -> int:
        """Number of workers (1 for serial runs; best effort for executors)."""
        if self.executor is None:
            return 1
        if _is_client(self.executor):
            return max(1, len(self.executor.scheduler_info().get("workers", {})))
        return int(getattr(self.executor, "_max_workers", 1) or 1)

    def run(
        self,
        fn: Callable[[Any, Any], Any],
        shared: Any,
        items: Sequence[Any],
        on_result: Callable[[int, Any], None] | None = None,
    ) -> list:
        """Results of ``fn(shared, item)`` in item order.

        Parameters
        ----------
        fn : callable
            A module-level function (picklable for process pools and Dask).
        shared : object
            Large read-only argument shared by every task.
        items : sequence
            One task per item.
        on_result : callable(index, result), optional
            Called in this process as each result arrives (any order), e.g. to
            checkpoint it.

        Returns
        -------
        list
            ``[fn(shared, items[0]), fn(shared, items[1]), ...]``.

        Raises
        ------
        WorkerLostError
            Workers died beyond the retries.
        TaskError
            A task raised a non-toolbox exception (toolbox errors pass unchanged).
        """
        if not items:
            return []
        if self.executor is None:
            out = []
            for i, item in enumerate(items):
                try:
                    result = fn(shared, item)
                except Exception as exc:  # the same error as on every executor
                    _reraise(exc, i)
                if on_result is not None:
                    on_result(i, result)
                out.append(result)
            return out
        if _is_client(self.executor):
            return self._run_dask(fn, shared, items, on_result)
        return self._run_executor(fn, shared, items, on_result)

    def _run_dask(self, fn, shared, items, on_result) -> list:
        from distributed import as_completed

        client = self.executor
        shared_future = client.scatter(shared, broadcast=True, hash=False)
        token = uuid.uuid4().hex
        futures = {
            client.submit(fn, shared_future, item, pure=False, key=f"eidmrc-{token}-{i}"): i
            for i, item in enumerate(items)
        }
        results: dict[int, Any] = {}
        try:
            for future in as_completed(futures):
                i = futures[future]
                try:
                    results[i] = future.result()
                except Exception as exc:
                    if _is_killed_worker(exc):
                        lost = sorted(set(range(len(items))) - set(results))
                        raise WorkerLostError(
                            f"Dask lost workers running {len(lost)} of {len(items)} tasks "
                            f"(tasks {lost}); {len(results)} finished",
                            lost=lost,
                            finished=len(results),
                        ) from exc
                    _reraise(exc, i)
                if on_result is not None:
                    on_result(i, results[i])
                future.release()
        finally:
            for future in futures:
                future.cancel()
            shared_future.release()
        return [results[i] for i in range(len(items))]

    def _run_executor(self, fn, shared, items, on_result) -> list:
        executor: Executor = self.executor
        results: dict[int, Any] = {}
        own_pools: list[Executor] = []
        pending = list(range(len(items)))
        attempts = 0
        try:
            while pending:
                futures = {executor.submit(fn, shared, items[i]): i for i in pending}
                broken = None
                for future in futures_completed(futures):
                    i = futures[future]
                    try:
                        results[i] = future.result()
                    except (BrokenProcessPool, CancelledError) as exc:
                        broken = exc
                        continue
                    except Exception as exc:
                        _reraise(exc, i)
                    if on_result is not None:
                        on_result(i, results[i])
                pending = [i for i in pending if i not in results]
                if not pending:
                    break
                if broken is None or attempts >= self.retries:
                    raise WorkerLostError(
                        f"the process pool broke (a worker died: {broken!r}); "
                        f"{len(pending)} of {len(items)} tasks lost (tasks {pending}) after "
                        f"{attempts} retries; {len(results)} finished",
                        lost=pending,
                        finished=len(results),
                    ) from broken
                attempts += 1
                size = int(getattr(self.executor, "_max_workers", 1) or 1)
                executor = ProcessPoolExecutor(max_workers=size)
                own_pools.append(executor)
        finally:
            for pool in own_pools:
                pool.shutdown(wait=False, cancel_futures=True)
        return [results[i] for i in range(len(items))]


@contextlib.contextmanager
def open_runner(executor=None, *, retries: int = 2) -> Iterator[Runner]:
    """A :class:`Runner` for ``executor``; connects to (and later closes) a scheduler address.

    Parameters
    ----------
    executor : None, concurrent.futures.Executor, dask.distributed.Client or str
        See the module notes. A string is a Dask scheduler address.
    retries : int
        Fresh process pools tried after a ``BrokenProcessPool``.

    Yields
    ------
    Runner

    Raises
    ------
    InputError
        Anything else, or an address when dask is not installed.

    Examples
    --------
    >>> with open_runner(None) as runner:
    ...     runner.run(lambda shared, x: shared * x, 10, [1, 2, 3])
    [10, 20, 30]
    """
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise InputError(f"retries must be a non-negative int; got {retries!r}", argument="retries")
    if executor is None or isinstance(executor, Executor) or _is_client(executor):
        yield Runner(executor, retries=retries)
        return
    if isinstance(executor, str):
        try:
            from distributed import Client
        except ImportError as exc:
            raise InputError(
                "a scheduler address needs dask.distributed: pip install 'eidmrc-toolbox[dask]'",
                argument="executor",
            ) from exc
        try:
            client = Client(executor, timeout=30)
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(
                f"cannot connect to the Dask scheduler at {executor!r}: {exc}", argument="executor"
            ) from exc
        try:
            yield Runner(client, retries=retries)
        finally:
            client.close()
        return
    raise InputError(
        "executor must be None, a concurrent.futures.Executor, a dask.distributed.Client or a "
        f"scheduler address string; got {type(executor).__name__}",
        argument="executor",
    )
