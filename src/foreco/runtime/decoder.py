"""The receiving side of the wire protocol (:mod:`foreco.runtime.protocol`): :class:`ReplayGuard`,
the anti-replay window advanced only by fully valid packets, and :class:`Decoder`, whose
``decode`` is the hot path (it never raises on bad input: it returns ``None`` and counts the
reason in ``Decoder.rejections``, names in :data:`~foreco.runtime.wire.REJECTION_REASONS`)."""

from __future__ import annotations

import hmac
import math
import struct
import time
from typing import Callable

import numpy as np

from foreco.errors import ConfigError
from foreco.runtime.wire import (_DBL_MAX, _F64, _KNOWN_FLAGS, _SCALAR_MAX_VALUES,
                                 DEFAULT_MAX_LATENESS_S, DEFAULT_WINDOW, FLAG_FORECAST, FLAG_TAG,
                                 HEADER, HEADER_SIZE, MAGIC, MAX_DATAGRAM_SIZE,
                                 MAX_FORECAST_STEPS, MAX_JOINTS, REJECTION_REASONS, TAG_SIZE,
                                 VALUE_SIZE, VERSION, Command, _check_key, _float_param,
                                 _frombuffer, _hmac_sha256_pads, _int_param, _make_command)

__all__ = ["ACCEPT", "RESTART", "Decoder", "ReplayGuard"]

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
