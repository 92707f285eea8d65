"""Versioned wire protocol: one joint command per UDP datagram, optionally HMAC-authenticated.

Layout, little-endian: a 24-byte header ``magic b"FR" | version u8 | flags u8 | joint count d
u8 | forecast steps k u8 | reserved u16 | seq u64 | sent_ns u64``, then d joint float64s, one
gripper float64, k*d forecast float64s and, iff flags bit1, a 32-byte HMAC-SHA256 tag over every
byte before it. ``docs/protocol.md`` has the table, the rules, the threat model and a hexdump.

:func:`encode` builds a datagram from a :class:`Command`; :class:`Decoder` turns datagrams back
into commands. ``Decoder.decode`` is the hot path: it never raises on bad input, it returns
``None`` and counts the reason in ``Decoder.rejections`` (names in :data:`REJECTION_REASONS`).
:class:`ReplayGuard` is the anti-replay window, advanced only by fully valid packets.

>>> import numpy as np
>>> key = bytes(range(32))
>>> wire = encode(Command(seq=7, sent_ns=1, joints=np.zeros(6), gripper=0.0), key=key)
>>> decoder = Decoder(6, key=key)
>>> decoder.decode(wire).seq, decoder.decode(wire), decoder.rejections["replayed"]
(7, None, 1)
"""

from __future__ import annotations

import hashlib
import hmac
import math
import os
import re
import struct
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from foreco.errors import ConfigError, ProtocolError

__all__ = [
    "Command", "DEFAULT_MAX_LATENESS_S", "DEFAULT_WINDOW", "Decoder", "FLAG_FORECAST", "FLAG_TAG",
    "HEADER_SIZE", "MAGIC", "MAX_DATAGRAM_SIZE", "MAX_FORECAST_STEPS", "MAX_JOINTS",
    "MIN_KEY_SIZE", "REJECTION_REASONS", "ReplayGuard", "SAFE_UDP_PAYLOAD", "TAG_SIZE", "VERSION",
    "datagram_size", "encode", "load_key", "peek",
]

# ---------------------------------------------------------------------------------- constants
MAGIC = b"FR"
VERSION = 1
FLAG_FORECAST = 0x01
FLAG_TAG = 0x02
_KNOWN_FLAGS = FLAG_FORECAST | FLAG_TAG
HEADER = struct.Struct("<2sBBBBHQQ")
HEADER_SIZE = HEADER.size  # 24
TAG_SIZE = 32  # HMAC-SHA256
VALUE_SIZE = 8  # float64
MAX_JOINTS = 16
MAX_FORECAST_STEPS = 50
MIN_KEY_SIZE = 16
MAX_KEY_SIZE = 1024
DEFAULT_WINDOW = 1024
DEFAULT_MAX_LATENESS_S = 1.0
#: UDP payload that fits one 1500-byte IPv4 frame without fragmentation (1500 - 20 - 8).
#: Advisory: larger datagrams are valid but are fragmented, and losing one fragment loses all.
SAFE_UDP_PAYLOAD = 1472
_U64_MAX = 2**64 - 1
_DBL_MAX = float(np.finfo(np.float64).max)
_F64 = np.dtype("<f8")
_SCALAR_MAX_VALUES = 64  # up to this many values per datagram, bounds are checked in Python
_frombuffer = np.frombuffer


def _int_param(name: str, value, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) \
            or not low <= value <= high:
        raise ConfigError(f"'{name}' must be an int in {low}..{high}, got {value!r}")
    return int(value)


def _float_param(name: str, value, allow_zero: bool = False) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if not math.isfinite(number) or number < 0 or (number == 0 and not allow_zero):
        raise ConfigError(f"'{name}' must be a finite number {'>=' if allow_zero else '>'} 0, "
                          f"got {value!r}")
    return number


def datagram_size(joint_count: int, forecast_steps: int = 0, authenticated: bool = False) -> int:
    """Exact size in bytes of a datagram with ``d`` joints and ``k`` forecast steps.

    Parameters
    ----------
    joint_count : int
        d, 1..MAX_JOINTS.
    forecast_steps : int
        k, 0..MAX_FORECAST_STEPS.
    authenticated : bool
        Whether the 32-byte HMAC tag is appended.

    Returns
    -------
    int
        ``24 + 8 * (d + 1 + k * d) + (32 if authenticated else 0)``.
    """
    d = _int_param("joint_count", joint_count, 1, MAX_JOINTS)
    k = _int_param("forecast_steps", forecast_steps, 0, MAX_FORECAST_STEPS)
    return HEADER_SIZE + VALUE_SIZE * (d + 1 + k * d) + (TAG_SIZE if authenticated else 0)


