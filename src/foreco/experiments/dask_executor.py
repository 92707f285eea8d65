"""Run sweep tasks on a Dask distributed cluster (``foreco sweep --scheduler/--dask-workers``).

:class:`DaskExecutor` has the executor interface of the sweep: ``map(fn, tasks)`` yields
``fn(task)`` for every task, in the order they complete. It either connects to a running
scheduler (``address="tcp://HOST:PORT"``) or starts a local cluster of worker processes
(``n_workers=N``). ``fn`` must be importable on the workers (a module-level function of an
installed package), and so must everything a task holds.

dask is an optional dependency (``pip install 'foreco[dask]'``); it is imported here, inside
the methods, never by ``import foreco``.
"""

from __future__ import annotations

import contextlib
import re
from typing import Any, Callable, Iterable, Iterator

from foreco.errors import ConfigError

__all__ = ["DaskExecutor", "check_scheduler_address"]

_SCHEMES = ("tcp", "tls", "ucx", "ws", "wss", "inproc")
_ADDRESS = re.compile(r"^(tcp|tls|ucx|ws|wss)://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+):(\d{1,5})/?$")


def _require_distributed() -> Any:
    try:
        import distributed
    except ImportError as exc:
        raise ConfigError("the Dask executor needs dask.distributed, which is not installed; "
                          "install it with: pip install 'foreco[dask]'") from exc
    return distributed


def check_scheduler_address(address: str) -> str:
    """Return ``address`` if it names a scheduler as ``SCHEME://HOST:PORT``.

    Raises
    ------
    ConfigError
        If it does not (scheme one of tcp, tls, ucx, ws, wss; or ``inproc://...``).
    """
    if not isinstance(address, str):
        raise ConfigError(f"'address' must be a string like 'tcp://HOST:PORT', got {address!r}")
    text = address.strip()
    if text.startswith("inproc://") and len(text) > len("inproc://"):
        return text
    match = _ADDRESS.match(text)
    if match is None or not 0 < int(match.group(3)) <= 65535:
        raise ConfigError(f"'address' must be a Dask scheduler address like 'tcp://HOST:PORT' "
                          f"(scheme one of {', '.join(_SCHEMES)}), got {address!r}")
    return text


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back until the block ends, then deliver them.

    ``LocalCluster`` interrupted while its workers start leaves a cluster that
    ``distributed`` can no longer close (its exit hook then fails with ``AssertionError:
    Status.init``), so a Ctrl-C or SIGTERM then waits the second or two the start takes.
    Only the Python handlers change (no signal mask), so the worker processes are not
    affected; outside the main thread this does nothing.
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, lambda signum, _frame: caught.append(signum))
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for sig in dict.fromkeys(caught):
            signal.raise_signal(sig)


class DaskExecutor:
    """Map sweep tasks over a Dask distributed cluster.

    Parameters
    ----------
    address : str, optional
        Address of a running scheduler, e.g. ``"tcp://10.0.0.5:8786"``.
    n_workers : int, optional
        Start a local cluster of this many worker processes on 127.0.0.1 instead (no
        dashboard). With neither argument, one worker per CPU core.
    threads_per_worker : int
        Threads of each local worker (default 1: the tasks are CPU bound and hold the GIL).

    Notes
    -----
    The cluster is started (or connected to) on ``__enter__`` or the first ``map``;
    :meth:`close` disconnects and shuts a local cluster down. Use it as a context manager::

        with DaskExecutor(n_workers=4) as executor:
            for row in executor.map(run_one, tasks):
                ...
    """

    def __init__(self, address: str | None = None, n_workers: int | None = None,
                 threads_per_worker: int = 1) -> None:
        if address is not None and n_workers is not None:
            raise ConfigError(f"give either 'address' ({address!r}) or 'n_workers' "
                              f"({n_workers!r}), not both")
        if address is not None:
            address = check_scheduler_address(address)
        if n_workers is not None and (isinstance(n_workers, bool) or not isinstance(n_workers, int)
                                      or n_workers < 1):
            raise ConfigError(f"'n_workers' must be an int >= 1, got {n_workers!r}")
        if (isinstance(threads_per_worker, bool) or not isinstance(threads_per_worker, int)
                or threads_per_worker < 1):
            raise ConfigError(f"'threads_per_worker' must be an int >= 1, got {threads_per_worker!r}")
        _require_distributed()
        self.address = address
        self.n_workers = n_workers
        self.threads_per_worker = threads_per_worker
        self._client: Any = None
        self._cluster: Any = None

    def __repr__(self) -> str:
        where = self.address if self.address is not None else f"local, n_workers={self.n_workers}"
        return f"DaskExecutor({where})"

    @property
    def client(self) -> Any:
        """The ``distributed.Client`` (started on first use)."""
        self.start()
        return self._client

    def start(self) -> "DaskExecutor":
        """Connect to the scheduler, or start the local cluster; a no-op if already started."""
        if self._client is not None:
            return self
        distributed = _require_distributed()
        if self.address is not None:
            try:
                self._client = distributed.Client(self.address, timeout="30s")
            except OSError as exc:
                raise ConfigError(f"cannot connect to the Dask scheduler at {self.address!r}: "
                                  f"{exc}") from exc
            return self
        import os

        import logging

        n_workers = self.n_workers if self.n_workers is not None else (os.cpu_count() or 1)
        # Its worker processes end with this process even on SIGKILL (distributed's own
        # parent-alive pipe, tests/experiments/test_sweep_signals.py); a stop (SIGTERM,
        # Ctrl-C) cancels the tasks and close() shuts the cluster down. Errors only from the
        # cluster's loggers: a stop otherwise logs a warning per cancelled task.
        with _signals_deferred():  # a cluster stopped half-started cannot be closed
            self._cluster = distributed.LocalCluster(
                n_workers=n_workers, threads_per_worker=self.threads_per_worker,
                host="127.0.0.1", processes=True,
                dashboard_address="127.0.0.1:0",  # loopback, any free port
                silence_logs=logging.ERROR)
            try:
                self._client = distributed.Client(self._cluster)
            except BaseException:
                self._cluster.close()
                self._cluster = None
                raise
        return self

    def map(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Any]:
        """Yield ``fn(task)`` for every task, as the results complete (not in task order).

        Each task runs once (``pure=False``: equal tasks are not merged). A task's exception
        is raised here, when its result comes; closing the iterator early cancels the tasks
        still pending.
        """
        distributed = _require_distributed()
        tasks = list(tasks)
        if not tasks:
            return
        client = self.client
        futures = client.map(fn, tasks, pure=False)
        pending = set(futures)
        del futures
        try:
            for future in distributed.as_completed(list(pending)):
                pending.discard(future)
                result = future.result()
                future.release()
                yield result
        finally:
            if pending:
                client.cancel(list(pending))

    def close(self) -> None:
        """Disconnect; shut the local cluster down if this executor started it. Idempotent."""
        client, cluster = self._client, self._cluster
        self._client = self._cluster = None
        try:
            if client is not None:
                client.close()
        finally:
            if cluster is not None:
                cluster.close()

    def __enter__(self) -> "DaskExecutor":
        return self.start()

    def __exit__(self, *exc_info: Any) -> None:
        self.close()
