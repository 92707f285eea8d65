"""``foreco robot -o FILE`` writes the joint states as it goes (issue 14): a SIGKILL loses at
most the last second, SIGTERM and an exception end with the complete record, atomically."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from foreco.runtime.protocol import Command, encode
from foreco.runtime.robot import RobotEmulator, save_joint_states

PERIOD_S = 0.02        # the ServoConfig default


def _start_robot(output: Path) -> tuple[subprocess.Popen, tuple[str, int]]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "foreco.cli", "robot", "--listen",
                             "127.0.0.1:0", "--idle-timeout", "60", "-o", str(output)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    line = proc.stdout.readline()
    assert "listening on" in line, (line, proc.stderr.read() if proc.poll() is not None else "")
    host, port = line.split("listening on", 1)[1].strip().rsplit(":", 1)
    return proc, (host, int(port))


def _feed(address: tuple[str, int], seconds: float) -> float:
    """Send one command per period for ``seconds``; returns when the first was sent."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    first = time.monotonic()
    try:
        for seq in range(int(seconds / PERIOD_S)):
            q = np.full(6, 0.001 * seq)
            sock.sendto(encode(Command(seq, time.time_ns(), q, 0.0)), address)
            time.sleep(max(0.0, first + (seq + 1) * PERIOD_S - time.monotonic()))
    finally:
        sock.close()
    return first


def _csv_rows(path: Path) -> np.ndarray:
    lines = path.read_text().splitlines()
    assert lines[0].startswith("t_s,seq,q0")
    return np.array([[float(x) for x in line.split(",")] for line in lines[1:]]).reshape(-1, 14)


@pytest.mark.parametrize("how", ["SIGKILL", "SIGTERM"])
def test_a_killed_robot_keeps_its_recording_up_to_about_the_kill(tmp_path, how):
    output = tmp_path / "joints.csv"
    proc, address = _start_robot(output)
    try:
        _feed(address, 3.0)
        time.sleep(0.2)
        proc.send_signal(getattr(signal, how))
        proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert output.exists()
    rows = _csv_rows(output)
    expected = 3.0 / PERIOD_S                   # ~150 periods ran before the kill
    if how == "SIGKILL":                        # at most about the last second lost
        assert expected - 1.6 / PERIOD_S <= len(rows) <= expected + 0.5 / PERIOD_S, len(rows)
    else:                                       # a clean end: every period, and exit 0
        assert proc.returncode == 0, proc.stderr.read()
        assert expected - 0.4 / PERIOD_S <= len(rows) <= expected + 0.5 / PERIOD_S, len(rows)
    np.testing.assert_allclose(np.diff(rows[:, 0]), PERIOD_S, atol=1e-6)   # whole rows, in order
    assert rows[:, 1].max() >= 0                                           # commands applied


def test_sigterm_ends_an_npz_recording_complete(tmp_path):
    output = tmp_path / "joints.npz"
    proc, address = _start_robot(output)
    try:
        _feed(address, 1.5)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0, proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    with np.load(output) as record:
        assert record["received"] == len(record["arrivals"]) == int(1.5 / PERIOD_S)
        assert abs(len(record["t_s"]) - 1.5 / PERIOD_S) <= 0.5 / PERIOD_S
        assert record["q"].shape == (len(record["t_s"]), 6)


def _in_process(output: Path, n: int, flush_s: float = 0.1) -> RobotEmulator:
    robot = RobotEmulator(None, output=output, flush_s=flush_s, idle_timeout_s=5.0)
    for seq in range(n):
        robot.command(seq, np.full(6, 0.01 * seq))
    return robot


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_the_file_grows_while_the_robot_runs(tmp_path, suffix):
    output = tmp_path / f"joints{suffix}"
    robot = _in_process(output, 1)
    seen = []

    def watch():
        time.sleep(0.6)
        if suffix == ".csv":
            seen.append(len(output.read_text().splitlines()) - 1)
        else:
            with np.load(output) as record:
                seen.append(len(record["t_s"]))
        robot.stop()

    watcher = threading.Thread(target=watch)
    watcher.start()
    record = robot.run(duration_s=5.0)
    watcher.join()
    assert 0.3 / PERIOD_S <= seen[0] <= len(record["t_s"])     # written before the end
    if suffix == ".csv":                                       # the end: the atomic record
        save_joint_states(record, tmp_path / "want.csv")
        assert output.read_text() == (tmp_path / "want.csv").read_text()
    else:
        with np.load(output) as back:
            np.testing.assert_array_equal(back["q"], record["q"])
            np.testing.assert_array_equal(back["arrivals"], record["arrivals"])


def test_a_failure_during_the_run_still_writes_every_period(tmp_path, monkeypatch):
    output = tmp_path / "joints.csv"
    robot = _in_process(output, 1, flush_s=5.0)
    steps = []
    original = robot._step

    def failing_step(k):
        original(k)
        steps.append(k)
        if k == 40:
            raise RuntimeError("late failure")

    monkeypatch.setattr(robot, "_step", failing_step)
    with pytest.raises(RuntimeError, match="late failure"):
        robot.run(duration_s=5.0)
    assert len(_csv_rows(output)) == 41 == len(steps)