MAX_DATAGRAM_SIZE = datagram_size(MAX_JOINTS, MAX_FORECAST_STEPS, authenticated=True)  # 6592

#: Every reason ``Decoder.decode`` can reject a datagram for, in the order it checks them.
REJECTION_REASONS = (
    "not_bytes",           # not a bytes-like object
    "too_short",           # shorter than the 24-byte header
    "too_long",            # longer than MAX_DATAGRAM_SIZE
    "bad_magic",           # first two bytes are not b"FR"
    "bad_version",         # version byte is not VERSION
    "bad_flags",           # a flag bit other than bit0/bit1 is set
    "bad_reserved",        # reserved u16 is not 0
    "bad_joint_count",     # d differs from the decoder's joint count
    "bad_forecast_steps",  # k > max_forecast_steps, or k > 0 disagrees with bit0
    "bad_length",          # size differs from datagram_size(d, k, bit1)
    "unexpected_tag",      # tagged, but the decoder has no key to check it with
    "missing_tag",         # untagged, but the decoder requires authentication
    "bad_tag",             # the HMAC tag does not verify
    "non_finite",          # a joint, gripper or forecast value is NaN or infinite
    "out_of_limits",       # a joint or forecast value (or the gripper) is outside its limits
    "not_fresh",           # send time farther than max_age_s from the receiver's clock
    "replayed",            # sequence number already accepted
    "stale",               # older than the window, or from an earlier session
    "restart_refused",     # looks like a controller restart and accept_restart is False
    "internal_error",      # a bug in the decoder; never expected (the fuzz tests assert 0)
)


# ---------------------------------------------------------------------------------- command
@dataclass(frozen=True, slots=True, eq=False)
class Command:
    """One joint command as it travels on the wire.

    Parameters
    ----------
    seq : int
        Sequence number, 0 .. 2**64 - 1, one per period.
    sent_ns : int
        Send time in integer nanoseconds on the sender's clock (``time.time_ns()``).
    joints : ndarray of shape (d,)
        Joint positions (rad or m), float64.
    gripper : float
        Gripper command.
    forecast : ndarray of shape (k, d), optional
        The sender's own forecasts of commands ``seq + 1 .. seq + k``; ``None`` when absent.

    Notes
    -----
    Decoded arrays are read-only views of the datagram. Equality is identity (``eq=False``),
    because arrays do not compare to a single bool; compare fields instead.
    """

    seq: int
    sent_ns: int
    joints: np.ndarray
    gripper: float
    forecast: np.ndarray | None = None

    @property
    def joint_count(self) -> int:
        """d."""
        return int(np.shape(self.joints)[0])

    @property
    def forecast_steps(self) -> int:
        """k, 0 without a forecast."""
        return 0 if self.forecast is None else int(np.shape(self.forecast)[0])


_new_object = object.__new__
_SET_SEQ, _SET_SENT, _SET_JOINTS, _SET_GRIPPER, _SET_FORECAST = (
    Command.__dict__[name].__set__ for name in ("seq", "sent_ns", "joints", "gripper", "forecast"))


def _make_command(seq, sent_ns, joints, gripper, forecast) -> Command:
    """``Command(...)`` without the frozen-dataclass ``__init__`` overhead (decoder hot path)."""
    command = _new_object(Command)
    _SET_SEQ(command, seq)
    _SET_SENT(command, sent_ns)
    _SET_JOINTS(command, joints)
    _SET_GRIPPER(command, gripper)
    _SET_FORECAST(command, forecast)
    return command


def _hmac_sha256_pads(key: bytes):
    """SHA-256 states after the inner and outer HMAC pads (RFC 2104), to copy per datagram:
    two C-level state copies are cheaper than ``hmac.digest`` re-deriving them every call.
    A test checks the result against :func:`hmac.digest`."""
    if len(key) > 64:  # SHA-256 block size
        key = hashlib.sha256(key).digest()
    key = key.ljust(64, b"\0")
    return (hashlib.sha256(bytes(b ^ 0x36 for b in key)),
            hashlib.sha256(bytes(b ^ 0x5C for b in key)))


