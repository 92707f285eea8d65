"""Channels: loss processes (and, later, the IEEE 802.11 model and access-point queue)."""

from foreco.channel.losses import burst_losses, gilbert_elliott, independent_losses

__all__ = ["burst_losses", "gilbert_elliott", "independent_losses"]
