"""The FoReCo recovery core: deadline rule and policy, step-wise and batch."""

from foreco.recovery.core import (
    RecoveryCore,
    RecoveryCounters,
    SimulationResult,
    Status,
    simulate,
    simulate_detailed,
)

__all__ = ["RecoveryCore", "RecoveryCounters", "SimulationResult", "Status", "simulate",
           "simulate_detailed"]
