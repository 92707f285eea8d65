"""Fuzzing the decoder: >100,000 malformed datagrams, plus structure-aware hypothesis mutations.

Invariants, for every datagram:

* ``decode`` never raises, and ``accepted + sum(rejections) == datagrams decoded``;
* with a key, nothing forged is accepted (zero accepted, and the replay window does not move);
* without a key, whatever is accepted is well formed: d joints, k x d forecast, finite, within
  the Niryo One's limits, and canonical (``encode(decoded) == datagram``);
* ``internal_error`` stays 0;
* a fresh decoder's verdict equals that of an independent reference parser (hypothesis tests).
"""

from __future__ import annotations

import hashlib
import hmac
import math
import struct
import time

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from foreco.robot import load_robot
from foreco.runtime.protocol import (
    FLAG_TAG, HEADER_SIZE, MAX_DATAGRAM_SIZE, MAX_FORECAST_STEPS, REJECTION_REASONS, TAG_SIZE,
    Command, Decoder, encode,
)

KEY = bytes(range(100, 132))
NIRYO = load_robot("niryo_one")
LOWER, UPPER = NIRYO.lower, NIRYO.upper
TOLERANCE = 1e-6
T0 = 1_700_000_000_000_000_000
N_VOLUME = 150_000
SPECIAL = np.array([np.nan, -np.nan, np.inf, -np.inf, 0.0, -0.0, 5e-324, -5e-324, 1e308, -1e308,
                    3.05433, 3.05434, -3.06, 0.628319, 0.6284, 2.57, 2.5700011, 1.0, -1.0])


def genuine(seq: int, k: int, rng: np.random.Generator, key: bytes | None) -> bytes:
    joints = rng.uniform(LOWER, UPPER)
    forecast = rng.uniform(LOWER, UPPER, size=(k, 6)) if k else None
    cmd = Command(seq, T0 + seq * 20_000_000, joints, float(rng.normal()), forecast)
    return encode(cmd, key=key)


def assert_well_formed(cmd: Command, datagram: bytes, key: bytes | None = None) -> None:
    assert cmd.joints.shape == (6,) and cmd.joints.dtype == np.float64
    values = [cmd.joints, np.array([cmd.gripper])]
    if cmd.forecast is not None:
        assert cmd.forecast.ndim == 2 and cmd.forecast.shape[1] == 6
        assert 1 <= cmd.forecast.shape[0] <= MAX_FORECAST_STEPS
        values.append(cmd.forecast.ravel())
        assert np.all(cmd.forecast >= LOWER - TOLERANCE)
        assert np.all(cmd.forecast <= UPPER + TOLERANCE)
    assert np.all(np.isfinite(np.concatenate(values)))
    assert np.all(cmd.joints >= LOWER - TOLERANCE) and np.all(cmd.joints <= UPPER + TOLERANCE)
    assert encode(cmd, key=key) == datagram


def assert_counts(decoder: Decoder, n: int) -> None:
    assert decoder.accepted + sum(decoder.rejections.values()) == n
    assert decoder.rejections["internal_error"] == 0
    assert set(decoder.rejections) == set(REJECTION_REASONS)


