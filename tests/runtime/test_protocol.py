"""Wire protocol: round trips, every rejection reason, tampering, replay window, key files."""

from __future__ import annotations

import hashlib
import hmac
import os
import re
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from foreco.errors import ConfigError, ProtocolError
from foreco.robot import load_robot
from foreco.runtime import protocol
from foreco.runtime.protocol import (
    FLAG_FORECAST, FLAG_TAG, HEADER_SIZE, MAGIC, MAX_DATAGRAM_SIZE, MAX_FORECAST_STEPS,
    MAX_JOINTS, REJECTION_REASONS, TAG_SIZE, VERSION, Command, Decoder, ReplayGuard,
    datagram_size, encode, load_key,
)

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
NIRYO = load_robot("niryo_one")
DOCS = Path(__file__).parents[2] / "docs" / "protocol.md"
T0 = 1_700_000_000_000_000_000  # a plausible time.time_ns()
PERIOD_NS = 20_000_000


def command(seq=1, sent_ns=None, d=6, k=0, gripper=0.25, scale=0.5, seed=0):
    rng = np.random.default_rng(seed)
    mid = (NIRYO.lower + NIRYO.upper) / 2 if d == 6 else np.zeros(d)
    joints = mid + scale * rng.uniform(-0.5, 0.5, d)
    forecast = None if k == 0 else mid + scale * rng.uniform(-0.5, 0.5, (k, d))
    return Command(seq=seq, sent_ns=T0 + seq * PERIOD_NS if sent_ns is None else sent_ns,
                   joints=joints, gripper=gripper, forecast=forecast)


def raw_datagram(*, magic=MAGIC, version=VERSION, flags=None, d=6, k=0, reserved=0, seq=1,
                 sent_ns=T0, values=None, key=None, tag=None):
    """A datagram built field by field with struct (independently of ``encode``)."""
    if flags is None:
        tagged = key is not None or tag is not None
        flags = (FLAG_FORECAST if k else 0) | (FLAG_TAG if tagged else 0)
    if values is None:
        values = np.zeros(d + 1 + k * d)
    body = struct.pack("<2sBBBBHQQ", magic, version, flags, d, k, reserved, seq, sent_ns)
    body += np.asarray(values, dtype="<f8").tobytes()
    if tag is not None:
        return body + tag
    if key is not None:
        return body + hmac.new(key, body, hashlib.sha256).digest()
    return body


def assert_only(decoder: Decoder, reason: str, count: int = 1):
    assert decoder.rejections[reason] == count, decoder.rejections
    assert decoder.rejected == count, {r: n for r, n in decoder.rejections.items() if n}


# ---------------------------------------------------------------------------------- format
def test_header_layout_and_sizes():
    assert HEADER_SIZE == 24 and TAG_SIZE == 32
    assert datagram_size(6) == 24 + 7 * 8 == 80
    assert datagram_size(6, 10, authenticated=True) == 24 + (7 + 60) * 8 + 32
    assert MAX_DATAGRAM_SIZE == datagram_size(MAX_JOINTS, MAX_FORECAST_STEPS, True) == 6592
    wire = encode(command(seq=0x0102030405060708, sent_ns=0x1112131415161718, k=2), key=KEY)
    assert wire[:2] == b"FR" and wire[2] == 1 and wire[3] == FLAG_FORECAST | FLAG_TAG
    assert wire[4] == 6 and wire[5] == 2 and wire[6:8] == b"\0\0"
    assert wire[8:16] == bytes.fromhex("0807060504030201")
    assert wire[16:24] == bytes.fromhex("1817161514131211")
    assert len(wire) == datagram_size(6, 2, True)
    assert wire[-32:] == hmac.digest(KEY, wire[:-32], "sha256")
    assert wire == raw_datagram(k=2, seq=0x0102030405060708, sent_ns=0x1112131415161718,
                                values=np.concatenate([command(k=2).joints, [0.25],
                                                       command(k=2).forecast.ravel()]), key=KEY)


