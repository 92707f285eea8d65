"""The wire format of :mod:`foreco.runtime.protocol`: constants, :class:`Command`, :func:`encode`,
:func:`peek` and key loading (the sending side; the receiving side, :class:`Decoder` and
:class:`ReplayGuard`, is :mod:`foreco.runtime.decoder`). ``docs/protocol.md`` has the layout
table, the rules and the threat model; :mod:`foreco.runtime.protocol` re-exports every name."""

from __future__ import annotations

import hashlib
import hmac
import math
import os
import re
import struct
from dataclasses import dataclass

import numpy as np

from foreco.errors import ConfigError, ProtocolError

__all__ = [
    "Command", "DEFAULT_MAX_LATENESS_S", "DEFAULT_WINDOW", "FLAG_FORECAST", "FLAG_TAG",
    "HEADER_SIZE", "MAGIC", "MAX_DATAGRAM_SIZE", "MAX_FORECAST_STEPS", "MAX_JOINTS",
    "MIN_KEY_SIZE", "REJECTION_REASONS", "SAFE_UDP_PAYLOAD", "TAG_SIZE", "VERSION",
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