# ---------------------------------------------------------------------------------- volume
class Mutator:
    """Seeded generator of malformed datagrams derived from a pool of genuine ones."""

    def __init__(self, rng: np.random.Generator, pool: list[bytes]) -> None:
        self.rng, self.pool = rng, pool
        self.kinds = (self.random_small, self.random_large, self.random_body, self.bit_flips,
                      self.truncate, self.extend, self.header_field, self.replay, self.splice,
                      self.special_values, self.consistent_header, self.byte_runs)

    def next(self) -> bytes:
        return self.kinds[int(self.rng.integers(len(self.kinds)))]()

    def base(self) -> bytes:
        return self.pool[int(self.rng.integers(len(self.pool)))]

    def random_small(self) -> bytes:
        data = bytearray(self.rng.bytes(int(self.rng.integers(0, 200))))
        if data[:1] and self.rng.random() < 0.5:
            data[:3] = b"FR\x01"[:len(data)]  # get past the magic and version sometimes
        return bytes(data)

    def random_large(self) -> bytes:
        return self.rng.bytes(int(self.rng.integers(200, MAX_DATAGRAM_SIZE + 64)))

    def random_body(self) -> bytes:
        base = self.base()
        return base[:HEADER_SIZE] + self.rng.bytes(len(base) - HEADER_SIZE)

    def bit_flips(self) -> bytes:
        base = bytearray(self.base())
        bits = self.rng.choice(8 * len(base), size=int(self.rng.integers(1, 9)), replace=False)
        for bit in bits:
            base[bit >> 3] ^= 1 << (bit & 7)
        return bytes(base)

    def truncate(self) -> bytes:
        base = self.base()
        return base[:int(self.rng.integers(0, len(base)))]

    def extend(self) -> bytes:
        extra = int(self.rng.integers(1, 100))
        return self.base() + (bytes(extra) if self.rng.random() < 0.5 else self.rng.bytes(extra))

    def header_field(self) -> bytes:
        base = bytearray(self.base())
        position = int(self.rng.integers(0, HEADER_SIZE))
        base[position] = (base[position] + int(self.rng.integers(1, 256))) % 256  # always changes
        return bytes(base)

    def replay(self) -> bytes:
        return self.base()

    def splice(self) -> bytes:
        a, b = self.base(), self.base()
        cut = int(self.rng.integers(1, min(len(a), len(b))))
        return a[:cut] + b[cut:]

    def special_values(self) -> bytes:
        base = bytearray(self.base())
        n_values = (len(base) - HEADER_SIZE - (TAG_SIZE if base[3] & FLAG_TAG else 0)) // 8
        for _ in range(int(self.rng.integers(1, 4))):
            slot = int(self.rng.integers(0, n_values))
            value = SPECIAL[int(self.rng.integers(len(SPECIAL)))]
            if self.rng.random() < 0.3:
                value = self.rng.normal(scale=10.0 ** int(self.rng.integers(-3, 300)))
            struct.pack_into("<d", base, HEADER_SIZE + 8 * slot, value)
        return bytes(base)

    def consistent_header(self) -> bytes:
        """A header with random fields and a body of exactly the size it declares."""
        flags = int(self.rng.choice([0, 1, 2, 3, 4, 0x83]))
        d = int(self.rng.choice([0, 1, 5, 6, 7, 16, 255]))
        k = int(self.rng.choice([0, 1, 2, 50, 51, 255]))
        header = struct.pack("<2sBBBBHQQ", b"FR", int(self.rng.choice([1, 1, 1, 0, 2])), flags, d,
                             k, int(self.rng.choice([0, 0, 0, 1])), int(self.rng.integers(2**63)),
                             int(self.rng.integers(2**63)))
        n_values = d + 1 + k * d
        body = self.rng.uniform(-2.0, 2.0, n_values).astype("<f8").tobytes()
        return (header + body + (self.rng.bytes(TAG_SIZE) if flags & FLAG_TAG else b""))[:8000]

    def byte_runs(self) -> bytes:
        byte = bytes([int(self.rng.integers(256))])
        return byte * int(self.rng.integers(0, 2 * MAX_DATAGRAM_SIZE))


def test_volume_fuzz_no_exception_no_forgery():
    rng = np.random.default_rng(20240611)
    keyed_pool = [genuine(seq, k, rng, KEY) for seq, k in enumerate([0, 1, 3, 10, 50] * 8)]
    plain_pool = [genuine(1000 + seq, k, rng, None) for seq, k in enumerate([0, 1, 3, 10, 50] * 8)]
    keyed = Decoder(6, key=KEY, limits=NIRYO, tolerance=TOLERANCE)
    plain = Decoder(6, limits=NIRYO, tolerance=TOLERANCE)
    for datagram in keyed_pool:  # the genuine packets, so that every later copy is a replay
        assert keyed.decode(datagram) is not None
    keyed.reset_counters()
    highest = keyed.guard.highest
    mutator = Mutator(rng, keyed_pool + plain_pool)
    start = time.perf_counter()
    plain_accepted = 0
    for _ in range(N_VOLUME):
        datagram = mutator.next()
        assert keyed.decode(datagram) is None
        cmd = plain.decode(datagram)
        if cmd is not None:
            plain_accepted += 1
            assert_well_formed(cmd, datagram)
    elapsed = time.perf_counter() - start
    assert keyed.accepted == 0 and keyed.guard.highest == highest
    assert_counts(keyed, N_VOLUME)
    assert_counts(plain, N_VOLUME)
    assert plain.accepted == plain_accepted
    hit = {reason for reason, n in plain.rejections.items() if n}
    hit |= {reason for reason, n in keyed.rejections.items() if n}
    # the generator reaches every reason that needs no configuration change
    assert hit >= set(REJECTION_REASONS) - {"not_bytes", "not_fresh", "restart_refused",
                                            "internal_error", "missing_tag"}, hit
    keyed_hits = {reason: n for reason, n in keyed.rejections.items() if n}
    print(f"\nvolume fuzz: {2 * N_VOLUME} decodes in {elapsed:.1f} s; plain accepted "
          f"{plain.accepted}; keyed rejections {keyed_hits}")