def test_hmac_pads_match_hmac_module():
    for size in (16, 32, 64, 65, 200):
        key = bytes((7 * i + 3) % 256 for i in range(size))
        inner, outer = protocol._hmac_sha256_pads(key)
        for message in (b"", b"x", bytes(range(256)) * 3):
            i, o = inner.copy(), outer.copy()
            i.update(message)
            o.update(i.digest())
            assert o.digest() == hmac.digest(key, message, "sha256")


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def commands(draw, limited=False):
    d = 6 if limited else draw(st.integers(1, MAX_JOINTS))
    k = draw(st.sampled_from([0, 0, 1, 2, 5, MAX_FORECAST_STEPS]))
    if limited:
        values = st.floats(0.0, 1.0)
        lo, hi = NIRYO.lower, NIRYO.upper
        joints = lo + (hi - lo) * np.array(draw(st.lists(values, min_size=d, max_size=d)))
        flat = draw(st.lists(values, min_size=k * d, max_size=k * d))
        forecast = lo + (hi - lo) * np.array(flat).reshape(k, d) if k else None
    else:
        joints = np.array(draw(st.lists(finite, min_size=d, max_size=d)))
        flat = draw(st.lists(finite, min_size=k * d, max_size=k * d))
        forecast = np.array(flat).reshape(k, d) if k else None
    return Command(seq=draw(st.integers(0, 2**64 - 1)), sent_ns=draw(st.integers(0, 2**64 - 1)),
                   joints=joints, gripper=draw(finite), forecast=forecast)


def assert_same(decoded: Command, original: Command):
    assert decoded.seq == original.seq and decoded.sent_ns == original.sent_ns
    assert decoded.joints.dtype == np.float64 and decoded.joints.shape == original.joints.shape
    assert decoded.joints.tobytes() == np.asarray(original.joints, np.float64).tobytes()
    assert struct.pack("<d", decoded.gripper) == struct.pack("<d", original.gripper)
    if original.forecast is None:
        assert decoded.forecast is None and decoded.forecast_steps == 0
    else:
        assert decoded.forecast.shape == original.forecast.shape
        assert decoded.forecast.tobytes() == np.asarray(original.forecast, np.float64).tobytes()


@settings(max_examples=300, deadline=None)
@given(cmd=commands(), authenticated=st.booleans())
def test_round_trip_random_commands(cmd, authenticated):
    key = KEY if authenticated else None
    wire = encode(cmd, key=key)
    assert len(wire) == datagram_size(cmd.joint_count, cmd.forecast_steps, authenticated)
    decoder = Decoder(cmd.joint_count, key=key)
    decoded = decoder.decode(wire)
    assert decoded is not None, decoder.rejections
    assert_same(decoded, cmd)
    assert encode(decoded, key=key) == wire  # canonical: one datagram per command
    assert decoder.accepted == 1 and decoder.rejected == 0


@settings(max_examples=200, deadline=None)
@given(cmd=commands(limited=True))
def test_round_trip_within_niryo_limits(cmd):
    decoder = Decoder(6, key=KEY, limits=NIRYO, tolerance=0.0)
    decoded = decoder.decode(encode(cmd, key=KEY))
    assert decoded is not None, decoder.rejections
    assert_same(decoded, cmd)


def test_decoded_arrays_are_read_only_and_independent_of_the_buffer():
    wire = bytearray(encode(command(k=3)))
    decoded = Decoder(6).decode(wire)
    before = decoded.joints.copy()
    wire[24:32] = b"\xff" * 8
    np.testing.assert_array_equal(decoded.joints, before)
    assert not decoded.joints.flags.writeable and not decoded.forecast.flags.writeable
    assert Decoder(6).decode(memoryview(encode(command()))) is not None


def test_encode_rejects_malformed_commands():
    good = command(k=1)
    bad = [
        Command(1, 0, np.zeros((2, 3)), 0.0),
        Command(1, 0, np.zeros(0), 0.0),
        Command(1, 0, np.zeros(MAX_JOINTS + 1), 0.0),
        Command(-1, 0, np.zeros(6), 0.0),
        Command(2**64, 0, np.zeros(6), 0.0),
        Command(1, -5, np.zeros(6), 0.0),
        Command(1.5, 0, np.zeros(6), 0.0),
        Command(1, 0, np.zeros(6), "open"),
        Command(1, 0, np.zeros(6), 0.0, np.zeros((2, 5))),
        Command(1, 0, "not joints", 0.0),
        Command(1, 0, np.zeros(6), 0.0, [["a"] * 6]),
        Command(1, 0, np.zeros(6), 0.0, np.zeros((MAX_FORECAST_STEPS + 1, 6))),
    ]
    for cmd in bad:
        with pytest.raises(ProtocolError):
            encode(cmd)
    with pytest.raises(ProtocolError, match="Command"):
        encode((1, 0, np.zeros(6), 0.0))
    with pytest.raises(ConfigError, match="16"):
        encode(good, key=b"short")
    # an empty forecast travels as "no forecast"
    wire = encode(Command(1, 0, np.zeros(6), 0.0, np.zeros((0, 6))))
    assert wire[3] == 0 and wire[5] == 0 and Decoder(6).decode(wire).forecast is None


