"""The agent as a real process: fuzz flood, SIGKILL survival, SIGTERM, start-up errors."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from foreco.cli import main
from foreco.runtime.clock import monotonic_ns
from foreco.runtime.controller import Controller
from foreco.runtime.protocol import Command, Decoder, encode
from foreco.runtime.telemetry import read_tick_log
from tests.runtime.live_helpers import (KEY, commands, key_file, model_file,  # noqa: F401
                                        read_json, start_agent_process, status_total)

FUZZ_COUNT = 100_000


def _garbage(count: int, q: np.ndarray, rng: np.random.Generator) -> list[bytes]:
    """Truncated, oversized, bit-flipped and random datagrams (a fifth of each)."""
    now = time.time_ns()
    valid = [encode(Command(seq=s, sent_ns=now + s, joints=q[s % len(q)], gripper=0.0), key=KEY)
             for s in range(200)]
    out = []
    for i in range(count):
        kind, base = i % 5, valid[i % len(valid)]
        if kind == 0:
            out.append(base[: int(rng.integers(0, len(base)))])
        elif kind == 1:
            out.append(base + rng.bytes(int(rng.integers(1, 7000))))
        elif kind == 2:
            flipped = bytearray(base)
            bit = int(rng.integers(len(base) * 8))
            flipped[bit // 8] ^= 1 << (bit % 8)
            out.append(bytes(flipped))
        elif kind == 3:
            out.append(rng.bytes(int(rng.integers(0, 300))))
        else:
            out.append(base[:24] + rng.bytes(len(base) - 24))
    return out


def test_fuzz_flood_against_running_agent(tmp_path, key_file):
    q = commands(60)
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    robot.bind(("127.0.0.1", 0))
    robot.settimeout(0.1)
    summary_file = tmp_path / "summary.json"
    proc, address = start_agent_process(
        "--key-file", str(key_file), "--robot", "%s:%d" % robot.getsockname(),
        "--summary-file", str(summary_file), "--idle-timeout", "0.5", "--exit-on-idle",
        "--deadline-s", "0.2")
    received = []
    done = threading.Event()

    def listen():
        while not done.is_set():
            try:
                received.append(robot.recv(65536))
            except (TimeoutError, OSError):
                continue

    garbage = _garbage(FUZZ_COUNT, q, np.random.default_rng(0))
    fuzzer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def flood():
        for datagram in garbage:
            try:
                fuzzer.sendto(datagram, address)
            except OSError:  # ENOBUFS under load: the datagram is simply not sent
                pass

    listener = threading.Thread(target=listen)
    listener.start()
    flooder = threading.Thread(target=flood)
    flooder.start()
    Controller(q, address, key=KEY).run(start_delay_s=0.05)
    flooder.join()
    assert proc.wait(timeout=60) == 0, proc.stderr.read()
    done.set()
    listener.join()
    summary = read_json(summary_file)
    assert summary["rejections"].get("internal_error", 0) == 0
    assert summary["received"] == summary["accepted"] + summary["rejected"]
    assert summary["rejected"] >= FUZZ_COUNT // 10  # most of the flood reached the agent
    assert summary["accepted"] <= len(q)  # nothing but the controller's commands got through
    assert summary["ticks"] == status_total(summary)
    # the robot gets one command per tick, each one a real command (Hold repeats real ones)
    assert len(received) <= summary["ticks"]
    decoder = Decoder(6)
    for datagram in received:
        command = decoder.decode(datagram)
        assert command is not None
        assert np.any(np.all(q == command.joints, axis=1))


def test_sigkill_loses_at_most_the_last_second(tmp_path):
    q = commands(200)
    log_file = tmp_path / "ticks.csv"
    proc, address = start_agent_process("--log-file", str(log_file), "--deadline-s", "0.02")
    t0 = monotonic_ns() + 100_000_000
    sender = threading.Thread(target=Controller(q, address).run, kwargs={"t0_ns": t0})
    sender.start()
    time.sleep(2.6)
    killed_at = monotonic_ns()
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    sender.join()
    # slot i ticks at t0 + i * period + deadline
    expected = (killed_at - t0 - 20_000_000) // 20_000_000 + 1
    log = read_tick_log(log_file)
    rows = len(log["slot"])
    assert log["slot"].tolist() == list(range(rows))  # no gap, no torn row
    assert expected - 50 <= rows <= expected + 1


def test_sigterm_exits_cleanly_with_summary(tmp_path):
    q = commands(60)
    summary_file = tmp_path / "summary.json"
    proc, address = start_agent_process("--summary-file", str(summary_file),
                                        "--log-file", str(tmp_path / "ticks.csv"))
    Controller(q, address).run(start_delay_s=0.05)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=10) == 0
    summary = read_json(summary_file)
    assert summary["ticks"] >= 1 and summary["ticks"] == status_total(summary)
    assert summary["events"][-1]["event"] in ("stopped", "idle")
    assert "foreco_version" in summary


@pytest.mark.parametrize("args, words", [
    (["--model-file", "MISSING.npz"], "model_file"),
    (["--model-file", "CORRUPT"], "model_file"),
    (["--key-file", "SHORT"], "key file"),
    (["--policy", '{"fad": true}'], "unknown 'policy' switches"),
    (["--policy", '{"fade": {"factor": 2}}'], "fade.factor"),
])
def test_startup_errors_are_readable(tmp_path, capsys, args, words):
    (tmp_path / "CORRUPT").write_bytes(b"not a model")
    (tmp_path / "SHORT").write_bytes(b"abc")
    args = [str(tmp_path / a) if a in ("MISSING.npz", "CORRUPT", "SHORT") else a for a in args]
    assert main(["agent", "--listen", "127.0.0.1:0", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("foreco: error:") and words in err


def test_startup_error_exit_code_of_a_real_process(tmp_path):
    result = subprocess.run([sys.executable, "-c", "import sys; from foreco.cli import main; "
                             "sys.exit(main())", "agent", "--model-file", str(tmp_path / "x.npz")],
                            capture_output=True, text=True, timeout=60,
                            env={**os.environ})
    assert result.returncode == 2
    assert "model_file" in result.stderr and "Traceback" not in result.stderr
