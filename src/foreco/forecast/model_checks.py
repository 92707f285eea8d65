"""What ``load_forecaster`` checks in a model file beyond its arrays: that its forecast chain
does not explode, and that the data travelling with it (the calibrated policy, the training
data's hash, the limits the data were checked against) have the right form.

The recovery layer gives the stored policy its meaning where it runs it; these checks only
make sure a damaged or hand-edited file fails at load, naming the file.
"""

from __future__ import annotations

import math
import re
from typing import TYPE_CHECKING, Any

from foreco.errors import DataError
from foreco.forecast.linear_form import companion_radius, declared_linear_form

if TYPE_CHECKING:
    from foreco.forecast.base import Forecaster

#: a model file whose one-step forecast, fed back, has a companion spectral radius above this is
#: refused: its chain grows by more than 2.7x per second at 50 Hz on its worst mode (fitted VARs
#: of smooth motion sit at 0.999 to 1.0001: positions integrate velocities)
MAX_COMPANION_RADIUS = 1.02


def check_stable(model: Forecaster, source: str) -> None:
    """Refuse a linear model whose fed-back forecast chain explodes.

    Uses the form the model declares (``_linear_form``, VAR's included); the stock models that
    declare none (Hold, MovingAverage) cannot explode.
    """
    form = None if model.online else declared_linear_form(model)
    if form is None:
        return
    radius = companion_radius(form[0], model.history_length)
    if not radius <= MAX_COMPANION_RADIUS:
        raise DataError(f"model file {source!r}: its forecast chain explodes (companion "
                        f"spectral radius {radius:.6g} > {MAX_COMPANION_RADIUS}); refit it")


def stored_policy(header: dict[str, Any], source: str) -> dict | None:
    """The calibrated policy of a model file's header (None when absent).

    Here it is data that travels with the model: a table, or a DataError naming the file. The
    recovery layer builds the policy from it where it runs it
    (:func:`foreco.recovery.policy_from_mapping` and ``check_joints`` in
    :func:`foreco.runtime.agent_config.prepare_agent`), which checks the switches and the limits.
    """
    stored = header.get("recovery_policy")
    if stored is None:
        return None
    if not isinstance(stored, dict) or not all(isinstance(k, str) for k in stored):
        raise DataError(f"model file {source!r}: 'recovery_policy' is invalid: it must be a "
                        f"table of switches or null, got {stored!r}")
    return stored


def stored_provenance(header: dict[str, Any], d: int, source: str
                      ) -> tuple[str | None, dict | None]:
    """The training data's hash and the limits of a model file's header (absent: None)."""
    digest = header.get("data_sha256")
    if digest is not None and not (isinstance(digest, str)
                                   and re.fullmatch(r"[0-9a-f]{16,64}", digest)):
        raise DataError(f"model file {source!r}: 'data_sha256' must be hex digits or null, "
                        f"got {digest!r}")
    limits = header.get("limits")
    if limits is not None:
        ok = isinstance(limits, dict) and all(
            isinstance(limits.get(k), list) and len(limits[k]) == d
            and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                    and math.isfinite(v) for v in limits[k]) for k in ("lower", "upper"))
        if not ok or any(lo >= hi for lo, hi in zip(limits["lower"], limits["upper"])):
            raise DataError(f"model file {source!r}: 'limits' must be a table with {d} finite "
                            f"'lower' below {d} 'upper' values, or null, got {limits!r}")
    return digest, limits