# ---------------------------------------------------------------------------------- rejections
BAD = {  # reason -> (decoder kwargs, datagram)
    "not_bytes": ({}, "FR not bytes"),
    "too_short": ({}, raw_datagram()[:HEADER_SIZE - 1]),
    "too_long": ({}, raw_datagram() + bytes(MAX_DATAGRAM_SIZE)),
    "bad_magic": ({}, raw_datagram(magic=b"RF")),
    "bad_version": ({}, raw_datagram(version=2)),
    "bad_flags": ({}, raw_datagram(flags=0x04)),
    "bad_reserved": ({}, raw_datagram(reserved=1)),
    "bad_joint_count": ({}, raw_datagram(d=5)),
    "bad_forecast_steps": ({"max_forecast_steps": 2}, raw_datagram(k=3)),
    "bad_length": ({}, raw_datagram()[:-1]),
    "unexpected_tag": ({}, raw_datagram(key=KEY)),
    "missing_tag": ({"key": KEY}, raw_datagram()),
    "bad_tag": ({"key": KEY}, raw_datagram(key=OTHER_KEY)),
    "non_finite": ({}, raw_datagram(values=[0, 0, np.nan, 0, 0, 0, 0])),
    "out_of_limits": ({"limits": NIRYO}, raw_datagram(values=[0, 1.0, 0, 0, 0, 0, 0])),
    "not_fresh": ({"max_age_s": 0.5, "clock": lambda: T0 + 600_000_000}, raw_datagram()),
}


@pytest.mark.parametrize("reason", sorted(BAD))
def test_each_rejection_reason_is_counted(reason):
    kwargs, datagram = BAD[reason]
    decoder = Decoder(6, **kwargs)
    assert decoder.decode(datagram) is None
    assert_only(decoder, reason)
    assert decoder.accepted == 0
    assert set(decoder.rejections) == set(REJECTION_REASONS)


@pytest.mark.parametrize("datagram, reason", [
    (raw_datagram(flags=FLAG_FORECAST), "bad_forecast_steps"),              # bit0 but k = 0
    (raw_datagram(k=1, flags=0), "bad_forecast_steps"),                    # k > 0 but no bit0
    (raw_datagram(k=MAX_FORECAST_STEPS + 1), "bad_forecast_steps"),
    (raw_datagram(flags=0x80), "bad_flags"),
    (raw_datagram(version=0), "bad_version"),
    (raw_datagram(d=0, values=np.zeros(1)), "bad_joint_count"),
    (raw_datagram(d=7), "bad_joint_count"),
    (raw_datagram() + b"\0", "bad_length"),
    (raw_datagram(key=KEY)[:-1], "bad_length"),
    (raw_datagram(k=2)[:-8], "bad_length"),
    (b"", "too_short"),
    (None, "not_bytes"),
    (12, "not_bytes"),
    (raw_datagram(values=[0, 0, 0, 0, 0, 0, np.inf]), "non_finite"),      # gripper
    (raw_datagram(values=[-np.inf, 0, 0, 0, 0, 0, 0]), "non_finite"),
    (raw_datagram(k=1, values=[0] * 7 + [0, 0, 0, 0, np.nan, 0]), "non_finite"),
    (raw_datagram(k=1, values=[0] * 7 + [0, 0, 0, 0, 9.0, 0]), "out_of_limits"),  # forecast
    (raw_datagram(k=10, values=[0] * 7 + [0] * 59 + [np.nan]), "non_finite"),   # numpy path
    (raw_datagram(k=10, values=[0] * 7 + [0] * 59 + [-9.0]), "out_of_limits"),
    (raw_datagram(values=[0, 0, 0, 0, 0, 0, 1e300]), None),         # gripper: finite is enough
])
def test_more_rejections(datagram, reason):
    decoder = Decoder(6, limits=(NIRYO.lower, NIRYO.upper))
    result = decoder.decode(datagram)
    if reason is None:
        assert result is not None and decoder.rejected == 0
    else:
        assert result is None
        assert_only(decoder, reason)


