"""Coverage-guided fuzzing of the wire-protocol decoder with atheris (optional), and its timing.

    python benchmarks/fuzz_protocol.py -runs=500000          # fuzz (needs `pip install atheris`)
    python benchmarks/fuzz_protocol.py -runs=0 CORPUS_DIR    # replay a corpus
    python benchmarks/fuzz_protocol.py --time                # decode timing, no atheris needed

Each input is decoded by a keyed and an unkeyed ``Decoder`` (Niryo One limits, replay windows
reset per input). The first input byte picks the mode. Even: the rest is a datagram as
received, a forgery; the keyed decoder must accept nothing but exact copies of the three
genuine seeds (the other seeds are untagged or tagged with a wrong key). Odd: the rest is
re-tagged with the real key first, as a buggy key holder would send it; whatever is accepted
must be finite, within limits and canonical. Any ``internal_error`` counts as a crash.
Without a corpus directory a seed corpus of genuine datagrams is written to a temporary
directory; crash files go there too (``-artifact_prefix``). Without atheris the fuzz mode
prints a note and exits 0.
"""

from __future__ import annotations

import atexit
import hashlib
import hmac
import sys
import tempfile
import timeit
from pathlib import Path

import numpy as np

KEY = bytes(range(100, 132))
ATTACKER_KEY = bytes(range(200, 232))  # seeds of forgeries are tagged with a wrong key
T0 = 1_700_000_000_000_000_000


def _setup(instrument: bool):
    if instrument:
        import atheris

        with atheris.instrument_imports(include=["foreco.runtime.protocol"]):
            from foreco.runtime import protocol
    else:
        from foreco.runtime import protocol
    from foreco.robot import load_robot

    return protocol, load_robot("niryo_one")


def _genuine(protocol, robot, seq: int, k: int, key, rng: np.random.Generator) -> bytes:
    joints = rng.uniform(robot.lower, robot.upper)
    forecast = rng.uniform(robot.lower, robot.upper, size=(k, 6)) if k else None
    return protocol.encode(protocol.Command(seq, T0 + seq * 20_000_000, joints, 0.5, forecast),
                           key=key)


def _retag(data: bytes) -> bytes:
    if len(data) < 24 or not data[3] & 2:
        return data
    body = 24 + 8 * (data[4] + 1 + data[5] * data[4])
    if len(data) != body + 32:
        return data
    return data[:body] + hmac.new(KEY, data[:body], hashlib.sha256).digest()