def test_volume_fuzz_non_bytes_inputs():
    decoder = Decoder(6, key=KEY)
    things = [None, 1, 1.5, "FR\x01", [70, 82], {"a": 1}, object(), np.zeros(3), b"", bytearray(30),
              memoryview(b"FR" * 50), np.frombuffer(genuine(1, 0, np.random.default_rng(0), KEY),
                                                      dtype=np.uint8)]
    for thing in things:
        decoder.decode(thing)
    assert decoder.accepted == 1  # the uint8 array holding a genuine datagram is bytes-like
    assert_counts(decoder, len(things))


# ---------------------------------------------------------------------------------- reference
def reference_reason(data: bytes, key: bytes | None, max_k: int = MAX_FORECAST_STEPS) -> str | None:
    """Independent, plain-Python statement of the acceptance rules for a fresh decoder."""
    if len(data) < 24:
        return "too_short"
    if len(data) > MAX_DATAGRAM_SIZE:
        return "too_long"
    if data[0:2] != b"FR":
        return "bad_magic"
    if data[2] != 1:
        return "bad_version"
    flags, d, k = data[3], data[4], data[5]
    if flags & 0xFC:
        return "bad_flags"
    if data[6] or data[7]:
        return "bad_reserved"
    if d != 6:
        return "bad_joint_count"
    if k > max_k or (k > 0) != bool(flags & 1):
        return "bad_forecast_steps"
    n_values = d + 1 + k * d
    body = 24 + 8 * n_values
    if len(data) != body + (32 if flags & 2 else 0):
        return "bad_length"
    if flags & 2:
        if key is None:
            return "unexpected_tag"
        if hmac.new(key, data[:body], hashlib.sha256).digest() != data[body:]:
            return "bad_tag"
    elif key is not None:
        return "missing_tag"
    values = struct.unpack(f"<{n_values}d", data[24:body])
    if not all(math.isfinite(v) for v in values):
        return "non_finite"
    for index, value in enumerate(values):
        if index == d:
            continue  # gripper: finite is enough
        joint = index if index < d else (index - d - 1) % d
        if not LOWER[joint] - TOLERANCE <= value <= UPPER[joint] + TOLERANCE:
            return "out_of_limits"
    return None


FIELDS = {"magic": (0, "2s"), "version": (2, "B"), "flags": (3, "B"), "d": (4, "B"), "k": (5, "B"),
          "reserved": (6, "H"), "seq": (8, "Q"), "sent_ns": (16, "Q")}


def field_values(name: str):
    if name == "magic":
        return st.sampled_from([b"FR", b"RF", b"fr", b"\0\0", b"F\0"])
    fmt = FIELDS[name][1]
    top = {"B": 255, "H": 65535, "Q": 2**64 - 1}[fmt]
    return st.one_of(st.sampled_from([0, 1, 2, 3, 5, 6, 7, 50, 51, top]), st.integers(0, top))


mutation = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, 10**6), st.integers(0, 7)),
    st.tuples(st.just("byte"), st.integers(0, 10**6), st.integers(0, 255)),
    st.tuples(st.just("truncate"), st.integers(0, 10**6)),
    st.tuples(st.just("extend"), st.binary(min_size=1, max_size=64)),
    st.tuples(st.just("delete"), st.integers(0, 10**6), st.integers(1, 16)),
    st.tuples(st.just("insert"), st.integers(0, 10**6), st.binary(min_size=1, max_size=16)),
    st.sampled_from(list(FIELDS)).flatmap(
        lambda name: st.tuples(st.just("field"), st.just(name), field_values(name))),
    st.tuples(st.just("float"), st.integers(0, 10**6),
              st.one_of(st.floats(width=64), st.sampled_from(SPECIAL.tolist()))),
    st.tuples(st.just("fix_length")),
)