def test_every_reason_is_covered_by_a_test():
    covered = set(BAD) | {"replayed", "stale", "restart_refused", "internal_error"}
    assert covered == set(REJECTION_REASONS)


def test_limits_tolerance_and_gripper_limits():
    upper = NIRYO.upper[1]
    decoder = Decoder(6, limits=NIRYO, tolerance=1e-3, gripper_limits=(0.0, 1.0))
    ok = raw_datagram(seq=1, values=[0, upper + 0.5e-3, 0, 0, 0, 0, 0.5])
    over = raw_datagram(seq=2, values=[0, upper + 2e-3, 0, 0, 0, 0, 0.5])
    gripper = raw_datagram(seq=3, values=[0, 0, 0, 0, 0, 0, 1.5])
    assert decoder.decode(ok) is not None
    assert decoder.decode(over) is None and decoder.decode(gripper) is None
    assert decoder.rejections["out_of_limits"] == 2
    # a continuous joint (infinite limits) still rejects infinities
    lower, upper_ = np.full(2, -np.inf), np.full(2, np.inf)
    decoder = Decoder(2, limits=(lower, upper_))
    assert decoder.decode(raw_datagram(d=2, values=[1e308, -1e308, 0])) is not None
    assert decoder.decode(raw_datagram(d=2, seq=2, values=[np.inf, 0, 0])) is None
    assert_only(decoder, "non_finite")


def test_internal_error_is_counted_not_raised(monkeypatch):
    decoder = Decoder(6)

    def broken(data):
        raise RuntimeError("bug")

    monkeypatch.setattr(decoder, "_decode", broken)
    assert decoder.decode(raw_datagram()) is None
    assert_only(decoder, "internal_error")


def test_counters_add_up_and_reset():
    decoder = Decoder(6, key=KEY)
    datagrams = [encode(command(seq=s), key=KEY) for s in range(10)]
    datagrams += [b"junk", datagrams[3], raw_datagram(), raw_datagram(key=OTHER_KEY)]
    for datagram in datagrams:
        decoder.decode(datagram)
    assert decoder.accepted == 10 and decoder.accepted + decoder.rejected == len(datagrams)
    assert "accepted=10" in repr(decoder)
    decoder.reset_counters()
    assert decoder.accepted == 0 and decoder.rejected == 0
    assert decoder.decode(datagrams[5]) is None and decoder.rejections["replayed"] == 1


# ---------------------------------------------------------------------------------- tampering
def test_tampering_any_byte_of_an_authenticated_datagram_is_rejected():
    original = encode(command(seq=77, k=3, gripper=0.5), key=KEY)
    decoder = Decoder(6, key=KEY, limits=NIRYO)
    header_reasons = set()
    for position in range(len(original)):
        for mask in (0x01, 0x80, 0xFF):
            tampered = bytearray(original)
            tampered[position] ^= mask
            assert decoder.decode(bytes(tampered)) is None, (position, mask)
            if position >= 8:  # sequence number, send time, values and tag: only the tag sees it
                assert decoder.rejections["bad_tag"] > 0
        if position < 8:
            header_reasons |= {r for r, n in decoder.rejections.items() if n}
    assert decoder.accepted == 0
    assert decoder.rejected == 3 * len(original)
    assert decoder.rejections["bad_tag"] == 3 * (len(original) - 8)
    assert header_reasons <= {"bad_magic", "bad_version", "bad_flags", "bad_joint_count",
                              "bad_forecast_steps", "bad_reserved", "bad_length"}
    assert decoder.guard.highest is None  # no forged packet moved the window
    assert decoder.decode(original).seq == 77


def test_stripping_or_replacing_the_tag_is_rejected():
    wire = encode(command(), key=KEY)
    decoder = Decoder(6, key=KEY)
    unflagged = bytearray(wire[:-TAG_SIZE])
    unflagged[3] &= ~FLAG_TAG
    assert decoder.decode(wire[:-TAG_SIZE]) is None  # flag still says tagged: bad length
    assert decoder.decode(bytes(unflagged)) is None  # flag cleared: missing tag
    assert decoder.decode(wire[:-TAG_SIZE] + bytes(TAG_SIZE)) is None
    assert decoder.decode(encode(command(), key=OTHER_KEY)) is None
    assert decoder.rejections["bad_length"] == 1 and decoder.rejections["missing_tag"] == 1
    assert decoder.rejections["bad_tag"] == 2 and decoder.accepted == 0