def _check_key(key, name: str = "key") -> bytes | None:
    if key is None:
        return None
    if not isinstance(key, (bytes, bytearray, memoryview)):
        raise ConfigError(f"'{name}' must be bytes (see load_key), got {type(key).__name__}")
    key = bytes(key)
    if not MIN_KEY_SIZE <= len(key) <= MAX_KEY_SIZE:
        raise ConfigError(f"'{name}' must be {MIN_KEY_SIZE}..{MAX_KEY_SIZE} bytes long, "
                          f"got {len(key)} bytes")
    return key


def encode(command: Command, key: bytes | None = None) -> bytes:
    """Serialise a command into one datagram.

    Parameters
    ----------
    command : Command
        The command; ``joints`` of shape (d,), ``forecast`` of shape (k, d) or None.
    key : bytes, optional
        HMAC-SHA256 key (>= 16 bytes, see :func:`load_key`); with it, bit1 is set and the
        32-byte tag is appended.

    Returns
    -------
    bytes
        ``datagram_size(d, k, key is not None)`` bytes.

    Raises
    ------
    ProtocolError
        A field does not fit the wire format (shape, count or integer range). Values are not
        checked for finiteness or limits here: the receiving :class:`Decoder` is the gate.
    ConfigError
        ``key`` is not bytes of an accepted length.
    """
    if not isinstance(command, Command):
        raise ProtocolError(f"'command' must be a Command, got {type(command).__name__}")
    key = _check_key(key)
    try:
        joints = np.ascontiguousarray(command.joints, dtype=_F64)
        forecast = None if command.forecast is None \
            else np.ascontiguousarray(command.forecast, dtype=_F64)
    except (TypeError, ValueError) as exc:
        raise ProtocolError(f"'joints' and 'forecast' must be float arrays: {exc}") from None
    if joints.ndim != 1 or not 1 <= joints.shape[0] <= MAX_JOINTS:
        raise ProtocolError(f"'joints' must have shape (d,) with 1 <= d <= {MAX_JOINTS}, "
                            f"got shape {joints.shape}")
    d = joints.shape[0]
    seq, sent_ns = command.seq, command.sent_ns
    for name, value in (("seq", seq), ("sent_ns", sent_ns)):
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool) \
                or not 0 <= value <= _U64_MAX:
            raise ProtocolError(f"'{name}' must be an int in 0..2**64-1, got {value!r}")
    try:
        gripper = float(command.gripper)
    except (TypeError, ValueError):
        raise ProtocolError(f"'gripper' must be a float, got {command.gripper!r}") from None
    flags, k, tail = 0, 0, b""
    if forecast is not None:
        if forecast.ndim != 2 or forecast.shape[1] != d \
                or not 0 <= forecast.shape[0] <= MAX_FORECAST_STEPS:
            raise ProtocolError(f"'forecast' must have shape (k, {d}) with k <= "
                                f"{MAX_FORECAST_STEPS}, got shape {forecast.shape}")
        k = forecast.shape[0]
        if k:
            flags |= FLAG_FORECAST
            tail = forecast.tobytes()
    if key is not None:
        flags |= FLAG_TAG
    body = b"".join((HEADER.pack(MAGIC, VERSION, flags, d, k, 0, int(seq), int(sent_ns)),
                     joints.tobytes(), struct.pack("<d", gripper), tail))
    if key is None:
        return body
    return body + hmac.digest(key, body, "sha256")


# ---------------------------------------------------------------------------------- keys
_HEX = re.compile(rb"[0-9a-fA-F]+")


def peek(datagram: bytes) -> Command:
    """Read a datagram this process made itself, without checking its tag, limits or replay.

    For translating bridges (the ROS outbox turns each executed datagram into a message): they
    handle only datagrams built by :func:`encode` in the same process, which the trust checks
    of :class:`Decoder` would only repeat. Anything not shaped like a datagram raises
    :class:`~foreco.errors.ProtocolError`.
    """
    data = bytes(datagram)
    if len(data) < HEADER_SIZE:
        raise ProtocolError(f"a datagram has at least {HEADER_SIZE} bytes, got {len(data)}")
    magic, version, flags, d, k, _, seq, sent_ns = HEADER.unpack_from(data)
    count = d + 1 + k * d
    if magic != MAGIC or version != VERSION or len(data) < HEADER_SIZE + VALUE_SIZE * count:
        raise ProtocolError(f"not a foreco v{VERSION} datagram ({len(data)} bytes, magic "
                            f"{magic!r}, version {version})")
    values = _frombuffer(data, _F64, count, HEADER_SIZE)
    return _make_command(seq, sent_ns, values[:d], float(values[d]),
                         values[d + 1:].reshape(k, d) if k else None)


