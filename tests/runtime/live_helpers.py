"""Shared helpers of the live-runtime tests: a small VAR model, keys, a threaded pipeline."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from foreco.data import synthetic_operator
from foreco.forecast.var import VAR
from foreco.runtime.agent import Agent
from foreco.runtime.agent_config import AgentConfig
from foreco.runtime.controller import Controller
from foreco.runtime.link import Link, LinkConfig

KEY = bytes(range(100, 132))


@pytest.fixture(scope="session")
def model_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("model") / "var5.npz"
    VAR(lags=5).fit(synthetic_operator("experienced", n_commands=3000, seed=0)).save(path)
    return path


@pytest.fixture(scope="session")
def key_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("key") / "agent.key"
    path.write_text(KEY.hex() + "\n")
    return path


def commands(n: int = 100, seed: int = 1) -> np.ndarray:
    """A moving stretch of the inexperienced operator."""
    q = synthetic_operator("inexperienced", n_commands=n + 600, seed=seed).q
    return np.ascontiguousarray(q[600:600 + n])


class Pipeline:
    """controller -> link -> agent (sink) in threads; the agent exits on idle."""

    def __init__(self, q, link_config: LinkConfig | None = None, key=None, **agent_kw) -> None:
        self.q = q
        self.executed, self.status = [], []
        agent_kw.setdefault("idle_timeout_s", 0.3)
        config = AgentConfig(exit_on_idle=True, **agent_kw)
        self.agent = Agent(config, sink=lambda s, x, st: (self.executed.append(np.array(x)),
                                                          self.status.append(st.name)))
        target = self.agent.address
        self.link = None
        if link_config is not None:
            self.link = Link(link_config, target=target)
            target = self.link.address
        # the agent's period: the config's, else its model file's (prepare_agent fills it in)
        self.controller = Controller(q, target, period_s=self.agent.config.period_s, key=key)

    def run(self, during=None) -> dict:
        out = {}
        agent_thread = threading.Thread(target=lambda: out.update(summary=self.agent.run()))
        agent_thread.start()
        link_thread = None
        if self.link is not None:
            link_thread = threading.Thread(target=self.link.run)
            link_thread.start()
        extra = None
        if during is not None:
            extra = threading.Thread(target=during)
            extra.start()
        self.controller.run(start_delay_s=0.1)
        if extra is not None:
            extra.join()
        agent_thread.join(timeout=20)
        self.agent.stop()
        agent_thread.join()
        if link_thread is not None:
            self.link.stop()
            link_thread.join()
        return out["summary"]


def start_agent_process(*args: str, env_extra=None) -> tuple[subprocess.Popen, tuple[str, int]]:
    """``foreco agent ARGS`` in a subprocess; returns it and the address it bound."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env_extra or {})}
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from foreco.cli import main; "
                             "sys.exit(main())", "agent", "--listen", "127.0.0.1:0", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    line = proc.stdout.readline()
    if "listening on" not in line:
        proc.kill()
        raise AssertionError(f"agent did not start: {line!r} {proc.stderr.read()!r}")
    host, port = line.rsplit(" ", 1)[1].strip().rsplit(":", 1)
    return proc, (host, int(port))


def read_json(path) -> dict:
    return json.loads(Path(path).read_text())


def status_total(summary: dict) -> int:
    return sum(summary[k] for k in ("on_time", "forecast", "hold", "stopped", "rejoin"))


__all__ = ["KEY", "Pipeline", "commands", "key_file", "model_file", "read_json",
           "start_agent_process", "status_total"]