def test_optional_authentication_transition_mode():
    decoder = Decoder(6, key=KEY, require_auth=False)
    assert decoder.decode(encode(command(seq=1))) is not None
    assert decoder.decode(encode(command(seq=2), key=KEY)) is not None
    assert decoder.decode(encode(command(seq=3), key=OTHER_KEY)) is None
    assert_only(decoder, "bad_tag")


def test_invalid_authenticated_packets_do_not_advance_the_guard():
    decoder = Decoder(6, key=KEY, limits=NIRYO)
    assert decoder.decode(encode(command(seq=10), key=KEY)) is not None
    far = command(seq=10_000)
    out_of_limits = Command(far.seq, far.sent_ns, far.joints + 10.0, far.gripper)
    assert decoder.decode(encode(out_of_limits, key=KEY)) is None
    forged = encode(far, key=OTHER_KEY)
    assert decoder.decode(forged) is None
    assert decoder.guard.highest == 10
    assert decoder.decode(encode(command(seq=11), key=KEY)) is not None


# ---------------------------------------------------------------------------------- replay
def test_replayed_and_stale_sequence_numbers():
    decoder = Decoder(6, key=KEY, window=1024, max_lateness_s=None)
    send = lambda seq: decoder.decode(encode(command(seq=seq), key=KEY))  # noqa: E731
    assert send(1) is not None                           # opens the session
    assert send(2000) is not None
    assert send(2000) is None and decoder.rejections["replayed"] == 1
    assert send(1999) is not None                       # late but inside the window
    assert send(1999) is None and decoder.rejections["replayed"] == 2
    assert send(2000 - 1023) is not None                 # the oldest slot of the window
    assert send(2000 - 1024) is None and decoder.rejections["stale"] == 1
    assert send(5000) is not None                        # a jump forward slides the window
    assert send(2001) is None and decoder.rejections["stale"] == 2
    assert decoder.guard.seen(5000) and not decoder.guard.seen(4999)
    assert decoder.accepted == 5


def test_packets_sent_before_the_session_opened_are_stale():
    decoder = Decoder(6)
    assert decoder.decode(encode(command(seq=10))) is not None  # first packet: opens a session
    assert decoder.decode(encode(command(seq=9))) is None       # sent before it
    assert_only(decoder, "stale")


def test_lateness_limit_in_time():
    decoder = Decoder(6, max_lateness_s=0.5)
    assert decoder.decode(encode(command(seq=50))) is not None
    assert decoder.decode(encode(command(seq=100))) is not None
    assert decoder.decode(encode(command(seq=90))) is not None    # 200 ms earlier
    assert decoder.decode(encode(command(seq=70))) is None        # 600 ms earlier
    assert_only(decoder, "stale")


def test_controller_restart_opens_a_new_session():
    decoder = Decoder(6, key=KEY)
    old = [encode(command(seq=s), key=KEY) for s in range(500, 520)]
    for datagram in old:
        assert decoder.decode(datagram) is not None
    # the controller restarts 1 s later: numbers start again at 0, its clock went on
    restart_ns = T0 + 520 * PERIOD_NS + 1_000_000_000
    new = [encode(command(seq=s, sent_ns=restart_ns + s * PERIOD_NS), key=KEY) for s in range(5)]
    assert decoder.decode(new[1]).seq == 1
    assert decoder.guard.restarts == 1 and decoder.guard.epoch_ns == restart_ns + PERIOD_NS
    assert decoder.decode(new[2]) is not None
    assert decoder.decode(new[0]) is None                # sent before the packet that opened it
    assert decoder.decode(old[-1]) is None               # old session: higher seq, earlier time
    assert decoder.decode(old[3]) is None
    assert decoder.decode(new[2]) is None                # a duplicate is still a duplicate
    assert decoder.rejections["stale"] == 3 and decoder.rejections["replayed"] == 1
    assert decoder.guard.restarts == 1