def load_key(path: str | os.PathLike[str]) -> bytes:
    """Read an HMAC key file, at start-up.

    A file whose content, surrounding whitespace stripped, is only hexadecimal digits holds the
    key in hex (``python -c "import secrets; print(secrets.token_hex(32))" > agent.key``); any
    other file is the raw key bytes, exactly as stored. The key must be 16..1024 bytes.
    Keep the file private (``chmod 600``): whoever reads it can forge commands.

    Parameters
    ----------
    path : str or os.PathLike
        The key file.

    Returns
    -------
    bytes

    Raises
    ------
    ConfigError
        The file is missing, unreadable, empty, odd-length hex, too short or too long;
        the message names the path.
    """
    where = f"key file {os.fspath(path)!r}"
    try:
        with open(path, "rb") as handle:
            raw = handle.read(4 * MAX_KEY_SIZE + 64)
    except FileNotFoundError:
        raise ConfigError(f"{where} does not exist") from None
    except IsADirectoryError:
        raise ConfigError(f"{where} is a directory, not a key file") from None
    except PermissionError:
        raise ConfigError(f"{where} is not readable (permission denied)") from None
    except OSError as exc:
        raise ConfigError(f"{where} cannot be read: {exc.strerror or exc}") from None
    stripped = raw.strip()
    if not stripped:
        raise ConfigError(f"{where} is empty; it must hold >= {MIN_KEY_SIZE} raw bytes or "
                          f">= {2 * MIN_KEY_SIZE} hex digits")
    if _HEX.fullmatch(stripped):
        if len(stripped) % 2:
            raise ConfigError(f"{where} holds {len(stripped)} hex digits, an odd number; "
                              f"a hex key needs two digits per byte")
        key, form = bytes.fromhex(stripped.decode("ascii")), "hex"
    else:
        key, form = raw, "raw"
    if len(key) < MIN_KEY_SIZE:
        raise ConfigError(f"{where} holds a {len(key)}-byte {form} key; at least {MIN_KEY_SIZE} "
                          f"bytes are required (32 random bytes recommended)")
    if len(key) > MAX_KEY_SIZE:
        raise ConfigError(f"{where} is larger than {MAX_KEY_SIZE} bytes; is it really a key file?")
    return key


# ---------------------------------------------------------------------------------- replay
ACCEPT, RESTART = "accept", "restart"


