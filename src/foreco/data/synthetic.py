"""Synthetic joystick operators: the built-in default dataset.

The FoReCo paper trains and tests its forecasters on joint states recorded from a Niryo One
arm while an experienced and an inexperienced operator repeated a joystick pick-and-place
about 100 times (187,109 commands each, one every 20 ms, recorded under ideal network
conditions). Those recordings are not redistributable, so :func:`synthetic_operator` generates
a stand-in with the same structure.

Model
-----
1. **Task.** Every cycle picks a cube at a pick spot and places it at a place spot, in joint
   space: approach (base ``joint_1`` swings to the pick spot while shoulder ``joint_2`` and
   elbow ``joint_3`` reach the above-pick pose), descend, close the gripper, lift, carry
   (``joint_1`` to the place spot), descend, open the gripper, lift, return home and rest. The
   reach and the descent are carried by ``joint_1`` .. ``joint_3`` alone; the wrist keeps
   its home orientation, as in a real Niryo One joystick log where joints 5 and 6 barely move.
   Now and then (``OperatorProfile.wrist_adjust_prob``) the operator adjusts the orientation
   by one or two jog steps of ``joint_4``, less often of ``joint_5`` or ``joint_6``; the wrist
   goes back home with the rest of the arm. The spots vary from cycle to cycle
   (``OperatorProfile.spot_sd_rad``).
2. **Jog interface.** While an axis of the stick is held the interface sends one command every
   ``jog_interval_s`` (0.15 s on the real arm) that moves that joint by ``offset_rad``. The
   operator reaches a target by counting steps, so the commanded set-point lives on a lattice
   ``home + k * offset_rad`` that is kept 0.08 rad inside the joint limits.
3. **Operator.** An :class:`OperatorProfile` decides how moves are executed: up to
   ``max_axes`` joints held at once (the experienced operator moves several, the inexperienced
   one a single axis at a time), overshooting a target by a few steps and jogging back
   (``overshoot_prob``), and log-normal pauses between moves, after the gripper toggles and at
   home at the end of a cycle (up to 17 s, as in the real log).
4. **Arm.** The controller interpolates linearly between successive jog goals (each step is
   spread over one jog interval, so a held stick gives constant velocity), and every joint
   tracks that reference through a rate- and acceleration-limited filter running at
   ``period_s``: the desired velocity is ``sign(e) * min(v_max, |e| / tracking_time_s,
   sqrt(2 * 0.8 * a_max * |e|))`` for tracking error ``e`` (the square-root term brakes in time,
   with 20 % of a_max to spare) and the velocity moves towards it by at most ``a_max * period_s`` per
   step. The recorded stream is the filter output sampled every ``period_s``; by construction
   ``|dq| <= v_max * period_s`` and ``|d^2 q| <= a_max * period_s**2`` on every step (up to
   rounding). The stream is not clipped to the joint limits; they hold because the set-point
   stays 0.08 rad inside them and the filter overshoots the range of its set-point by less
   than ``a_max * period_s**2`` (a few mrad; the tests check both over a wide range of arm
   limits). Should some choice of arm limits ever break that, the generator raises a
   ConfigError rather than return (or silently clip) a stream outside the limits.

The filter is exact-stateful but fast: the reference is split at rests where the filter
provably settled (exactly, thanks to a dead-beat final step), and the independent pieces run
side by side as one vectorised loop over time. The result is bitwise identical to running the
filter sequentially over the whole stream.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any, Mapping

import numpy as np

from foreco.data._show import positive_number, show
from foreco.data.trajectory import Trajectory
from foreco.errors import ConfigError

__all__ = [
    "GENERATOR_VERSION",
    "NIRYO_ONE_LIMITS",
    "NIRYO_ONE_JOINT_NAMES",
    "OperatorProfile",
    "PROFILES",
    "OPERATOR_PROFILES",
    "profile_with",
    "synthetic_operator",
    "track_reference",
]

GENERATOR_VERSION = "synthetic_operator/2"

#: Niryo One joint limits in radians, ``(lower, upper)``, each of shape (6,).
NIRYO_ONE_LIMITS: tuple[np.ndarray, np.ndarray] = (
    np.array([-3.05433, -1.570796, -1.401, -2.61799, -2.26893, -2.57]),
    np.array([3.05433, 0.628319, 0.994838, 2.61799, 2.26893, 2.57]),
)
for _bound in NIRYO_ONE_LIMITS:
    _bound.setflags(write=False)

NIRYO_ONE_JOINT_NAMES = tuple(f"joint_{k}" for k in range(1, 7))

# Task geometry in joint space (rad). The set-point never gets closer than this to a limit.
_LIMIT_MARGIN_RAD = 0.08
_HOME = np.array([0.0, 0.0, -0.6, 0.0, -0.9, 0.0])
_PICK_J1, _PLACE_J1 = 0.7, -0.7
_ABOVE = np.array([0.10, -0.50])                 # joints 2, 3 above a cube
_DOWN = np.array([0.28, 0.12])                   # added to _ABOVE when descending
_BRAKE_FRACTION = 0.8                              # braking uses 80 % of a_max
_MIN_SETTLE_S = 0.3                                # rests shorter than this never split the filter


@dataclass(frozen=True)
class OperatorProfile:
    """How a joystick operator executes the pick-and-place task.

    Parameters
    ----------
    name : str
        Label stored in the trajectory metadata.
    max_axes : int
        Most joints held at the same time (1 = one axis at a time).
    axis_stagger_ticks : int
        Joints of one simultaneous move start up to this many jog ticks apart.
    pause_median_s, pause_sigma : float
        Log-normal pause after each move (a phase of the task, e.g. "descend"): median (s) and
        sigma of its logarithm.
    axis_pause_median_s : float
        Median pause (s) when switching to the next axis (or reversing after an overshoot)
        inside one move; log-normal with the same sigma.
    pause_max_s : float
        Longest pause (s); every pause is clipped to it.
    grip_pause_s : float
        Extra wait (s) after the gripper toggles.
    rest_median_s : float
        Median rest (s) at home at the end of each cycle (log-normal, same sigma).
    overshoot_prob : float in [0, 1]
        Probability that a single-joint jog overshoots its target and is corrected.
    overshoot_max_steps : int
        Largest overshoot, in jog steps (uniform in ``1 .. overshoot_max_steps``).
    spot_sd_rad : float
        Standard deviation (rad) of the pick and place spots from cycle to cycle.
    wrist_adjust_prob : float in [0, 1]
        Probability per cycle of a one- or two-step ``joint_4`` adjustment; ``joint_5`` (one or
        two steps) and ``joint_6`` (one step) are each adjusted with half this probability.
    """

    name: str
    max_axes: int
    axis_stagger_ticks: int
    pause_median_s: float
    axis_pause_median_s: float
    pause_sigma: float
    pause_max_s: float
    grip_pause_s: float
    rest_median_s: float
    overshoot_prob: float
    overshoot_max_steps: int
    spot_sd_rad: float
    wrist_adjust_prob: float

    def __post_init__(self) -> None:
        for name in ("max_axes", "overshoot_max_steps"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ConfigError(f"OperatorProfile '{name}' must be an int >= 1, got {show(value)}")
        if not isinstance(self.axis_stagger_ticks, (int, np.integer)) or self.axis_stagger_ticks < 0:
            raise ConfigError(
                f"OperatorProfile 'axis_stagger_ticks' must be an int >= 0, got {show(self.axis_stagger_ticks)}"
            )
        for name in ("pause_median_s", "axis_pause_median_s", "pause_max_s", "rest_median_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"OperatorProfile '{name}' must be a finite number > 0, got {show(value)}")
        for name in ("pause_sigma", "grip_pause_s", "spot_sd_rad"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"OperatorProfile '{name}' must be a finite number >= 0, got {show(value)}")
        for name in ("overshoot_prob", "wrist_adjust_prob"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
                raise ConfigError(f"OperatorProfile '{name}' must be in [0, 1], got {show(value)}")

    def as_dict(self) -> dict[str, Any]:
        """The knobs as a plain dict (for metadata)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


