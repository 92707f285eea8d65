"""`foreco sweep` workers end with their parent: SIGKILL, SIGTERM and Ctrl-C (issue 14).

Each test starts ``foreco sweep`` in its own session (process group), waits for its worker
processes, signals the parent only and asserts that no worker survives it. Processes are
found through /proc (Linux only; psutil is not needed). Any survivor is killed at the end.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(),
                                reason="needs /proc (Linux)")

SPEC = """\
robots = [5]
t_if_s = [0.001, 0.002, 0.005, 0.01, 0.02, 0.05]
p_if = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
repetitions = 3
n_commands = 3000
"""
MESSAGE = "finished cells are kept, rerun to resume"


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, ppid) of ``pid``, or None if it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            text = f.read()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()
    return fields[0], int(fields[1])


def _children(pid: int) -> set[int]:
    found = set()
    for name in os.listdir("/proc"):
        if name.isdigit():
            stat = _stat(int(name))
            if stat is not None and stat[1] == pid:
                found.add(int(name))
    return found


def _descendants(pid: int) -> set[int]:
    found, todo = set(), [pid]
    while todo:
        for child in _children(todo.pop()):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found


def _alive(pid: int) -> bool:
    stat = _stat(pid)
    return stat is not None and stat[0] not in ("Z", "X")  # a zombie has ended


def _start(tmp_path: Path, *executor_args: str) -> tuple[subprocess.Popen, Path]:
    config = tmp_path / "spec.toml"
    config.write_text(SPEC)
    log = tmp_path / "stderr.txt"
    with open(tmp_path / "stdout.txt", "wb") as out, open(log, "wb") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "foreco.cli", "sweep", "--config", str(config),
             "--output-dir", str(tmp_path / "out"), "--no-progress", *executor_args],
            stdout=out, stderr=err, stdin=subprocess.DEVNULL, start_new_session=True)
    return proc, log


def _wait_for_workers(proc: subprocess.Popen, n: int, timeout: float = 60.0) -> set[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, "the sweep ended before its workers started"
        if len(_children(proc.pid)) >= n:
            time.sleep(1.0)  # let them all start and pick up cells
            return _descendants(proc.pid)
        time.sleep(0.1)
    raise AssertionError(f"no {n} worker processes after {timeout:g} s")


def _assert_workers_end(workers: set[int], within: float = 10.0) -> float:
    start = time.monotonic()
    while time.monotonic() - start < within:
        if not any(_alive(pid) for pid in workers):
            return time.monotonic() - start
        time.sleep(0.05)
    survivors = sorted(pid for pid in workers if _alive(pid))
    raise AssertionError(f"workers {survivors} outlived the sweep by {within:g} s")


def _cleanup(proc: subprocess.Popen, workers: set[int]) -> None:
    for pid in workers:
        if _alive(pid):
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # the session this test started
    except OSError:
        pass
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        pass


def _run_and_signal(tmp_path: Path, sig: int, executor_args: tuple[str, ...],
                    n_children: int) -> tuple[int, str]:
    proc, log = _start(tmp_path, *executor_args)
    workers: set[int] = set()
    try:
        workers = _wait_for_workers(proc, n_children)
        assert workers
        os.kill(proc.pid, sig)  # the parent only, not its process group
        code = proc.wait(timeout=30)
        _assert_workers_end(workers)
        return code, log.read_text()
    finally:
        _cleanup(proc, workers)


LOCAL = ("--workers", "2")


def test_sigkill_of_the_parent_ends_the_local_workers(tmp_path):
    code, _ = _run_and_signal(tmp_path, signal.SIGKILL, LOCAL, 2)
    assert code == -signal.SIGKILL


@pytest.mark.parametrize("sig, name, expected", [(signal.SIGTERM, "SIGTERM", 143),
                                                 (signal.SIGINT, "SIGINT", 130)])
def test_sigterm_and_ctrl_c_stop_the_local_sweep_cleanly(tmp_path, sig, name, expected):
    code, stderr = _run_and_signal(tmp_path, sig, LOCAL, 2)
    assert code == expected
    assert "Traceback" not in stderr
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert lines == [f"foreco sweep: stopped by {name}; {MESSAGE}"]


def _require_dask() -> None:
    pytest.importorskip("dask")
    pytest.importorskip("dask.distributed")


def test_sigkill_of_the_parent_ends_the_dask_workers(tmp_path):
    _require_dask()
    code, _ = _run_and_signal(tmp_path, signal.SIGKILL, ("--dask-workers", "2"), 2)
    assert code == -signal.SIGKILL


def test_sigterm_closes_the_local_dask_cluster(tmp_path):
    _require_dask()
    code, stderr = _run_and_signal(tmp_path, signal.SIGTERM, ("--dask-workers", "2"), 2)
    assert code == 143
    assert "Traceback" not in stderr
    assert f"foreco sweep: stopped by SIGTERM; {MESSAGE}" in stderr