class ReplayGuard:
    """Anti-replay window over (sequence number, send time), like IPsec's (RFC 4303, 3.4.3).

    The guard remembers the highest accepted sequence number ``h``, its send time ``t_h``, a
    bitmap of the ``window`` sequence numbers at and below ``h`` that were accepted, and the
    send time ``epoch_ns`` of the packet that opened the current session. A packet
    ``(s, t)`` is, in this order:

    * accepted if the guard is empty (it opens a session: ``epoch_ns = t``);
    * ``"stale"`` if ``t < epoch_ns`` (sent before the current session began);
    * accepted if ``s > h`` and ``t >= t_h`` (newer); ``"stale"`` if ``s > h`` but ``t < t_h``
      (a higher number sent earlier: a previous session, or the sender's clock went back);
    * a controller restart if ``s <= h`` but ``t > t_h`` (numbers restarted, time went on):
      accepted as a new session if ``accept_restart``, else ``"restart_refused"``;
    * ``"stale"`` if ``h - s >= window`` or ``t_h - t > max_lateness_ns``;
    * ``"replayed"`` if ``s`` was already accepted; accepted otherwise.

    :meth:`check` does not change the state; :meth:`commit` does, and the decoder calls it only
    for authenticated, fully valid packets, so a forged packet cannot move the window.

    Parameters
    ----------
    window : int
        Width of the sequence window, >= 1 (default 1024: 20 s of commands at 50 Hz).
    accept_restart : bool
        Whether a sequence restart with a later send time opens a new session.
    max_lateness_s : float or None
        A packet sent more than this before the newest accepted one is stale; None disables.
    """

    def __init__(self, window: int = DEFAULT_WINDOW, accept_restart: bool = True,
                 max_lateness_s: float | None = DEFAULT_MAX_LATENESS_S) -> None:
        self.window = _int_param("window", window, 1, 1 << 20)
        if not isinstance(accept_restart, (bool, np.bool_)):
            raise ConfigError(f"'accept_restart' must be a bool, got {accept_restart!r}")
        self.max_lateness_ns = None if max_lateness_s is None \
            else round(_float_param("max_lateness_s", max_lateness_s) * 1e9)
        self.accept_restart = bool(accept_restart)
        self._mask = (1 << self.window) - 1
        self.restarts = 0
        self.reset()

    def reset(self) -> None:
        """Forget every accepted packet (the next valid packet opens a session)."""
        self.highest: int | None = None
        self.highest_ns = 0
        self.epoch_ns = 0
        self._bitmap = 0

    def check(self, seq: int, sent_ns: int) -> str:
        """Verdict for a packet: ``"accept"``, ``"restart"``, ``"replayed"``, ``"stale"`` or
        ``"restart_refused"``. Does not change the state."""
        h = self.highest
        if h is None:
            return ACCEPT
        if sent_ns < self.epoch_ns:
            return "stale"
        if seq > h:
            return ACCEPT if sent_ns >= self.highest_ns else "stale"
        if sent_ns > self.highest_ns:
            return RESTART if self.accept_restart else "restart_refused"
        diff = h - seq
        if diff >= self.window:
            return "stale"
        if self.max_lateness_ns is not None and self.highest_ns - sent_ns > self.max_lateness_ns:
            return "stale"
        if (self._bitmap >> diff) & 1:
            return "replayed"
        return ACCEPT

    def commit(self, seq: int, sent_ns: int, verdict: str) -> None:
        """Record an accepted packet; ``verdict`` is what :meth:`check` returned for it."""
        h = self.highest
        if h is None or verdict == RESTART:
            if verdict == RESTART:
                self.restarts += 1
            self.highest, self.highest_ns, self.epoch_ns, self._bitmap = seq, sent_ns, sent_ns, 1
        elif seq > h:
            shift = seq - h
            self._bitmap = ((self._bitmap << shift) | 1) & self._mask if shift < self.window else 1
            self.highest, self.highest_ns = seq, sent_ns
        else:
            self._bitmap |= 1 << (h - seq)

    def seen(self, seq: int) -> bool:
        """Whether ``seq`` is inside the window and was accepted."""
        h = self.highest
        if h is None or not 0 <= h - seq < self.window:
            return False
        return bool((self._bitmap >> (h - seq)) & 1)


# ---------------------------------------------------------------------------------- decoder
def _limits_pair(limits, d: int):
    if limits is None:
        return None
    if hasattr(limits, "lower") and hasattr(limits, "upper"):
        lower, upper = limits.lower, limits.upper
    else:
        try:
            lower, upper = limits
        except (TypeError, ValueError):
            raise ConfigError("'limits' must be a (lower, upper) pair of arrays of shape "
                              f"({d},) or a Robot, got {limits!r}") from None
    lower = np.array(lower, dtype=np.float64, ndmin=1)
    upper = np.array(upper, dtype=np.float64, ndmin=1)
    if lower.shape != (d,) or upper.shape != (d,):
        raise ConfigError(f"'limits' must be arrays of shape ({d},), got {lower.shape} "
                          f"and {upper.shape}")
    if np.isnan(lower).any() or np.isnan(upper).any() or np.any(lower > upper):
        raise ConfigError(f"'limits' must satisfy lower <= upper without NaN, got "
                          f"lower={lower.tolist()} upper={upper.tolist()}")
    return lower, upper