PROFILES: Mapping[str, OperatorProfile] = {
    "experienced": OperatorProfile(
        name="experienced", max_axes=3, axis_stagger_ticks=1,
        pause_median_s=0.5, axis_pause_median_s=0.2, pause_sigma=0.4, pause_max_s=5.0, grip_pause_s=0.6,
        rest_median_s=2.5, overshoot_prob=0.05, overshoot_max_steps=1,
        spot_sd_rad=0.03, wrist_adjust_prob=0.2,
    ),
    "inexperienced": OperatorProfile(
        name="inexperienced", max_axes=1, axis_stagger_ticks=0,
        pause_median_s=1.0, axis_pause_median_s=0.25, pause_sigma=0.7, pause_max_s=17.0, grip_pause_s=1.2,
        rest_median_s=3.5, overshoot_prob=0.35, overshoot_max_steps=2,
        spot_sd_rad=0.10, wrist_adjust_prob=0.4,
    ),
}
OPERATOR_PROFILES = PROFILES


def _resolve_profile(profile: str | OperatorProfile) -> OperatorProfile:
    if isinstance(profile, OperatorProfile):
        return profile
    if isinstance(profile, str) and profile in PROFILES:
        return PROFILES[profile]
    raise ConfigError(
        f"'profile' must be one of {sorted(PROFILES)} or an OperatorProfile, got {show(profile)}"
    )