def fuzz(argv: list[str]) -> int:
    try:
        import atheris
    except ImportError:
        print("atheris is not installed (pip install atheris); skipping the fuzz run")
        return 0
    protocol, robot = _setup(instrument=True)
    keyed = protocol.Decoder(6, key=KEY, limits=robot)
    plain = protocol.Decoder(6, limits=robot)
    lower, upper = robot.lower - keyed.tolerance, robot.upper + keyed.tolerance
    stats = {"executions": 0, "keyed_accepted": 0, "plain_accepted": 0}
    rng = np.random.default_rng(0)
    genuine = {_genuine(protocol, robot, 5, k, KEY, rng) for k in (0, 1, 10)}

    def check(cmd, data: bytes, key) -> None:
        values = [cmd.joints.ravel(), [cmd.gripper]]
        rows = [cmd.joints] + ([] if cmd.forecast is None else list(cmd.forecast))
        if cmd.forecast is not None:
            values.append(cmd.forecast.ravel())
        if not np.isfinite(np.concatenate(values)).all():
            raise AssertionError(f"non-finite command accepted: {data.hex()}")
        if any(np.any(row < lower) or np.any(row > upper) for row in rows):
            raise AssertionError(f"out-of-limits command accepted: {data.hex()}")
        if protocol.encode(cmd, key=key) != data:
            raise AssertionError(f"non-canonical datagram accepted: {data.hex()}")

    def test_one_input(data: bytes) -> None:
        stats["executions"] += 1
        if stats["executions"] == runs or stats["executions"] % 1_000_000 == 0:
            report()
        if not data:
            return
        retagged, payload = data[0] & 1, data[1:]
        keyed.guard.reset()
        plain.guard.reset()
        if retagged:
            payload = _retag(payload)
        cmd = keyed.decode(payload)
        if cmd is not None:
            if not retagged and payload not in genuine:  # a copy of a genuine seed is no forgery
                raise AssertionError(f"forged datagram accepted: {payload.hex()}")
            stats["keyed_accepted"] += 1
            check(cmd, payload, KEY)
        cmd = plain.decode(payload)
        if cmd is not None:
            stats["plain_accepted"] += 1
            check(cmd, payload, None)
        if keyed.rejections["internal_error"] or plain.rejections["internal_error"]:
            raise AssertionError(f"decoder internal error on {payload.hex()}")

    def report() -> None:
        if stats.get("reported") == stats["executions"]:
            return
        stats["reported"] = stats["executions"]
        print(f"fuzz_protocol: {stats['executions']} executions, keyed accepted "
              f"{stats['keyed_accepted']} (re-tagged or genuine-seed copies), plain accepted "
              f"{stats['plain_accepted']}; keyed rejections "
              f"{ {r: n for r, n in keyed.rejections.items() if n} }", flush=True)

    args = list(argv)
    runs = next((int(arg.split("=", 1)[1]) for arg in args if arg.startswith("-runs=")), -1)
    atexit.register(report)  # libFuzzer may leave with os._exit: report from the target too
    if not any(arg.startswith("-max_len") for arg in args):
        args.append(f"-max_len={protocol.MAX_DATAGRAM_SIZE + 64}")
    if not any(not arg.startswith("-") for arg in args[1:]):
        corpus = Path(tempfile.mkdtemp(prefix="foreco-protocol-corpus-"))
        seeds = [(b"\x01", k, KEY) for k in (0, 1, 10)]  # the genuine set, in this order
        seeds += [(b"\x00", k, key) for k in (0, 1, 10) for key in (None, ATTACKER_KEY)]
        rng = np.random.default_rng(0)
        for i, (mode, k, key) in enumerate(seeds):
            (corpus / f"seed{i}").write_bytes(mode + _genuine(protocol, robot, 5, k, key, rng))
        args.append(str(corpus))
    if not any(arg.startswith("-artifact_prefix") for arg in args):
        args.append(f"-artifact_prefix={tempfile.gettempdir()}/foreco-protocol-")
    atheris.Setup(args, test_one_input)
    atheris.Fuzz()
    return 0


def timing() -> int:
    protocol, robot = _setup(instrument=False)
    rng = np.random.default_rng(0)
    cases = [("6 joints", 0, None), ("6 joints + HMAC", 0, KEY),
             ("6 joints + 10-step forecast + HMAC", 10, KEY)]
    print("decode of one valid datagram, best of 7 x 100,000 (replay window reset per call)")
    for name, k, key in cases:
        wire = _genuine(protocol, robot, 5, k, key, rng)
        decoder = protocol.Decoder(6, key=key, limits=robot)
        guard = decoder.guard

        def decode(wire=wire, decoder=decoder, guard=guard):
            guard.highest = None
            return decoder.decode(wire)

        assert decode() is not None
        best = min(timeit.repeat(decode, number=100_000, repeat=7)) / 100_000
        print(f"  {name:<36} {len(wire):5d} B  {best * 1e6:6.2f} us")
    wire = _genuine(protocol, robot, 5, 0, KEY, rng)
    baselines = {
        "baseline: struct.unpack_from(header)": lambda: protocol.HEADER.unpack_from(wire),
        "baseline: np.frombuffer(7 float64)": lambda: np.frombuffer(wire, np.float64, 7, 24),
        "baseline: hmac.digest(80 B)": lambda: hmac.digest(KEY, wire[:80], "sha256"),
        "encode 6 joints + HMAC": lambda: protocol.encode(
            protocol.Command(5, T0, np.zeros(6), 0.5), key=KEY),
    }
    for name, fn in baselines.items():
        best = min(timeit.repeat(fn, number=100_000, repeat=7)) / 100_000
        print(f"  {name:<44} {best * 1e6:6.2f} us")
    return 0


if __name__ == "__main__":
    if "--time" in sys.argv[1:]:
        sys.exit(timing())
    sys.exit(fuzz(sys.argv))