class Decoder:
    """Strict datagram decoder: valid commands out, everything else counted and dropped.

    Parameters
    ----------
    joint_count : int
        d that every datagram must declare, 1..MAX_JOINTS.
    key : bytes, optional
        HMAC-SHA256 key (see :func:`load_key`).
    limits : (lower, upper) pair of arrays of shape (d,), or a Robot, optional
        Joint position limits that joint and forecast values must respect (``load_robot``'s
        ``robot.lower``/``robot.upper``; passing the Robot works too).
    require_auth : bool, optional
        Reject untagged datagrams; defaults to ``key is not None``. True needs a key.
    tolerance : float
        Slack added on both sides of every limit, >= 0 (default 1e-6 rad).
    gripper_limits : (float, float), optional
        Range of the gripper value; by default it only has to be finite.
    max_forecast_steps : int
        Largest k accepted, 0..MAX_FORECAST_STEPS.
    window, accept_restart, max_lateness_s
        The :class:`ReplayGuard` settings.
    max_age_s : float, optional
        Reject datagrams whose send time is farther than this from ``clock()``; only for
        senders whose clock is synchronised with the receiver's (off by default).
    clock : callable, optional
        Integer-nanosecond clock for ``max_age_s`` (default ``time.time_ns``).

    Attributes
    ----------
    accepted : int
        Datagrams returned as commands.
    rejections : dict of str to int
        Rejected datagrams per reason; every name of :data:`REJECTION_REASONS` is a key.
    guard : ReplayGuard
        The anti-replay window; ``guard.restarts`` counts accepted controller restarts.
    """

    def __init__(self, joint_count: int, key: bytes | None = None, limits=None, *,
                 require_auth: bool | None = None, tolerance: float = 1e-6,
                 gripper_limits=None, max_forecast_steps: int = MAX_FORECAST_STEPS,
                 window: int = DEFAULT_WINDOW, accept_restart: bool = True,
                 max_lateness_s: float | None = DEFAULT_MAX_LATENESS_S,
                 max_age_s: float | None = None, clock: Callable[[], int] | None = None) -> None:
        self.joint_count = d = _int_param("joint_count", joint_count, 1, MAX_JOINTS)
        self.key = _check_key(key)
        if require_auth is None:
            require_auth = self.key is not None
        if require_auth and self.key is None:
            raise ConfigError("'require_auth' is True but no 'key' was given")
        self.require_auth = bool(require_auth)
        self._mac = None if self.key is None else _hmac_sha256_pads(self.key)
        self.tolerance = tolerance = _float_param("tolerance", tolerance, allow_zero=True)
        self.limits = _limits_pair(limits, d)
        if gripper_limits is not None:
            try:
                g_lo, g_hi = (float(v) for v in gripper_limits)
            except (TypeError, ValueError):
                raise ConfigError(f"'gripper_limits' must be a (low, high) pair, "
                                  f"got {gripper_limits!r}") from None
            if math.isnan(g_lo) or math.isnan(g_hi) or g_lo > g_hi:
                raise ConfigError(f"'gripper_limits' must satisfy low <= high, "
                                  f"got {gripper_limits!r}")
            gripper_limits = (g_lo, g_hi)
        self.gripper_limits = gripper_limits
        self.max_forecast_steps = _int_param("max_forecast_steps", max_forecast_steps, 0,
                                             MAX_FORECAST_STEPS)
        self.max_age_s = max_age_s
        self._max_age_ns = None if max_age_s is None \
            else round(_float_param("max_age_s", max_age_s) * 1e9)
        self._clock = time.time_ns if clock is None else clock
        self.guard = ReplayGuard(window=window, accept_restart=accept_restart,
                                 max_lateness_s=max_lateness_s)
        self.accepted = 0
        self.rejections: dict[str, int] = dict.fromkeys(REJECTION_REASONS, 0)
        # Per-k bounds over [joints, gripper, forecast]; +-DBL_MAX stands for "no limit", so one
        # comparison pass also rejects infinities and NaN (the reason is sorted out afterwards).
        if self.limits is None:
            joint_lo, joint_hi = np.full(d, -_DBL_MAX), np.full(d, _DBL_MAX)
        else:
            joint_lo = np.maximum(self.limits[0] - tolerance, -_DBL_MAX)
            joint_hi = np.minimum(self.limits[1] + tolerance, _DBL_MAX)
        g_lo, g_hi = (-_DBL_MAX, _DBL_MAX) if gripper_limits is None \
            else (max(gripper_limits[0], -_DBL_MAX), min(gripper_limits[1], _DBL_MAX))
        self._bounds = []   # k -> (lower vector, upper vector) for the numpy path
        self._scalar = []   # k -> (struct, [(low, high), ...]) for short datagrams, or None
        for k in range(self.max_forecast_steps + 1):
            lo = np.concatenate([joint_lo, [g_lo], np.tile(joint_lo, k)])
            hi = np.concatenate([joint_hi, [g_hi], np.tile(joint_hi, k)])
            small = lo.size <= _SCALAR_MAX_VALUES
            self._bounds.append(None if small else (lo, hi))
            pairs = list(zip(lo.tolist(), hi.tolist()))
            self._scalar.append((struct.Struct(f"<{lo.size}d"), pairs) if small else None)

    def __repr__(self) -> str:
        return (f"Decoder(joint_count={self.joint_count}, authenticated={self.key is not None}, "
                f"require_auth={self.require_auth}, accepted={self.accepted}, "
                f"rejected={self.rejected})")

    @property
    def rejected(self) -> int:
        """Total rejected datagrams."""
        return sum(self.rejections.values())

    def reset_counters(self) -> None:
        """Zero ``accepted`` and every ``rejections`` entry (the replay window is kept)."""
        self.accepted = 0
        self.rejections = dict.fromkeys(REJECTION_REASONS, 0)

    def decode(self, datagram) -> Command | None:
        """Decode one datagram; never raises on bad input.

        Parameters
        ----------
        datagram : bytes-like
            One received UDP payload. Mutable buffers are copied, so the command does not
            change when the receive buffer is reused.

        Returns
        -------
        Command or None
            The command, or None when the datagram was rejected (reason counted in
            ``rejections``).
        """
        try:
            reason = self._decode(datagram)
        except Exception:  # a decoder bug must not take the agent down; counted, fuzz-tested
            reason = "internal_error"
        if reason.__class__ is str:
            self.rejections[reason] += 1
            return None
        self.accepted += 1
        return reason

    def _decode(self, data) -> Command | str:
        if data.__class__ is not bytes:
            try:
                data = memoryview(data).tobytes()
            except Exception:
                return "not_bytes"
        n = len(data)
        if n < HEADER_SIZE:
            return "too_short"
        if n > MAX_DATAGRAM_SIZE:
            return "too_long"
        magic, version, flags, d, k, reserved, seq, sent_ns = HEADER.unpack_from(data)
        if magic != MAGIC:
            return "bad_magic"
        if version != VERSION:
            return "bad_version"
        if flags & ~_KNOWN_FLAGS:
            return "bad_flags"
        if reserved:
            return "bad_reserved"
        if d != self.joint_count:
            return "bad_joint_count"
        if k > self.max_forecast_steps or (k > 0) != bool(flags & FLAG_FORECAST):
            return "bad_forecast_steps"
        count = d + 1 + k * d
        body = HEADER_SIZE + VALUE_SIZE * count
        tagged = flags & FLAG_TAG
        if n != (body + TAG_SIZE if tagged else body):
            return "bad_length"
        if tagged:
            if self.key is None:
                return "unexpected_tag"
            inner, outer = self._mac
            inner = inner.copy()
            inner.update(memoryview(data)[:body])
            outer = outer.copy()
            outer.update(inner.digest())
            if not hmac.compare_digest(outer.digest(), data[body:]):
                return "bad_tag"
        elif self.require_auth:
            return "missing_tag"
        scalar = self._scalar[k]
        if scalar is not None:  # a few values: a Python loop beats numpy's per-call overhead
            unpacked = scalar[0].unpack_from(data, HEADER_SIZE)
            for x, (low, high) in zip(unpacked, scalar[1]):
                if not low <= x <= high:
                    return "out_of_limits" if all(map(math.isfinite, unpacked)) else "non_finite"
            values = None
        else:
            values = _frombuffer(data, _F64, count, HEADER_SIZE)
            lo, hi = self._bounds[k]
            if not ((values >= lo).all() and (values <= hi).all()):
                return "out_of_limits" if np.isfinite(values).all() else "non_finite"
        if self._max_age_ns is not None and abs(self._clock() - sent_ns) > self._max_age_ns:
            return "not_fresh"
        guard = self.guard
        verdict = guard.check(seq, sent_ns)
        if verdict != ACCEPT and verdict != RESTART:
            return verdict
        guard.commit(seq, sent_ns, verdict)
        if values is None:
            values = _frombuffer(data, _F64, count, HEADER_SIZE)
        return _make_command(seq, sent_ns, values[:d], float(values[d]),
                             values[d + 1:].reshape(k, d) if k else None)