def _positive(value: Any, name: str) -> float:
    return positive_number(value, name)


def _per_joint(value: Any, name: str, d: int) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"'{name}' must be a number > 0 or {d} numbers > 0, got {show(value)}") from None
    if array.ndim == 0:
        array = np.full(d, float(array))
    if array.shape != (d,) or not np.all(np.isfinite(array)) or np.any(array <= 0):
        raise ConfigError(f"'{name}' must be a number > 0 or {d} numbers > 0, got {show(value)}")
    return np.array(array, dtype=np.float64)


# -- event planning -------------------------------------------------------------------------
class _Planner:
    """Plans jog events (tick, joint, direction) and gripper events for whole cycles."""

    def __init__(self, profile: OperatorProfile, rng: np.random.Generator, step: float,
                 jog_s: float) -> None:
        self.p = profile
        self.rng = rng
        self.step = step
        self.jog_s = jog_s
        lower, upper = NIRYO_ONE_LIMITS
        # lattice bounds (in steps from home) that keep the set-point inside the margin
        self.k_lo = np.ceil((lower + _LIMIT_MARGIN_RAD - _HOME) / step).astype(np.int64)
        self.k_hi = np.floor((upper - _LIMIT_MARGIN_RAD - _HOME) / step).astype(np.int64)
        self.k = np.zeros(6, dtype=np.int64)       # current set-point, in steps from home
        self.t = 0.0
        self.jog_times: list[np.ndarray] = []
        self.jog_joints: list[np.ndarray] = []
        self.jog_signs: list[np.ndarray] = []
        self.grip_times: list[float] = []
        self.grip_states: list[float] = []

    # primitive actions
    def pause(self, median_s: float) -> None:
        p = self.p
        value = float(np.exp(np.log(median_s) + p.pause_sigma * self.rng.standard_normal()))
        self.t += min(max(value, 0.05), p.pause_max_s)

    def _hold(self, steps: Mapping[int, int], stagger: Mapping[int, int]) -> None:
        """Hold several axes at once: joint j jogs |steps[j]| ticks, starting stagger[j] ticks late."""
        end = 0
        for joint, n in steps.items():
            if n == 0:
                continue
            ticks = stagger.get(joint, 0) + np.arange(abs(n))
            self.jog_times.append(self.t + ticks * self.jog_s)
            self.jog_joints.append(np.full(abs(n), joint, dtype=np.int64))
            self.jog_signs.append(np.full(abs(n), 1.0 if n > 0 else -1.0))
            self.k[joint] += n
            end = max(end, int(ticks[-1]) + 1)
        self.t += end * self.jog_s

    def _steps_to(self, joint: int, target_rad: float) -> int:
        goal = int(round((target_rad - _HOME[joint]) / self.step))
        goal = min(max(goal, int(self.k_lo[joint])), int(self.k_hi[joint]))
        return goal - int(self.k[joint])

    def gripper(self, state: float) -> None:
        self.grip_times.append(self.t)
        self.grip_states.append(state)
        self.t += self.p.grip_pause_s
        self.pause(self.p.pause_median_s)

    def move(self, targets: Mapping[int, float]) -> None:
        """Jog the joints in ``targets`` to their targets (rad) the profile's way, then pause."""
        order = [j for j in targets if self._steps_to(j, targets[j]) != 0]
        for start in range(0, len(order), self.p.max_axes):
            if start:
                self.pause(self.p.axis_pause_median_s)
            group = order[start:start + self.p.max_axes]
            steps = {j: self._steps_to(j, targets[j]) for j in group}
            if len(group) == 1:
                self._single(group[0], steps[group[0]])
            else:
                stagger = {j: int(self.rng.integers(0, self.p.axis_stagger_ticks + 1)) for j in group}
                self._hold(steps, stagger)
        self.pause(self.p.pause_median_s)

    def _single(self, joint: int, n: int) -> None:
        p = self.p
        if self.rng.random() < p.overshoot_prob:
            extra = int(self.rng.integers(1, p.overshoot_max_steps + 1))
            room = (self.k_hi[joint] - self.k[joint] - n) if n > 0 else (self.k[joint] + n - self.k_lo[joint])
            extra = int(min(extra, max(room, 0)))
            if extra:
                sign = 1 if n > 0 else -1
                self._hold({joint: n + sign * extra}, {})
                self.pause(p.axis_pause_median_s)
                self._hold({joint: -sign * extra}, {})
                return
        self._hold({joint: n}, {})

    # one pick-and-place cycle
    def cycle(self) -> None:
        p, rng = self.p, self.rng
        sd = p.spot_sd_rad
        pick_j1 = _PICK_J1 + sd * rng.standard_normal()
        place_j1 = _PLACE_J1 + sd * rng.standard_normal()
        pick_above = _ABOVE + 0.5 * sd * rng.standard_normal(2)
        place_above = _ABOVE + 0.5 * sd * rng.standard_normal(2)
        pick_down = pick_above + _DOWN + 0.3 * sd * rng.standard_normal(2)
        place_down = place_above + _DOWN + 0.3 * sd * rng.standard_normal(2)
        # occasional orientation adjustments: joint 4 now and then, joints 5 and 6 rarely
        wrist = {}
        for joint, prob, steps in ((3, p.wrist_adjust_prob, (-2, -1, 1, 2)),
                                   (4, 0.5 * p.wrist_adjust_prob, (-2, -1, 1, 2)),
                                   (5, 0.5 * p.wrist_adjust_prob, (-1, 1))):
            if rng.random() < prob:
                wrist[joint] = _HOME[joint] + self.step * float(rng.choice(steps))

        def pose(above: np.ndarray) -> dict[int, float]:
            return {1: float(above[0]), 2: float(above[1])}

        self.move({0: pick_j1, **pose(pick_above)})
        if wrist:
            self.move(wrist)
        self.move(pose(pick_down))
        self.gripper(1.0)
        self.move(pose(pick_above))
        self.move({0: place_j1, **pose(place_above)})
        self.move(pose(place_down))
        self.gripper(0.0)
        self.move(pose(place_above))
        self.move({j: float(_HOME[j]) for j in (0, 1, 2, 4, 3, 5)})
        self.pause(p.rest_median_s)

    def events(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        cat = (lambda parts, dtype: np.concatenate(parts) if parts else np.zeros(0, dtype))
        return (cat(self.jog_times, np.float64), cat(self.jog_joints, np.int64),
                cat(self.jog_signs, np.float64), np.asarray(self.grip_times, dtype=np.float64),
                np.asarray(self.grip_states, dtype=np.float64))


# -- reference and tracking filter ----------------------------------------------------------
def _reference(times: np.ndarray, joints: np.ndarray, deltas: np.ndarray, n: int, d: int,
               period_s: float, ramp_s: float, start: np.ndarray) -> np.ndarray:
    """Set-point sampled every ``period_s``, each jog step spread linearly over ``ramp_s``.

    Returns ndarray of shape (n, d). Rows where no step is in progress repeat the previous row
    exactly.
    """
    increments = np.zeros(n * d)
    if times.size:
        width = int(math.ceil(ramp_s / period_s)) + 2
        first = np.floor(times / period_s).astype(np.int64) + 1            # first sample after t_k
        idx = first[:, None] + np.arange(width)[None, :]
        ramp_now = np.clip((idx * period_s - times[:, None]) / ramp_s, 0.0, 1.0)
        ramp_before = np.clip(((idx - 1) * period_s - times[:, None]) / ramp_s, 0.0, 1.0)
        weights = deltas[:, None] * (ramp_now - ramp_before)
        keep = (idx < n) & (weights != 0.0)
        flat = idx[keep] * d + np.broadcast_to(joints[:, None], idx.shape)[keep]
        increments = np.bincount(flat, weights=weights[keep], minlength=n * d)
    return start[None, :] + np.cumsum(increments.reshape(n, d), axis=0)


def _track_chunks(ref: np.ndarray, starts: np.ndarray, stops: np.ndarray, dt: float,
                  vmax: np.ndarray, amax: np.ndarray, tau: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run the filter on independent chunks side by side, each from rest at its first target."""
    out = np.empty_like(ref)
    order = np.argsort(-(stops - starts), kind="stable")
    starts, stops = starts[order], stops[order]
    lengths = stops - starts
    q = ref[starts].copy()
    v = np.zeros_like(q)
    end_q = np.empty_like(q)
    end_v = np.empty_like(q)
    dv_max = amax * dt
    db_tol = 0.1 * amax * dt * dt
    brake = 2.0 * _BRAKE_FRACTION * amax
    # number of chunks still active at step i (lengths sorted descending)
    active = np.searchsorted(-lengths, -np.arange(int(lengths[0]) + 1), side="left")
    for i in range(int(lengths[0])):
        m = int(active[i + 1]) if i + 1 < active.size else 0
        m_now = int(active[i])
        rows = starts[:m_now] + i
        target = ref[rows]
        qa, va = q[:m_now], v[:m_now]
        e = target - qa
        ae = np.abs(e)
        vd = np.minimum(np.minimum(ae / tau, np.sqrt(brake * ae)), vmax)
        vd = np.copysign(vd, e)
        vn = va + np.clip(vd - va, -dv_max, dv_max)
        qn = qa + vn * dt
        dead = (ae <= db_tol) & (np.abs(e - va * dt) <= db_tol)
        if dead.any():
            vn = np.where(dead, e / dt, vn)
            qn = np.where(dead, target, qn)
        q[:m_now] = qn
        v[:m_now] = vn
        out[rows] = qn
        if m < m_now:                          # chunks ending at this step
            end_q[m:m_now] = qn[m:m_now]
            end_v[m:m_now] = vn[m:m_now]
    inverse = np.empty_like(order)
    inverse[order] = np.arange(order.size)
    return out, end_q[inverse], end_v[inverse]


def track_reference(ref: np.ndarray, period_s: float, max_velocity: Any, max_acceleration: Any,
                    tracking_time_s: float) -> np.ndarray:
    """Filter a set-point through per-joint velocity and acceleration limits.

    Parameters
    ----------
    ref : ndarray of shape (T, d)
        Reference (set-point) sampled every ``period_s``; the filter starts at rest on ``ref[0]``.
    period_s : float
        Filter step (s).
    max_velocity, max_acceleration : float or array_like of shape (d,)
        Limits in rad/s and rad/s^2.
    tracking_time_s : float
        Time constant of the linear tracking region (s); must be >= ``period_s``.

    Returns
    -------
    ndarray of shape (T, d)
        Filter output: ``|diff(q)| <= max_velocity * period_s`` and
        ``|diff(q, 2)| <= max_acceleration * period_s**2`` (up to rounding).
    """
    ref = np.asarray(ref, dtype=np.float64)
    if ref.ndim != 2 or ref.shape[0] < 1:
        raise ConfigError(f"'ref' must have shape (T, d) with T >= 1, got shape {ref.shape}")
    n, d = ref.shape
    dt = _positive(period_s, "period_s")
    tau = _positive(tracking_time_s, "tracking_time_s")
    if tau < dt:
        raise ConfigError(f"'tracking_time_s' must be >= 'period_s' ({dt}), got {show(tracking_time_s)}")
    vmax = _per_joint(max_velocity, "max_velocity", d)
    amax = _per_joint(max_acceleration, "max_acceleration", d)
    # candidate split points: the last sample of each rest at least _MIN_SETTLE_S long
    still = np.zeros(n, dtype=bool)
    still[1:] = np.all(ref[1:] == ref[:-1], axis=1)
    settle = max(2, int(_MIN_SETTLE_S / dt))
    edges = np.flatnonzero(np.diff(np.concatenate(([0], still.view(np.int8), [0]))))
    run_start, run_stop = edges[0::2], edges[1::2]                # still[run_start:run_stop]
    cuts = run_stop[(run_stop - run_start >= settle) & (run_stop < n)] - 1
    cuts = cuts[cuts > 0]
    while True:
        starts = np.concatenate(([0], cuts)).astype(np.int64)
        stops = np.concatenate((cuts, [n])).astype(np.int64)
        out, end_q, end_v = _track_chunks(ref, starts, stops, dt, vmax, amax, tau)
        if cuts.size == 0:
            return out
        # a cut is valid when the chunk before it ended exactly at rest on the next target
        ok = np.all(end_q[:-1] == ref[cuts], axis=1) & np.all(end_v[:-1] == 0.0, axis=1)
        if ok.all():
            return out
        cuts = cuts[ok]


def _operator_setpoint(prof: OperatorProfile, rng: np.random.Generator, n: int, dt: float,
                       step: float, jog_s: float
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Plan whole cycles until ``n * dt`` and sample the jog set-point.

    Returns
    -------
    ref : ndarray of shape (n, 6)
        Set-point (the tracking filter's reference) every ``dt``.
    grip_times, grip_states : ndarray of shape (G,)
        Gripper toggles (s) and the state after each.
    n_jogs : int
        Jog commands sent before ``n * dt``.
    """
    planner = _Planner(prof, rng, step, jog_s)
    horizon = n * dt
    planner.pause(prof.rest_median_s)
    while planner.t < horizon:
        planner.cycle()
    times, joints, signs, grip_t, grip_s = planner.events()
    keep = times < horizon
    ref = _reference(times[keep], joints[keep], signs[keep] * step, n, 6, dt, jog_s, _HOME)
    return ref, grip_t, grip_s, int(np.count_nonzero(keep))


# -- public generator -----------------------------------------------------------------------
def synthetic_operator(
    profile: str | OperatorProfile = "experienced",
    n_commands: int = 187_109,
    period_s: float = 0.02,
    seed: int | np.random.SeedSequence | np.random.Generator = 0,
    offset_rad: float = 0.04,
    jog_interval_s: float = 0.15,
    max_velocity: Any = 1.0,
    max_acceleration: Any = 2.0,
    tracking_time_s: float = 0.1,
) -> Trajectory:
    """Joint states of a simulated joystick operator repeating a pick-and-place task.

    See the module docstring for the model.

    Parameters
    ----------
    profile : {"experienced", "inexperienced"} or OperatorProfile
        Operator behaviour (see :data:`PROFILES`).
    n_commands : int
        Number of samples T (default: the paper's 187,109, about 62 minutes at 20 ms).
    period_s : float
        Sampling period of the recorded joint states (the paper's Omega), in seconds.
    seed : int, SeedSequence or Generator
        Source of randomness; the same int seed gives the same bytes.
    offset_rad : float
        Joint offset of one jog command (rad).
    jog_interval_s : float
        Time between jog commands while an axis is held (s).
    max_velocity, max_acceleration : float or array_like of shape (6,)
        Arm limits of the tracking filter, rad/s and rad/s^2.
    tracking_time_s : float
        Time constant of the tracking filter (s), >= ``period_s``.

    Returns
    -------
    Trajectory
        ``q`` of shape (n_commands, 6) in radians, ``gripper`` of shape (n_commands,) with 0.0
        open and 1.0 closed, and metadata (generator version, profile, seed, knobs, cycles).

    Raises
    ------
    ConfigError
        For an unknown profile name or an invalid parameter.
    """
    prof = _resolve_profile(profile)
    if isinstance(n_commands, bool) or not isinstance(n_commands, (int, np.integer)) or n_commands < 1:
        raise ConfigError(f"'n_commands' must be an int >= 1, got {show(n_commands)}")
    n = int(n_commands)
    dt = _positive(period_s, "period_s")
    step = _positive(offset_rad, "offset_rad")
    jog_s = _positive(jog_interval_s, "jog_interval_s")
    if isinstance(seed, np.random.Generator):
        rng, seed_meta = seed, "Generator"
    elif isinstance(seed, (int, np.integer, np.random.SeedSequence)) and not isinstance(seed, bool):
        rng = np.random.default_rng(seed)
        seed_meta = int(seed) if isinstance(seed, (int, np.integer)) else repr(seed.entropy)
    else:
        raise ConfigError(f"'seed' must be an int, SeedSequence or Generator, got {show(seed)}")

    ref, grip_t, grip_s, n_jogs = _operator_setpoint(prof, rng, n, dt, step, jog_s)
    q = track_reference(ref, dt, max_velocity, max_acceleration, tracking_time_s)
    lower, upper = NIRYO_ONE_LIMITS
    outside = (q < lower) | (q > upper)
    if outside.any():                          # never seen; raise rather than clip silently
        row, joint = (int(i) for i in np.argwhere(outside)[0])
        raise ConfigError(
            f"the arm left the joint limits at command {row}: {NIRYO_ONE_JOINT_NAMES[joint]} = "
            f"{float(q[row, joint]):.6g} rad outside [{float(lower[joint])}, {float(upper[joint])}]"
            f" with 'max_velocity' = {show(max_velocity)}, 'max_acceleration' = {show(max_acceleration)}, "
            f"'offset_rad' = {show(step)}, 'tracking_time_s' = {show(tracking_time_s)}"
        )
    gripper = np.zeros(n)
    if grip_t.size:
        last = np.searchsorted(grip_t, np.arange(n) * dt, side="right") - 1
        gripper = np.where(last >= 0, grip_s[np.maximum(last, 0)], 0.0)
    from foreco._version import __version__

    metadata = {
        "generator": GENERATOR_VERSION,
        "foreco_version": __version__,
        "profile": prof.name,
        "profile_knobs": prof.as_dict(),
        "seed": seed_meta,
        "n_commands": n,
        "period_s": dt,
        "offset_rad": step,
        "jog_interval_s": jog_s,
        "max_velocity": np.broadcast_to(np.asarray(max_velocity, float), (6,)).tolist(),
        "max_acceleration": np.broadcast_to(np.asarray(max_acceleration, float), (6,)).tolist(),
        "tracking_time_s": float(tracking_time_s),
        "n_cycles": int(np.count_nonzero(grip_t[grip_s == 1.0] < n * dt)),
        "n_jog_commands": n_jogs,
    }
    return Trajectory(q, dt, NIRYO_ONE_JOINT_NAMES, gripper, metadata)


def profile_with(profile: str | OperatorProfile, **changes: Any) -> OperatorProfile:
    """A copy of a preset (by name) or profile with some knobs changed."""
    return replace(_resolve_profile(profile), **changes)
