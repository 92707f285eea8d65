"""Policy variants: a fitted forecaster plus the recovery policy switches it runs with.

The experiments compare variants by label, ``"<model>[+switch...]"`` (see
:func:`foreco.recovery.policy.parse_variant`): ``"var"`` is the paper's FoReCo, ``"hold"`` the
stock robot, ``"var+fade+limits+rejoin"`` VAR with three switches on. A plain forecaster is
the variant with every switch off.

The ``limits`` and ``rejoin`` switches enforce one :class:`~foreco.recovery.policy.JointLimits`
per set of variants: the robot's (any URDF, see :func:`foreco.robot.load_robot`), from the
operator's recording when one is given (:func:`variant_limits`); experiments count limit
violations against the same limits.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from foreco.errors import ConfigError
from foreco.forecast.base import Forecaster
from foreco.recovery.core import SimulationResult, simulate_detailed
from foreco.recovery.policy import JointLimits, RecoveryPolicy, parse_variant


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


def variant_limits(robot: Any = "niryo_one", *, limits: JointLimits | None = None,
                   data: Any = None, margin: float = 1.25) -> JointLimits:
    """The joint limits a set of variants enforces, and that violations are counted against.

    Parameters
    ----------
    robot : str, os.PathLike or Robot
        A bundled model name, a URDF path or a loaded :class:`foreco.robot.Robot`.
    limits : JointLimits, optional
        Use these.
    data : Trajectory or sequence of Trajectory, optional
        Otherwise, the operator's recording in the robot's joints (apply its joint map
        first: ``robot.map_recording(segments)``): :meth:`JointLimits.for_data` with
        ``margin``, never below what the operator did.
    margin : float
        See :meth:`JointLimits.for_data`.

    Returns
    -------
    JointLimits
        ``limits``; else the data's; else the robot's URDF limits with 5 rad/s^2
        (:meth:`JointLimits.from_robot`).
    """
    if limits is not None:
        if not isinstance(limits, JointLimits):
            raise ConfigError(f"'limits' must be a JointLimits, got {limits!r}")
        return limits
    if data is not None:
        return JointLimits.for_data(robot, data, margin)
    return JointLimits.from_robot(robot)


def build_variants(labels: tuple[str, ...], fit_model: Callable[[str], Forecaster],
                   robot: Any = "niryo_one",
                   options: Mapping[str, Any] | None = None, *,
                   limits: JointLimits | None = None, data: Any = None,
                   margin: float = 1.25, validation: Any = None) -> dict[str, Variant]:
    """Variants for ``labels``; each distinct model is fitted once by ``fit_model(name)``.

    Parameters
    ----------
    labels : tuple of str
        ``"<model>[+switch...]"`` (see :func:`foreco.recovery.policy.parse_variant`).
    fit_model : callable
        ``fit_model(name) -> fitted Forecaster``.
    robot : str, os.PathLike or Robot
        Whose limits the ``limits`` and ``rejoin`` switches enforce: a bundled model name, a
        URDF path or a :class:`foreco.robot.Robot`.
    options : mapping, optional
        Per-switch options (``{"fade": {"after": 5}, "limits": {"acceleration": 8.0}}``);
        ``options["limits"]`` may also be a :class:`JointLimits`.
    limits, data, margin
        The base limits, as :func:`variant_limits` resolves them (explicit limits, else
        limits from the recording ``data``). Without either, the switches use the robot's URDF
        limits with 5 rad/s^2, as before.

    Returns
    -------
    dict of str to Variant
    """
    base = None if limits is None and data is None else \
        variant_limits(robot, limits=limits, data=data, margin=margin)
    parsed = {label: parse_variant(label, robot, options, base) for label in labels}
    fitted = {model: fit_model(model) for model in dict.fromkeys(m for m, _ in parsed.values())}
    out = {}
    for label, (model, policy) in parsed.items():
        if policy.pending:
            policy = _calibrated(label, fitted[model], validation, robot, options, base)
        out[label] = Variant(fitted[model], policy)
    return out


def _calibrated(label: str, forecaster: Forecaster, validation: Any, robot: Any,
                options: Mapping[str, Any] | None, base: JointLimits | None) -> RecoveryPolicy:
    """The calibrated policy of an ``auto`` label, with the set's limits."""
    from foreco.recovery.calibrate import calibrate

    if validation is None:
        raise ConfigError(f"variant {label!r} asks for a calibrated policy ('auto') but no "
                          "validation data was given")
    model = label.split("+", 1)[0]
    limits = parse_variant(f"{model}+limits", robot, options, base)[1].limits
    return calibrate(forecaster, validation, robot=robot, limits=limits)