def test_restart_refused_when_disabled():
    decoder = Decoder(6, key=KEY, accept_restart=False)
    assert decoder.decode(encode(command(seq=50), key=KEY)) is not None
    assert decoder.decode(encode(command(seq=0, sent_ns=T0 + 10**10), key=KEY)) is None
    assert_only(decoder, "restart_refused")
    decoder.guard.reset()                                # what an agent restart does
    assert decoder.decode(encode(command(seq=0, sent_ns=T0 + 10**10), key=KEY)) is not None


def test_not_fresh_uses_the_injected_clock():
    now = [T0]
    decoder = Decoder(6, max_age_s=0.1, clock=lambda: now[0])
    assert decoder.decode(raw_datagram(seq=1, sent_ns=T0 - 50_000_000)) is not None
    assert decoder.decode(raw_datagram(seq=2, sent_ns=T0 + 150_000_000)) is None  # future
    now[0] = T0 + 10**9
    assert decoder.decode(raw_datagram(seq=3, sent_ns=T0)) is None
    assert_only(decoder, "not_fresh", 2)


@settings(max_examples=200, deadline=None)
@given(seqs=st.lists(st.integers(0, 300), min_size=1, max_size=200),
       window=st.sampled_from([1, 2, 7, 64, 100]))
def test_replay_guard_matches_a_reference_model(seqs, window):
    # One session, sender clock in step with the numbers: accept iff new, within the window and
    # not sent before the packet that opened the session.
    guard = ReplayGuard(window=window, max_lateness_s=None)
    accepted: set[int] = set()
    first = None
    for seq in seqs:
        verdict = guard.check(seq, T0 + seq * PERIOD_NS)
        highest = max(accepted, default=None)
        if highest is None or seq > highest:
            expected = "accept"
        elif seq < first or highest - seq >= window:
            expected = "stale"
        elif seq in accepted:
            expected = "replayed"
        else:
            expected = "accept"
        assert verdict == expected
        if verdict == "accept":
            guard.commit(seq, T0 + seq * PERIOD_NS, verdict)
            accepted.add(seq)
            first = seq if first is None else first


# ---------------------------------------------------------------------------------- config
def test_decoder_configuration_errors():
    with pytest.raises(ConfigError, match="joint_count"):
        Decoder(0)
    with pytest.raises(ConfigError, match="joint_count"):
        Decoder(MAX_JOINTS + 1)
    with pytest.raises(ConfigError, match="require_auth"):
        Decoder(6, require_auth=True)
    with pytest.raises(ConfigError, match="16"):
        Decoder(6, key=b"0123456789")
    with pytest.raises(ConfigError, match="key"):
        Decoder(6, key="a string key, not bytes")
    with pytest.raises(ConfigError, match=r"shape \(6,\)"):
        Decoder(6, limits=(np.zeros(5), np.ones(5)))
    with pytest.raises(ConfigError, match="lower <= upper"):
        Decoder(6, limits=(np.ones(6), np.zeros(6)))
    with pytest.raises(ConfigError, match="limits"):
        Decoder(6, limits=3.0)
    with pytest.raises(ConfigError, match="tolerance"):
        Decoder(6, tolerance=-1)
    with pytest.raises(ConfigError, match="gripper_limits"):
        Decoder(6, gripper_limits=(1.0, 0.0))
    with pytest.raises(ConfigError, match="max_forecast_steps"):
        Decoder(6, max_forecast_steps=MAX_FORECAST_STEPS + 1)
    with pytest.raises(ConfigError, match="window"):
        Decoder(6, window=0)
    with pytest.raises(ConfigError, match="max_lateness_s"):
        Decoder(6, max_lateness_s=0)
    with pytest.raises(ConfigError, match="max_age_s"):
        Decoder(6, max_age_s=float("nan"))
    with pytest.raises(ConfigError, match="accept_restart"):
        ReplayGuard(accept_restart="yes")
    with pytest.raises(ConfigError, match="forecast_steps"):
        datagram_size(6, MAX_FORECAST_STEPS + 1)


def test_load_key_hex_and_raw(tmp_path):
    hex_file = tmp_path / "agent.key"
    hex_file.write_text(KEY.hex() + "\n")
    assert load_key(hex_file) == KEY
    upper = tmp_path / "upper.key"
    upper.write_text("  " + KEY.hex().upper() + "  \r\n")
    assert load_key(str(upper)) == KEY
    raw = tmp_path / "raw.key"
    secret = bytes(range(200, 240))  # not hex text: used exactly as stored
    raw.write_bytes(secret)
    assert load_key(raw) == secret
    passphrase = tmp_path / "pass.key"
    passphrase.write_bytes(b"correct horse battery staple")
    assert load_key(passphrase) == b"correct horse battery staple"


