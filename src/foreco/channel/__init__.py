"""Channels: loss processes, IEEE 802.11 profiles, the 802.11 model under interference,
its Monte Carlo check, the access-point queue and recorded delay traces."""

from foreco.channel.losses import burst_losses, gilbert_elliott, independent_losses

__all__ = ["burst_losses", "gilbert_elliott", "independent_losses"]

from foreco.channel.profiles import IEEE80211G, IEEE80211N, PROFILES, PhyProfile, get_profile

__all__ += ["IEEE80211G", "IEEE80211N", "PROFILES", "PhyProfile", "get_profile"]

from foreco.channel.trace import (DelayTrace, load_delay_trace, read_trace_manifest,
                                  trace_delays, write_trace_manifest)

__all__ += ["DelayTrace", "load_delay_trace", "read_trace_manifest", "trace_delays",
            "write_trace_manifest"]

from foreco.channel.queue import (
    ServiceMixture,
    ciw_command_delays,
    command_delays,
    queue_delays,
    sample_service,
)

__all__ += ["ServiceMixture", "ciw_command_delays", "command_delays", "queue_delays",
            "sample_service"]

from foreco.channel.ieee80211 import (
    CapacityError,
    ConvergenceError,
    Ieee80211Solution,
    ieee80211_model,
    saturated_collision_probability,
)

__all__ += ["CapacityError", "ConvergenceError", "Ieee80211Solution", "ieee80211_model",
            "saturated_collision_probability"]
