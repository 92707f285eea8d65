"""Run sweep tasks on local processes: :class:`LocalExecutor` (re-exported by
:mod:`foreco.experiments.sweep`; :class:`foreco.experiments.dask_executor.DaskExecutor` is the
cluster one), with workers that end when the sweep process ends."""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, Callable, Iterable, Iterator, Sequence

from foreco.errors import ConfigError

__all__ = ["LocalExecutor"]


def _die_with_parent(parent_pid: int, direct: bool = True) -> None:
    """Pool initializer: end this worker when the sweep process that started it ends.

    A ``ProcessPoolExecutor`` worker outlives a parent killed by SIGKILL (nothing runs in a
    SIGKILLed process to stop it) and then sits idle, holding its memory, forever. On Linux
    ``prctl(PR_SET_PDEATHSIG, SIGTERM)`` has the kernel send SIGTERM to the worker the moment
    its parent dies, whatever the parent died of. The parent can die between the fork and the
    ``prctl`` call, so the parent pid is checked again afterwards. Where ``prctl`` is not
    available (macOS, Windows, no libc) a daemon thread polls ``os.getppid()`` once a second
    instead (a worker whose parent dies is re-parented, so its ``getppid`` changes).

    ``direct`` says that ``parent_pid`` started this worker itself (start methods fork and
    spawn); under forkserver the parent is the fork server, which ends with the sweep process.

    SIGINT is ignored in the workers: Ctrl-C reaches the whole process group, and the parent
    stops the workers itself (with one message, instead of a traceback from every worker).
    """
    import signal
    import sys

    try:  # a forked worker inherits the parent's handlers (the CLI turns SIGTERM into a stop)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
    except (ValueError, OSError):  # pragma: no cover - not the main thread
        pass
    ppid = os.getppid()
    if direct and ppid != parent_pid:  # the parent died before we got here
        os._exit(1)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            pr_set_pdeathsig = 1
            if libc.prctl(pr_set_pdeathsig, int(signal.SIGTERM), 0, 0, 0) == 0:
                if os.getppid() != ppid:  # died between the check above and prctl
                    os._exit(1)
                return
        except (OSError, AttributeError):  # no libc / no prctl: fall back to polling
            pass
    import threading
    import time

    def watch() -> None:
        while True:
            time.sleep(1.0)
            if os.getppid() != ppid:
                os._exit(1)

    threading.Thread(target=watch, name="foreco-parent-watch", daemon=True).start()


def _stop_pool(pool: ProcessPoolExecutor, futures: Sequence[Any]) -> None:
    """Cancel what has not started and terminate the workers now (do not wait for cells)."""
    for future in futures:
        future.cancel()
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        try:
            process.terminate()
        except (OSError, AttributeError, ValueError):
            pass
    for process in processes:
        try:
            process.join(timeout=5)
            if process.is_alive():
                process.kill()
                process.join(timeout=5)
        except (OSError, AttributeError, ValueError, AssertionError):
            pass


class LocalExecutor:
    """Run tasks on local processes (all cores by default; ``n_workers=1`` runs in-process).

    ``map(fn, tasks)`` yields results as they complete. Any object with the same ``map``
    works as a sweep executor (e.g. ``foreco.experiments.dask_executor.DaskExecutor``).

    The worker processes end with the sweep process: if it is killed (even by SIGKILL) they
    get SIGTERM from the kernel (see :func:`_die_with_parent`), and if ``map`` is left by an
    exception (KeyboardInterrupt, a SIGTERM turned into one, a failing cell) or closed early,
    the pending tasks are cancelled and the workers terminated at once instead of finishing
    the cells they are running.
    """

    def __init__(self, n_workers: int | None = None) -> None:
        self.n_workers = n_workers

    def map(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Any]:
        tasks = list(tasks)
        workers = self.n_workers or os.cpu_count() or 1
        if not isinstance(workers, int) or workers < 1:
            raise ConfigError(f"'n_workers' must be an int >= 1, got {self.n_workers!r}")
        if workers == 1 or len(tasks) <= 1:
            for task in tasks:
                yield fn(task)
            return
        import multiprocessing

        context = multiprocessing.get_context()
        direct = context.get_start_method() in ("fork", "spawn")
        pool = ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=context,
                                   initializer=_die_with_parent,
                                   initargs=(os.getpid(), direct))
        futures: list[Any] = []
        done = False
        try:
            futures = [pool.submit(fn, t) for t in tasks]
            for future in as_completed(futures):
                yield future.result()
            done = True
        finally:
            if done:
                pool.shutdown(wait=True)
            else:
                _stop_pool(pool, futures)
