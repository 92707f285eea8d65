"""The FoReCo recovery core: deadline rule and policy, step-wise and batch."""

from foreco.recovery.core import (
    RecoveryCore,
    SimulationResult,
    arrival_slots,
    simulate,
    simulate_detailed,
)
from foreco.recovery.envelope import Envelope, operator_envelope
from foreco.recovery.policy import (
    Fade,
    JointLimits,
    Piggyback,
    RecoveryPolicy,
    Rejoin,
    parse_variant,
    policy_from_mapping,
)
from foreco.recovery.stream import RecoveryCounters, RecoveryStream, Status

__all__ = ["Envelope", "Fade", "JointLimits", "Piggyback", "RecoveryCore", "RecoveryCounters",
           "RecoveryPolicy", "RecoveryStream", "Rejoin", "SimulationResult", "Status",
           "arrival_slots", "operator_envelope", "parse_variant", "policy_from_mapping",
           "simulate", "simulate_detailed"]
