"""PHY/MAC profiles: standard values, derived air times, overrides and validation."""

from __future__ import annotations

import pytest

from foreco.channel import IEEE80211G, IEEE80211N, PROFILES, get_profile
from foreco.errors import ConfigError


def test_standard_values():
    for profile in PROFILES.values():
        assert (profile.slot_s, profile.sifs_s, profile.difs_s) == (9e-6, 10e-6, 28e-6)
        assert (profile.cw_min, profile.cw_max, profile.retry_limit) == (15, 1023, 7)
        assert [profile.window(k) for k in range(8)] == [16, 32, 64, 128, 256, 512, 1024, 1024]


def test_air_times_round_to_whole_ofdm_symbols():
    # 802.11g, 54 Mb/s = 216 bits per 4 us symbol: 16 + 8 * 134 + 6 = 1094 bits -> 6 symbols
    assert IEEE80211G.data_s == pytest.approx(20e-6 + 6 * 4e-6)
    # ACK at 24 Mb/s = 96 bits per symbol: 16 + 112 + 6 = 134 bits -> 2 symbols
    assert IEEE80211G.ack_s == pytest.approx(20e-6 + 2 * 4e-6)
    # DIFS + data + SIFS + ACK, each frame followed by the 6 us signal extension
    assert IEEE80211G.success_s == pytest.approx(28e-6 + 50e-6 + 10e-6 + 34e-6)
    assert IEEE80211N.data_s > IEEE80211G.data_s  # longer HT preamble outweighs the rate


def test_overrides_and_lookup():
    big = IEEE80211G.replace(payload_bytes=1500)
    assert big.data_s > IEEE80211G.data_s and big.name == "802.11g"
    assert get_profile("g") is IEEE80211G and get_profile("802.11n") is IEEE80211N
    assert get_profile(big) is big


@pytest.mark.parametrize("changes, match", [({"slot_s": 0}, "slot_s"),
                                            ({"cw_min": 0}, "cw_min"),
                                            ({"cw_max": 7}, "cw_max"),
                                            ({"retry_limit": 2.5}, "retry_limit"),
                                            ({"colour": 1}, "unknown profile field")])
def test_invalid_overrides(changes, match):
    with pytest.raises(ConfigError, match=match):
        IEEE80211G.replace(**changes)


def test_unknown_profile_lists_the_valid_ones():
    with pytest.raises(ConfigError, match="802.11g"):
        get_profile("802.11ax")


def test_signal_extension_is_in_ts_and_tc_not_in_the_data():
    # 802.11g: data 44 + 6 us and ACK 28 + 6 us busy (IEEE 802.11-2020 cl. 18 aSignalExtension)
    assert IEEE80211G.signal_extension_s == 6e-6 == IEEE80211N.signal_extension_s
    bare = IEEE80211G.replace(signal_extension_s=0.0)          # a 5 GHz-like profile
    assert bare.data_s == pytest.approx(44e-6) == IEEE80211G.data_s   # what the interferer hits
    assert IEEE80211G.success_s - bare.success_s == pytest.approx(12e-6)
    assert IEEE80211G.collision_s - bare.collision_s == pytest.approx(12e-6)
    with pytest.raises(ConfigError, match="signal_extension_s"):
        IEEE80211G.replace(signal_extension_s=-1e-6)
