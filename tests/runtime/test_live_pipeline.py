"""The live runtime in threads on 127.0.0.1: perfect link, bursts, authentication."""

from __future__ import annotations

import socket

import numpy as np

from foreco.runtime.link import LinkConfig
from foreco.runtime.protocol import Command, encode
from foreco.runtime.telemetry import read_tick_log
from tests.runtime.live_helpers import (KEY, Pipeline, commands, key_file,  # noqa: F401
                                        model_file, status_total)

N = 80


def test_perfect_link_executes_exactly_the_commands(tmp_path):
    q = commands(N)
    # a generous deadline: this checks the data path, not the machine's timing
    pipe = Pipeline(q, LinkConfig(mode="perfect", n_commands=N), deadline_s=0.15,
                    log_file=str(tmp_path / "ticks.csv"))
    summary = pipe.run()
    assert pipe.status[:N] == ["ON_TIME"] * N
    np.testing.assert_array_equal(np.array(pipe.executed[:N]), q)
    assert summary["ticks"] == len(pipe.status) == status_total(summary)
    assert summary["accepted"] == N and summary["rejected"] == 0
    log = read_tick_log(tmp_path / "ticks.csv")
    assert log["slot"].tolist() == list(range(summary["ticks"]))
    np.testing.assert_array_equal(log["q"][:N], q)
    assert log["received"][:N].all()


def test_bursts_inject_forecasts_and_counts_add_up(model_file):
    q = commands(150)
    link = LinkConfig(mode="bursts", n_commands=150, burst_len=5, n_bursts=3, min_gap=20,
                      margin=20, seed=3)
    pipe = Pipeline(q, link, model_file=str(model_file), deadline_s=0.1)
    summary = pipe.run()
    assert summary["forecast"] >= 15  # the 15 lost commands (plus the idle tail)
    assert summary["ticks"] == status_total(summary) == len(pipe.status)
    assert pipe.link.counts["dropped"] == 15
    lost_slots = np.flatnonzero(np.isinf(pipe.link.delays_s))
    assert all(pipe.status[i] == "FORECAST" for i in lost_slots)
    assert summary["longest_burst"] >= 5


def test_forged_tampered_replayed_never_executed(key_file):
    import threading
    import time

    from foreco.runtime.protocol import Decoder

    q = commands(N)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    pipe = Pipeline(q, None, key=KEY, key_file=str(key_file), deadline_s=0.15)
    target = pipe.agent.address
    evil = np.full(6, 0.5)
    sent = {"forged": 0, "tampered": 0, "unauth": 0, "replayed": 0}
    # an eavesdropper on the wire: a copy of every genuine datagram the controller sent
    captured, lock = [], threading.Lock()
    outbox = pipe.controller.outbox
    send = outbox.send

    def tapped_send(wire, *args, **kwargs):
        out = send(wire, *args, **kwargs)
        with lock:  # after the send: the original is on its way before any copy
            captured.append(bytes(wire))
        return out

    outbox.send = tapped_send

    def attack():
        time.sleep(0.4)
        replayed_upto = 0
        for seq in range(0, N, 2):
            wire = encode(Command(seq=seq + 1, sent_ns=time.time_ns(), joints=evil, gripper=0.0),
                          key=b"not the right key, 32 bytes long")
            attacker.sendto(wire, target)
            sent["forged"] += 1
            honest = encode(Command(seq=seq + 1, sent_ns=time.time_ns(), joints=evil,
                                    gripper=0.0), key=KEY)
            tampered = bytearray(honest)
            tampered[30] ^= 0x01  # a joint byte: the tag no longer verifies
            attacker.sendto(bytes(tampered), target)
            sent["tampered"] += 1
            attacker.sendto(encode(Command(seq=seq + 1, sent_ns=time.time_ns(), joints=evil,
                                           gripper=0.0)), target)
            sent["unauth"] += 1
            with lock:  # replay, unchanged, every genuine datagram captured since the last time
                fresh, replayed_upto = captured[replayed_upto:], len(captured)
            for wire in fresh:
                attacker.sendto(wire, target)
                sent["replayed"] += 1
            time.sleep(0.02)

    summary = pipe.run(during=attack)
    assert sent["replayed"] >= N // 2, sent  # most of the stream was replayed
    # what was replayed was genuine: it verifies under the key, carrying the stream's commands
    genuine = Decoder(6, key=KEY)
    decoded = [genuine.decode(wire) for wire in captured]
    assert [c.seq for c in decoded] == list(range(len(captured)))
    np.testing.assert_array_equal(np.array([c.joints for c in decoded[:N]]), q)
    assert not any(np.array_equal(x, evil) for x in pipe.executed)
    assert pipe.status[:N] == ["ON_TIME"] * N
    np.testing.assert_array_equal(np.array(pipe.executed[:N]), q)
    r = summary["rejections"]
    assert r.get("bad_tag", 0) == sent["forged"] + sent["tampered"]
    assert r.get("missing_tag", 0) == sent["unauth"]
    # every replay refused and counted (just after the original: "replayed"; one that falls
    # behind the lateness bound: "stale"), none accepted: the agent took each command once
    assert r.get("replayed", 0) + r.get("stale", 0) == sent["replayed"], (r, sent)
    assert r.get("replayed", 0) > 0
    assert summary["accepted"] == len(captured) >= N
    assert summary["received"] == summary["accepted"] + summary["rejected"]
    assert summary["received"] == len(captured) + sum(sent.values())
    attacker.close()


def test_replayed_packets_are_refused(key_file):
    import threading
    import time

    from foreco.runtime.agent import Agent
    from foreco.runtime.agent_config import AgentConfig

    executed = []
    agent = Agent(AgentConfig(key_file=str(key_file), idle_timeout_s=0.3, exit_on_idle=True,
                              deadline_s=0.2), sink=lambda s, x, st: executed.append(st.name))
    out = {}
    thread = threading.Thread(target=lambda: out.update(s=agent.run()))
    thread.start()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    q = commands(20)
    wires = []
    t0 = time.time_ns()
    for seq in range(20):
        wires.append(encode(Command(seq=seq, sent_ns=t0 + seq * 20_000_000, joints=q[seq],
                                    gripper=0.0), key=KEY))
        sock.sendto(wires[-1], agent.address)
    for wire in wires:  # every one again: replays
        sock.sendto(wire, agent.address)
    thread.join(timeout=20)
    summary = out["s"]
    assert summary["accepted"] == 20
    assert summary["rejections"].get("replayed", 0) + summary["rejections"].get("stale", 0) == 20
    sock.close()