def mutate(data: bytes, ops) -> bytes:
    buf = bytearray(data)
    for op in ops:
        kind = op[0]
        if kind == "flip" and buf:
            buf[op[1] % len(buf)] ^= 1 << op[2]
        elif kind == "byte" and buf:
            buf[op[1] % len(buf)] = op[2]
        elif kind == "truncate":
            del buf[op[1] % (len(buf) + 1):]
        elif kind == "extend":
            buf += op[1]
        elif kind == "delete" and buf:
            at = op[1] % len(buf)
            del buf[at:at + op[2]]
        elif kind == "insert":
            at = op[1] % (len(buf) + 1)
            buf[at:at] = op[2]
        elif kind == "field" and len(buf) >= HEADER_SIZE:
            offset, fmt = FIELDS[op[1]]
            struct.pack_into("<" + fmt, buf, offset, op[2])
        elif kind == "float" and len(buf) >= HEADER_SIZE + 8:
            slot = op[1] % ((len(buf) - HEADER_SIZE) // 8)
            struct.pack_into("<d", buf, HEADER_SIZE + 8 * slot, op[2])
        elif kind == "fix_length" and len(buf) >= HEADER_SIZE:
            d, k, flags = buf[4], buf[5], buf[3]
            size = 24 + 8 * (d + 1 + k * d) + (32 if flags & 2 else 0)
            buf = buf[:size] + bytes(max(0, size - len(buf)))
    return bytes(buf)


def retag(data: bytes, key: bytes) -> bytes:
    """Recompute the tag as a key holder would (when the header says where it is)."""
    if len(data) < HEADER_SIZE or not data[3] & FLAG_TAG:
        return data
    body = 24 + 8 * (data[4] + 1 + data[5] * data[4])
    if len(data) != body + 32:
        return data
    return data[:body] + hmac.new(key, data[:body], hashlib.sha256).digest()


bases = st.builds(lambda seed, k, tagged: genuine(5, k, np.random.default_rng(seed), KEY if tagged
                                                  else None),
                  st.integers(0, 2**32), st.sampled_from([0, 1, 2, 10, 50]), st.booleans())
FUZZ = settings(max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FUZZ
@given(base=bases, ops=st.lists(mutation, min_size=1, max_size=6))
def test_structure_aware_mutations_forged(base, ops):
    forged = mutate(base, ops)
    assume(forged != base)
    warm = Decoder(6, key=KEY, limits=NIRYO, tolerance=TOLERANCE)
    warm.decode(base)  # accepted if the base was tagged: then the forgery could only be a replay
    for key in (KEY, None):
        fresh = Decoder(6, key=key, limits=NIRYO, tolerance=TOLERANCE)
        cmd = fresh.decode(forged)
        assert fresh.rejections["internal_error"] == 0
        assert fresh.accepted + fresh.rejected == 1
        expected = reference_reason(forged, key)
        assert (None if cmd is not None else
                next(r for r, n in fresh.rejections.items() if n)) == expected
        if key is not None:
            assert cmd is None  # no forgery passes the tag
        elif cmd is not None:
            assert_well_formed(cmd, forged)
    before = warm.guard.highest
    assert warm.decode(forged) is None and warm.guard.highest == before


@FUZZ
@given(base=bases, ops=st.lists(mutation, min_size=1, max_size=6))
def test_structure_aware_mutations_retagged_by_a_key_holder(base, ops):
    # A buggy (not malicious-without-key) controller: malformed content with a valid tag must
    # still be rejected by the value and structure checks, exactly as the reference says.
    data = retag(mutate(base, ops), KEY)
    decoder = Decoder(6, key=KEY, limits=NIRYO, tolerance=TOLERANCE)
    cmd = decoder.decode(data)
    expected = reference_reason(data, KEY)
    assert (None if cmd is not None else next(r for r, n in decoder.rejections.items() if n)) \
        == expected
    if cmd is not None:
        assert_well_formed(cmd, data, key=KEY)
    assert_counts(decoder, 1)