def calibration_split(train: Any, share: float = 0.2) -> list[Any]:
    """The validation data an ``auto`` variant is calibrated on: the last ``share`` of the
    training recording (whole segments where it has several; see
    :func:`foreco.data.recording.split_segments`). The test data stays unseen."""
    from foreco.data.recording import split_segments

    return split_segments(train, 1.0 - share)[1]


def limit_violations(executed: np.ndarray, start: np.ndarray, policy_limits: Any,
                     period_s: float, tol: float = 1e-9) -> int:
    """Slots whose command breaks a joint position, velocity or acceleration limit (finite
    differences at the command period, the arm resting at ``start`` before slot 0)."""
    return path_violations(np.vstack([start, start, executed]), policy_limits, period_s, tol)


def path_violations(path: np.ndarray, policy_limits: Any, period_s: float,
                    tol: float = 1e-9) -> int:
    """Slots of ``path[2:]`` outside the position, velocity or acceleration limits (finite
    differences at the period, from the two commands ``path[:2]`` before them)."""
    return int(np.count_nonzero(violation_flags(path, policy_limits, period_s, tol)))


def violation_flags(path: np.ndarray, policy_limits: Any, period_s: float,
                    tol: float = 1e-9, at: np.ndarray | None = None) -> np.ndarray:
    """Per slot of ``path[2:]``: outside a limit (see :func:`path_violations`); only the
    slots ``at`` (indices into ``path[2:]``) when given."""
    lower, upper, vmax, amax = policy_limits.arrays()
    s = np.arange(len(path) - 2) if at is None else np.asarray(at)
    x0, x1, x2 = path[s + 2], path[s + 1], path[s]
    with np.errstate(invalid="ignore", over="ignore"):   # a diverged chain: inf - inf
        bad = np.any((x0 < lower - tol) | (x0 > upper + tol), axis=1)
        bad |= np.any(np.abs(x0 - x1) > vmax * period_s + tol, axis=1)
        bad |= np.any(np.abs((x0 - x1) - (x1 - x2)) > amax * period_s ** 2 + tol, axis=1)
        bad |= ~np.all(np.isfinite(x0), axis=1)
    return bad


class ViolationCounter:
    """:func:`limit_violations` of many executed streams against one sent stream, computed
    only where an executed stream differs from the sent one (and the two slots after, whose
    finite differences read it): the sent stream's own flags are computed once."""

    def __init__(self, sent: np.ndarray, start: np.ndarray, policy_limits: Any,
                 period_s: float, tol: float = 1e-9) -> None:
        self.sent, self.start = sent, np.asarray(start, dtype=np.float64)
        self.limits, self.period_s, self.tol = policy_limits, float(period_s), tol
        self.flags = violation_flags(np.vstack([self.start, self.start, sent]),
                                     policy_limits, period_s, tol)
        self.base = int(np.count_nonzero(self.flags))

    def __call__(self, executed: np.ndarray) -> int:
        changed = np.any(executed != self.sent, axis=1)
        if not changed.any():
            return self.base
        affected = changed.copy()           # a slot's differences read the two before it
        affected[1:] |= changed[:-1]
        affected[2:] |= changed[:-2]
        at = np.flatnonzero(affected)
        path = np.vstack([self.start, self.start, executed])
        new = violation_flags(path, self.limits, self.period_s, self.tol, at=at)
        return self.base - int(np.count_nonzero(self.flags[at])) + int(np.count_nonzero(new))