@pytest.mark.parametrize("content, message", [
    (b"", "empty"),
    (b"  \n", "empty"),
    (b"00" * 15, "15-byte hex key"),
    (b"0" * 63, "odd number"),
    (b"short raw key!", "14-byte raw key"),
    (b"x" * 5000, "larger than"),
])
def test_load_key_errors_name_the_file(tmp_path, content, message):
    path = tmp_path / "bad.key"
    path.write_bytes(content)
    with pytest.raises(ConfigError, match=message) as exc:
        load_key(path)
    assert str(path) in str(exc.value)


def test_load_key_missing_directory_and_unreadable(tmp_path):
    with pytest.raises(ConfigError, match="does not exist") as exc:
        load_key(tmp_path / "nope.key")
    assert "nope.key" in str(exc.value)
    with pytest.raises(ConfigError, match="directory"):
        load_key(tmp_path)
    if os.name == "posix" and os.geteuid() != 0:  # root reads anything: see the next test
        locked = tmp_path / "locked.key"
        locked.write_text(KEY.hex())
        locked.chmod(0)
        with pytest.raises(ConfigError, match="not readable"):
            load_key(locked)


def test_load_key_unreadable_as_any_user(tmp_path, monkeypatch):
    """An unreadable key file, also where the tests run as root (CI), which reads anything: the
    file is opened through ``open`` and that open is refused here as the kernel refuses it for
    a mode-0 file to another user."""
    import builtins

    locked = tmp_path / "locked.key"
    locked.write_text(KEY.hex())
    real_open = builtins.open

    def refusing_open(file, *args, **kwargs):
        if os.fspath(file) == os.fspath(locked):
            raise PermissionError(13, "Permission denied", os.fspath(file))
        return real_open(file, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", refusing_open)
    with pytest.raises(ConfigError, match="not readable") as exc:
        load_key(locked)
    assert str(locked) in str(exc.value)
    monkeypatch.undo()
    assert load_key(locked) == KEY  # the same file, readable again


@pytest.mark.skipif(os.name != "posix", reason="symbolic links of POSIX")
def test_load_key_other_os_errors_name_the_file(tmp_path):
    """Any other OSError (a symbolic link loop: ELOOP, for root too) is a ConfigError."""
    loop = tmp_path / "loop.key"
    loop.symlink_to(loop)
    with pytest.raises(ConfigError, match="cannot be read") as exc:
        load_key(loop)
    assert str(loop) in str(exc.value)


def test_key_file_round_trip_with_decoder(tmp_path):
    path = tmp_path / "agent.key"
    path.write_text(KEY.hex())
    key = load_key(path)
    assert Decoder(6, key=key).decode(encode(command(), key=KEY)) is not None


# ---------------------------------------------------------------------------------- docs
def docs_example() -> bytes:
    """The datagram of the hexdump in docs/protocol.md."""
    cmd = Command(seq=42, sent_ns=T0, joints=np.array([0.5, -0.25, 0.125, 1.0, -1.0, 2.0]),
                  gripper=1.0, forecast=np.array([[0.5, -0.25, 0.125, 1.0, -1.0, 2.5]]))
    return encode(cmd, key=KEY)


def hexdump(data: bytes) -> str:
    lines = []
    for offset in range(0, len(data), 16):
        chunk = data[offset:offset + 16]
        hexes = " ".join(chunk[i:i + 2].hex() for i in range(0, len(chunk), 2))
        lines.append(f"{offset:08x}: {hexes:<39}  " + "".join(chr(b) if 32 <= b < 127 else "."
                                                             for b in chunk))
    return "\n".join(lines)


def test_docs_hexdump_is_what_encode_produces():
    text = DOCS.read_text(encoding="utf-8")
    assert hexdump(docs_example()) in text
    assert KEY.hex() in text
    for reason in REJECTION_REASONS:
        assert f"`{reason}`" in text, reason
    for constant in ("MAX_JOINTS", "MAX_FORECAST_STEPS", "MAX_DATAGRAM_SIZE"):
        value = getattr(protocol, constant)
        assert re.search(rf"`{constant}`\s*\|\s*{value}\b", text), constant
