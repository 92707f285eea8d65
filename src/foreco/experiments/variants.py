"""Policy variants: a fitted forecaster plus the recovery policy switches it runs with.

The experiments compare variants by label, ``"<model>[+switch...]"`` (see
:func:`foreco.recovery.policy.parse_variant`): ``"var"`` is the paper's FoReCo, ``"hold"`` the
stock robot, ``"var+fade+limits+rejoin"`` VAR with three switches on. A plain forecaster is
the variant with every switch off.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from foreco.forecast.base import Forecaster
from foreco.recovery.core import SimulationResult, simulate_detailed
from foreco.recovery.policy import RecoveryPolicy, parse_variant


@dataclass(frozen=True)
class Variant:
    """A fitted forecaster and its policy."""

    forecaster: Forecaster
    policy: RecoveryPolicy = field(default_factory=RecoveryPolicy)

    def simulate(self, q: np.ndarray, delays_s: np.ndarray, deadline_s: float,
                 period_s: float, initial: np.ndarray | None = None) -> SimulationResult:
        """Run the recovery rule of this variant over one command stream."""
        return simulate_detailed(q, delays_s, self.forecaster, deadline_s, initial,
                                 policy=self.policy, period_s=period_s)


def as_variant(item: Forecaster | Variant) -> Variant:
    """A plain forecaster is the variant with every switch off."""
    return item if isinstance(item, Variant) else Variant(item)


def build_variants(labels: tuple[str, ...], fit_model: Callable[[str], Forecaster],
                   robot: Any = "niryo_one",
                   options: Mapping[str, Any] | None = None) -> dict[str, Variant]:
    """Variants for ``labels``; each distinct model is fitted once by ``fit_model(name)``."""
    parsed = {label: parse_variant(label, robot, options) for label in labels}
    fitted = {model: fit_model(model) for model in dict.fromkeys(m for m, _ in parsed.values())}
    return {label: Variant(fitted[model], policy) for label, (model, policy) in parsed.items()}


def limit_violations(executed: np.ndarray, start: np.ndarray, policy_limits: Any,
                     period_s: float, tol: float = 1e-9) -> int:
    """Slots whose command breaks a joint position, velocity or acceleration limit (finite
    differences at the command period, the arm resting at ``start`` before slot 0)."""
    lower, upper, vmax, amax = policy_limits.arrays()
    path = np.vstack([start, start, executed])
    bad = np.any((path[2:] < lower - tol) | (path[2:] > upper + tol), axis=1)
    bad |= np.any(np.abs(np.diff(path, axis=0))[1:] > vmax * period_s + tol, axis=1)
    bad |= np.any(np.abs(np.diff(path, 2, axis=0)) > amax * period_s ** 2 + tol, axis=1)
    return int(np.count_nonzero(bad))
