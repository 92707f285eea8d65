"""PHY/MAC profiles of IEEE 802.11 at 2.4 GHz, as frozen dataclasses.

Sources: IEEE Std 802.11-2016, clause 18 (ERP-OFDM, 802.11g) and clause 19 (HT, 802.11n):
slot 9 us (short slot), SIFS 10 us, DIFS = SIFS + 2 * slot = 28 us, CWmin 15, CWmax 1023,
short retry limit 7 (dot11ShortRetryLimit). OFDM PHY preamble + SIGNAL: 20 us (legacy, 11g);
HT mixed-format preamble: 36 us for one spatial stream (11n). MAC header 34 bytes (24 header +
2 QoS control + 4 HT control + 4 FCS), ACK frame 14 bytes sent at the basic rate (24 Mb/s in 11g, with
the same legacy preamble). Payload: a command of 6 joints + gripper as float64, sequence
number and send time, plus UDP/IP/LLC headers: about 100 bytes; override it for your frames.

Signal extension: every OFDM frame sent in the 2.4 GHz band (ERP-OFDM, and HT frames at
2.4 GHz) is followed by ``aSignalExtension`` = 6 us of no transmission, during which the medium
stays busy (IEEE 802.11-2020 clause 18, ERP: aSignalExtension in the ERP characteristics;
clause 19, HT: aSignalExtension 6 us in the 2.4 GHz band, 0 us at 5 GHz). It is
``signal_extension_s`` (6 us for both profiles here, both 2.4 GHz; 0 for a 5 GHz profile), added
once after the data frame and once after the ACK in ``T_s`` and ``T_c`` (data 50 us, ACK 34 us
busy for 802.11g, as ns-3 gives); it is not part of ``data_s``, the signal that the interferer
can destroy. Both built-in profiles carry it (since issue 15: model revision 2); a 5 GHz
profile would take ``profile.replace(signal_extension_s=0.0)``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from foreco.errors import ConfigError


@dataclass(frozen=True)
class PhyProfile:
    """Timing of one IEEE 802.11 PHY/MAC; every field can be overridden with :meth:`replace`.

    Attributes
    ----------
    name : str
    slot_s, sifs_s, difs_s : float
        Backoff slot, SIFS and DIFS in seconds.
    cw_min, cw_max : int
        Contention window bounds (windows are cw + 1 slots).
    retry_limit : int
        Attempts per frame before it is dropped.
    preamble_s : float
        PHY preamble and header time of a data frame.
    ack_preamble_s : float
        PHY preamble and header time of the ACK.
    data_rate_bps, basic_rate_bps : float
        Rate of data frames and of the ACK.
    mac_header_bytes, payload_bytes, ack_bytes : int
    signal_extension_s : float
        Silent time after every data frame and ACK during which the medium is busy (the
        2.4 GHz OFDM signal extension, 6 us; 0 at 5 GHz). Counts in ``T_s``/``T_c``, not in
        ``data_s``.
    """

    name: str
    slot_s: float = 9e-6
    sifs_s: float = 10e-6
    difs_s: float = 28e-6
    cw_min: int = 15
    cw_max: int = 1023
    retry_limit: int = 7
    preamble_s: float = 20e-6
    ack_preamble_s: float = 20e-6
    data_rate_bps: float = 54e6
    basic_rate_bps: float = 24e6
    mac_header_bytes: int = 34
    payload_bytes: int = 100
    ack_bytes: int = 14
    signal_extension_s: float = 0.0   # the built-in 2.4 GHz profiles set the standard's 6e-6

    def __post_init__(self) -> None:
        for name in ("slot_s", "sifs_s", "difs_s", "preamble_s", "ack_preamble_s",
                     "data_rate_bps", "basic_rate_bps"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"profile {self.name!r}: '{name}' must be a number > 0, "
                                  f"got {value!r}")
        for name in ("cw_min", "cw_max", "retry_limit", "mac_header_bytes", "payload_bytes",
                     "ack_bytes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"profile {self.name!r}: '{name}' must be an int >= 1, "
                                  f"got {value!r}")
        ext = self.signal_extension_s
        if isinstance(ext, bool) or not isinstance(ext, (int, float)) or not math.isfinite(ext) \
                or ext < 0:
            raise ConfigError(f"profile {self.name!r}: 'signal_extension_s' must be a number "
                              f">= 0, got {ext!r}")
        if self.cw_max < self.cw_min:
            raise ConfigError(f"profile {self.name!r}: 'cw_max' ({self.cw_max}) must be >= "
                              f"'cw_min' ({self.cw_min})")

    # -- derived times ----------------------------------------------------------------
    @property
    def data_s(self) -> float:
        """Air time of a data frame: preamble + OFDM symbols of the (MAC header + payload)."""
        return self.preamble_s + _ofdm_payload_s(self.mac_header_bytes + self.payload_bytes,
                                                 self.data_rate_bps)

    @property
    def ack_s(self) -> float:
        """Air time of the ACK."""
        return self.ack_preamble_s + _ofdm_payload_s(self.ack_bytes, self.basic_rate_bps)

    @property
    def success_s(self) -> float:
        """T_s: medium busy time of a successful exchange (DIFS + data + ext + SIFS + ACK +
        ext, ext the signal extension)."""
        return (self.difs_s + self.data_s + self.sifs_s + self.ack_s
                + 2 * self.signal_extension_s)

    @property
    def collision_s(self) -> float:
        """T_c: medium busy time of a failed exchange (the sender waits the ACK's time)."""
        return (self.difs_s + self.data_s + self.sifs_s + self.ack_s
                + 2 * self.signal_extension_s)

    def window(self, stage: int) -> int:
        """Contention window W_k (number of backoff values) of stage k."""
        return min(2 ** stage * (self.cw_min + 1), self.cw_max + 1)

    def replace(self, **changes: Any) -> "PhyProfile":
        """A copy with some fields changed (validated)."""
        unknown = sorted(set(changes) - {f.name for f in dataclasses.fields(self)})
        if unknown:
            raise ConfigError(f"unknown profile field(s) {unknown}")
        return dataclasses.replace(self, **changes)


_OFDM_SYMBOL_S = 4e-6
_SERVICE_TAIL_BITS = 16 + 6


def _ofdm_payload_s(n_bytes: int, rate_bps: float) -> float:
    """OFDM data time: SERVICE + PSDU + tail bits, rounded up to whole 4 us symbols."""
    bits_per_symbol = rate_bps * _OFDM_SYMBOL_S
    return _OFDM_SYMBOL_S * math.ceil((_SERVICE_TAIL_BITS + 8 * n_bytes) / bits_per_symbol - 1e-9)


#: 802.11g (ERP-OFDM), 54 Mb/s data, 24 Mb/s ACK, legacy 20 us preamble, 6 us signal extension.
IEEE80211G = PhyProfile(name="802.11g", signal_extension_s=6e-6)
#: 802.11n (HT mixed format, 1 spatial stream, 20 MHz, MCS 7 long GI: 65 Mb/s), 36 us preamble;
#: the ACK goes in legacy format at 24 Mb/s.
IEEE80211N = PhyProfile(name="802.11n", preamble_s=36e-6, data_rate_bps=65e6,
                        signal_extension_s=6e-6)

PROFILES: dict[str, PhyProfile] = {p.name: p for p in (IEEE80211G, IEEE80211N)}


def get_profile(name_or_profile: "str | PhyProfile") -> PhyProfile:
    """A profile by name (``"802.11g"``, ``"802.11n"``, also ``"g"``/``"n"``) or as given."""
    if isinstance(name_or_profile, PhyProfile):
        return name_or_profile
    key = str(name_or_profile)
    aliases = {"g": "802.11g", "n": "802.11n", "11g": "802.11g", "11n": "802.11n"}
    key = aliases.get(key.lower(), key)
    if key not in PROFILES:
        raise ConfigError(f"unknown 802.11 profile {name_or_profile!r}; choose one of "
                          f"{sorted(PROFILES)}")
    return PROFILES[key]
