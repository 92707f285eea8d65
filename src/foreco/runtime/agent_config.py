"""Agent configuration: a frozen dataclass, TOML loading, and the start-up checks.

Everything that can be wrong is found by :func:`prepare_agent` before the agent binds its
socket, and raised as a :class:`~foreco.errors.ConfigError` naming the field and the value:
a missing or corrupt model file, a bad key file, an unknown policy switch, a model for another
number of joints, a model trained at another period.

The period. A model file written by ``foreco train`` records the period of the commands it
was trained on. Without ``period_s`` the agent runs at that period (0.02 s for Hold, or for a
model file that does not record one); with it, a model trained at another period (relative
difference above 1e-6) is refused. A model that does not record its period (fitted on bare
arrays, or an older file) is accepted with a warning, printed and kept in
``AgentSetup.warnings``.

Limits. The decoder refuses a datagram whose joints or forecasts lie outside the position
bounds by more than ``limits_tolerance`` (5 mrad: URDF limits are written rounded). The bounds
are the limits the policy uses (its ``limits`` switch), else ``limits`` (a table, e.g.
``JointLimits.for_data(robot, recording).to_mapping()``: the URDF widened to the operator's
envelope, never below the recording), else the URDF of ``limits_robot``. So what the policy
injects never exceeds its limits, and every on-time command inside the bounds runs as sent;
``foreco live`` passes the limits of the recording it replays, so all of its commands are.

TOML (``foreco agent --config agent.toml``; CLI flags override)::

    [agent]
    transport = "udp"              # udp | zenoh | ros1 (or a [agent.transport] table)
    listen = "127.0.0.1:9001"      # where commands arrive (from the link or the controller)
    robot = "127.0.0.1:9002"       # where executed commands go (omit: nowhere)
    status = "127.0.0.1:9003"      # one status line per tick (omit: none)
    period_s = 0.02                # omit: the model file's period (else 0.02)
    model_file = "var5.npz"        # omit: Hold (the stock robot)
    key_file = "agent.key"         # omit: no authentication
    log_file = "ticks.csv"
    summary_file = "summary.json"
    idle_timeout_s = 2.0

    [agent.policy]                 # foreco.recovery.policy_from_mapping
    fade = {after = 10}

On ROS 1 (see :mod:`foreco.runtime.ros1`)::

    [agent]
    listen = "/teleop/joint_command"
    robot = "/niryo_one_follow_joint_trajectory_controller/command"
    status = "/foreco/status"
    telemetry = "/foreco/telemetry"
    model_file = "var5.npz"

    [agent.transport]              # foreco.runtime.transport.TransportConfig
    kind = "ros1"
    ros_input_type = "JointState"
    ros_joint_names = ["joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6"]
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from foreco.errors import ConfigError, ForecoError
from foreco.runtime.transport import TransportConfig, default_address

__all__ = ["AgentConfig", "AgentSetup", "DEFAULT_PERIOD_S", "LIMITS_TOLERANCE",
           "check_model_period", "load_agent_config", "prepare_agent"]

#: Omega when neither the configuration nor the model file gives one (the paper's 50 Hz)
DEFAULT_PERIOD_S = 0.02
#: rad of slack on the decoder's position bounds: URDF limits are written rounded (the Piper's
#: joint5 upper limit is 1.22 rad for its firmware's 70 degrees = 1.2217 rad, and a real
#: operator at that stop sends up to 1.2217 rad); a limit written to two decimals is off by up
#: to 5 mrad. The decoder is a gate against corrupt and hostile datagrams, not the arm's own
#: limit check.
LIMITS_TOLERANCE = 0.005


@dataclass(frozen=True)
class AgentConfig:
    """Settings of :class:`foreco.runtime.agent.Agent`.

    Parameters
    ----------
    transport : TransportConfig or str
        How commands arrive and leave: ``udp`` (default), ``zenoh`` or ``ros1``, or a full
        :class:`~foreco.runtime.transport.TransportConfig` (a TOML table).
    listen : str, optional
        Where commands arrive: ``HOST:PORT`` to bind on UDP (port 0: a free one), a key
        expression on Zenoh, a topic on ROS 1 (default: 127.0.0.1:0, foreco/robot0/cmd,
        /foreco/cmd).
    robot : str, optional
        Where executed commands go, one per tick: ``HOST:PORT``, key expression or topic.
    status, telemetry : str, optional
        Where each tick's status name, and a JSON telemetry line every
        ``telemetry_interval_s``, are published (omit: not published).
    joint_count : int
        d of every command.
    period_s : float, optional
        Omega. Default: the period the model file was trained at, else
        :data:`DEFAULT_PERIOD_S`; :func:`prepare_agent` fills it in.
    deadline_s : float, optional
        A command is on time iff it arrives within this after its send time (default: one
        period, the paper's tau = 0).
    model_file : str, optional
        Forecaster saved with ``foreco train`` (default: Hold, the stock robot). It must
        forecast ``joint_count`` joints and have been trained at ``period_s``.
    key_file : str, optional
        HMAC key file; with it every command must be authenticated.
    robot_key_file : str, optional
        Key that tags the datagrams sent to the robot (default: untagged).
    policy : dict, optional
        Policy switches for :func:`foreco.recovery.policy_from_mapping`.
    limits_robot : str, optional
        Robot (name or URDF path) whose URDF position limits the decoder enforces and from
        which a ``policy.limits`` switch starts (default ``"niryo_one"``; ``""`` disables the
        check). A robot with another number of joints than ``joint_count`` is not used.
    limits : dict, optional
        The joint limits of this robot and operator, a table of ``lower``, ``upper``,
        ``velocity`` and ``acceleration`` (:meth:`foreco.recovery.JointLimits.to_mapping`, e.g.
        of ``JointLimits.for_data(robot, recording)``, which ``foreco live`` passes): the
        decoder's bounds and the base of a ``policy.limits`` switch, instead of the URDF's.
    limits_tolerance : float
        Slack (rad) on both sides of the decoder's bounds, >= 0 (default
        :data:`LIMITS_TOLERANCE`, 5 mrad). The decoder's bounds are the position limits the
        policy uses (its ``limits`` switch), else ``limits``, else ``limits_robot``'s URDF.
    log_file, summary_file : str, optional
        Tick log (CSV) and telemetry summary (JSON, written atomically at exit).
    idle_timeout_s : float
        After this long without a valid command the session ends: ticking stops (the robot
        keeps its last set-point) until a new command arrives.
    exit_on_idle : bool
        Return from ``run`` when the session ends.
    flush_interval_s : float
        Tick log flush interval.
    clock_offset_ns : int
        Known offset controller wall clock minus agent wall clock (see
        :mod:`foreco.runtime.clock`).
    telemetry_interval_s : float
        Period of the telemetry line.
    freeze_gc : bool
        At start, collect garbage once and freeze the collector's generations
        (``gc.freeze()``), so that a full collection never rescans the start-up objects (numpy,
        numba, rospy, zenoh: 10^5 objects) in the middle of a tick. A full collection of an
        unfrozen heap measured 13 to 90 ms here, longer than a period. It affects the whole
        process, so it is off for an embedded agent and on in ``foreco agent``.
    grow_index : bool
        After each session, add the commands it received on time (their unbroken runs of at
        least R + 2) to the forecaster's index, so the next session matches against this
        operator's latest repetitions (a forecaster with ``extend``: MotionMatch; its
        ``recent`` keeps only the newest segments). The copy is grown in a background thread
        while no session runs and used from the next session on; the model file is not
        changed. The summary's ``index`` says what was added.
    """

    transport: Any = "udp"
    listen: str | None = None
    robot: str | None = None
    status: str | None = None
    telemetry: str | None = None
    joint_count: int = 6
    period_s: float | None = None
    deadline_s: float | None = None
    model_file: str | None = None
    key_file: str | None = None
    robot_key_file: str | None = None
    policy: dict | None = None
    limits_robot: str = "niryo_one"
    limits: dict | None = None
    limits_tolerance: float = LIMITS_TOLERANCE
    log_file: str | None = None
    summary_file: str | None = None
    idle_timeout_s: float = 2.0
    exit_on_idle: bool = False
    flush_interval_s: float = 0.25
    clock_offset_ns: int = 0
    telemetry_interval_s: float = 1.0
    freeze_gc: bool = False
    grow_index: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "transport", _transport_config(self.transport))
        for name in ("period_s", "idle_timeout_s", "flush_interval_s", "telemetry_interval_s"):
            value = getattr(self, name)
            if name == "period_s" and value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not np.isfinite(value) or value <= 0:
                raise ConfigError(f"'agent.{name}' must be a number > 0, got {value!r}")
        if self.deadline_s is not None and not (isinstance(self.deadline_s, (int, float))
                                                and 0 <= self.deadline_s < 1e3):
            raise ConfigError(f"'agent.deadline_s' must be a number >= 0, got {self.deadline_s!r}")
        if isinstance(self.joint_count, bool) or not isinstance(self.joint_count, int) \
                or not 1 <= self.joint_count <= 16:
            raise ConfigError(f"'agent.joint_count' must be an int in 1..16, got {self.joint_count!r}")
        if isinstance(self.limits_tolerance, bool) \
                or not isinstance(self.limits_tolerance, (int, float)) \
                or not (np.isfinite(self.limits_tolerance) and self.limits_tolerance >= 0):
            raise ConfigError(f"'agent.limits_tolerance' must be a number >= 0 (rad), got "
                              f"{self.limits_tolerance!r}")
        for name in ("exit_on_idle", "freeze_gc", "grow_index"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"'agent.{name}' must be true or false, got "
                                  f"{getattr(self, name)!r}")
        if self.limits is not None and not isinstance(self.limits, dict):
            raise ConfigError(f"'agent.limits' must be a table of lower, upper, velocity and "
                              f"acceleration, got {self.limits!r}")
        if self.policy is not None and not isinstance(self.policy, dict):
            raise ConfigError(f"'agent.policy' must be a table of switches, got {self.policy!r}")
        kind = self.transport.kind
        if kind == "ros1":
            if self.key_file or self.robot_key_file:
                raise ConfigError("'agent.key_file' / 'agent.robot_key_file' cannot be used with "
                                  "transport 'ros1': ROS 1 topics carry no authentication "
                                  "(use udp or zenoh for authenticated commands)")
            names = self.transport.ros_joint_names
            if len(names) != self.joint_count:
                raise ConfigError(f"'agent.transport.ros_joint_names' names {len(names)} joints "
                                  f"{list(names)}, 'agent.joint_count' is {self.joint_count}")

    @property
    def listen_address(self) -> str:
        """``listen``, or the transport's default command address."""
        if self.listen is not None:
            return self.listen
        kind = self.transport.kind
        return "127.0.0.1:0" if kind == "udp" else default_address(kind, "commands")

    def to_dict(self) -> dict:
        """Plain data for the summary."""
        return dataclasses.asdict(self)


def _exposed_without_key(config: AgentConfig, key: bytes | None) -> str | None:
    """A warning when the agent accepts UDP commands from beyond this host unauthenticated."""
    import ipaddress

    if key is not None or config.transport.kind != "udp":
        return None
    host = config.listen_address.rsplit(":", 1)[0].strip("[]")
    try:
        loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False          # a host name: it may resolve to a routable address
    if loopback:
        return None
    return (f"listening on {config.listen_address} without a key: anyone who can reach this "
            "address can move the robot; give 'agent.key_file' (foreco agent --key-file)")


def _transport_config(value) -> TransportConfig:
    """``"ros1"`` or a mapping (a TOML table) -> TransportConfig."""
    from collections.abc import Mapping

    from foreco.config import config_from_mapping

    if isinstance(value, TransportConfig):
        return value
    if isinstance(value, str):
        return TransportConfig(kind=value)
    if isinstance(value, Mapping):
        return config_from_mapping(TransportConfig, dict(value), where="agent.transport")
    raise ConfigError(f"'agent.transport' must be 'udp', 'zenoh', 'ros1' or a table, "
                      f"got {value!r}")


def load_agent_config(path=None, **overrides: Any) -> AgentConfig:
    """Read ``[agent]`` from a TOML file (if given), then apply non-None ``overrides``."""
    from foreco.config import config_from_mapping, load_toml_config

    base = load_toml_config(AgentConfig, path, section="agent") if path else AgentConfig()
    values = {k: v for k, v in overrides.items() if v is not None}
    if not values:
        return base
    merged = {**base.to_dict(), **values}
    return config_from_mapping(AgentConfig, merged, where="agent")


@dataclass
class AgentSetup:
    """What :func:`prepare_agent` loaded: the forecaster, keys, policy and decoder.

    ``config`` is the configuration with ``period_s`` filled in; ``warnings`` holds what the
    start-up checks accepted but the operator should know (also printed to stderr).
    """

    config: AgentConfig
    forecaster: Any
    policy: Any
    key: bytes | None
    robot_key: bytes | None
    decoder: Any
    warnings: list[str] = field(default_factory=list)


def check_model_period(forecaster: Any, period_s: float | None, model_file: str
                       ) -> tuple[float, str]:
    """The agent's period for a model, and a warning ("" if none).

    The agent's default (``period_s`` None: the model's own period, else
    :data:`DEFAULT_PERIOD_S`) followed by the one rule,
    :func:`foreco.forecast.check_model_period`.

    Parameters
    ----------
    forecaster : Forecaster
        Loaded from ``model_file``; its ``period_s_`` is the period it was trained at (None:
        unknown).
    period_s : float or None
        The agent's configured period (None: take the model's).
    model_file : str
        The file, for the messages.

    Raises
    ------
    ConfigError
        If both are known and differ by more than
        :data:`foreco.forecast.period.PERIOD_RTOL` (relative).
    """
    from foreco.forecast.period import check_model_period as check

    trained = getattr(forecaster, "period_s_", None)
    if period_s is None:
        period_s = DEFAULT_PERIOD_S if trained is None else float(trained)
    note = check(forecaster, period_s, f"'agent.model_file' = {model_file!r}",
                 against="'agent.period_s'")
    return float(period_s), note


def _hold(d: int):
    from foreco.forecast.simple import Hold

    return Hold().fit(np.zeros((4, d)))


def prepare_agent(config: AgentConfig) -> AgentSetup:
    """Load and check everything the agent needs; raises ConfigError with a readable message."""
    from foreco.recovery import policy_from_mapping
    from foreco.runtime.protocol import Decoder, load_key

    notes: list[str] = []
    if config.model_file:
        from foreco.forecast.base import load_forecaster

        try:
            forecaster = load_forecaster(config.model_file)
        except ForecoError as exc:
            raise ConfigError(f"'agent.model_file' = {config.model_file!r}: {exc}") from None
        except Exception as exc:  # a corrupt archive can raise anything numpy raises
            raise ConfigError(f"'agent.model_file' = {config.model_file!r} cannot be loaded: "
                              f"{type(exc).__name__}: {exc}") from None
        if forecaster.n_features_ != config.joint_count:
            raise ConfigError(f"'agent.model_file' = {config.model_file!r} forecasts "
                              f"{forecaster.n_features_} joints, 'agent.joint_count' is "
                              f"{config.joint_count}")
        period, note = check_model_period(forecaster, config.period_s, config.model_file)
        notes += [note] if note else []
        note = _check_model_joint_names(forecaster, config)
        notes += [note] if note else []
    else:
        forecaster = _hold(config.joint_count)
        period = DEFAULT_PERIOD_S if config.period_s is None else config.period_s
    if config.grow_index and not callable(getattr(forecaster, "extend", None)):
        raise ConfigError(f"'agent.grow_index' is true but the model "
                          f"({type(forecaster).__name__}"
                          + (f", {config.model_file!r}" if config.model_file else ", no model_file")
                          + ") has no growing index: train a MotionMatch model")
    if period != config.period_s:
        config = dataclasses.replace(config, period_s=period)
    robot = _limits_robot(config)
    base = _agent_limits(config)
    wanted = config.policy
    if wanted is None and forecaster.recovery_policy_ is not None:
        wanted = forecaster.recovery_policy_   # the model file's calibrated policy
        notes.append(f"running the calibrated policy stored in {config.model_file!r} "
                     f"({', '.join(k for k in wanted if k != 'calibration')}); "
                     "'agent.policy' = {} runs the paper's plain rule")
    try:
        policy = policy_from_mapping(wanted, "niryo_one" if robot is None else robot,
                                     limits=base)
        policy.check_joints(config.joint_count)
    except ForecoError as exc:
        if config.policy is None and wanted is not None:   # it came from the model file
            raise ConfigError(f"the policy stored in model file {config.model_file!r}: "
                              f"{exc}") from None
        raise ConfigError(f"'agent.policy' = {config.policy!r}: {exc}") from None
    key = load_key(config.key_file) if config.key_file else None
    robot_key = load_key(config.robot_key_file) if config.robot_key_file else None
    exposed = _exposed_without_key(config, key)
    notes += [exposed] if exposed else []
    # the decoder's bounds: the limits the policy uses, else 'limits', else the URDF's
    bounds = next((b for b in (policy.limits, base, robot) if b is not None), None)
    limits = None if bounds is None else (bounds.lower, bounds.upper)
    trained = _trained_limits_note(forecaster, config, limits)
    notes += [trained] if trained else []
    decoder = Decoder(config.joint_count, key=key, limits=limits,
                      tolerance=config.limits_tolerance)
    for note in notes:  # once every check has passed
        print(f"foreco agent: warning: {note}", file=sys.stderr, flush=True)
    return AgentSetup(config, forecaster, policy, key, robot_key, decoder, notes)


def _trained_limits_note(forecaster: Any, config: AgentConfig, limits: Any) -> str | None:
    """A warning when the model file's training data were checked against other joint limits
    than the ones the agent bounds commands by (a model trained for another arm or joint map)."""
    stored = getattr(forecaster, "limits_", None)
    if stored is None:
        return None
    where = f"model file {config.model_file!r} was trained on data checked against "
    where += f"{stored.get('robot', 'the')} limits {stored['lower']} .. {stored['upper']} rad"
    if limits is None:
        return f"{where}; the agent bounds no command (no limits configured)"
    lower, upper = (np.asarray(v, dtype=np.float64) for v in limits)
    if np.allclose(lower, stored["lower"], atol=1e-9) and np.allclose(upper, stored["upper"],
                                                                       atol=1e-9):
        return None
    inside = bool(np.all(lower >= np.asarray(stored["lower"]) - config.limits_tolerance)
                  and np.all(upper <= np.asarray(stored["upper"]) + config.limits_tolerance))
    if inside:      # the agent's bounds are the same or tighter (e.g. a data envelope): fine
        return None
    return (f"{where}; the agent accepts commands up to {lower.round(6).tolist()} .. "
            f"{upper.round(6).tolist()} rad, outside those: check the arm and joint map")


def _limits_robot(config: AgentConfig) -> Any:
    """The Robot of ``limits_robot`` (None: no robot, or one with another number of joints)."""
    if not config.limits_robot:
        return None
    from foreco.robot import load_robot

    try:
        robot = load_robot(config.limits_robot)
    except ForecoError as exc:
        raise ConfigError(f"'agent.limits_robot' = {config.limits_robot!r}: {exc}") from None
    return robot if robot.n_joints == config.joint_count else None


def _agent_limits(config: AgentConfig) -> Any:
    """``agent.limits`` as a JointLimits for ``joint_count`` joints (None when not given)."""
    if config.limits is None:
        return None
    from foreco.recovery import JointLimits

    fields = ("lower", "upper", "velocity", "acceleration")
    if set(config.limits) != set(fields):
        raise ConfigError(f"'agent.limits' must be a table of exactly {list(fields)} "
                          f"(JointLimits.to_mapping()), got {sorted(config.limits)}")
    try:
        limits = JointLimits(**config.limits)
    except ForecoError as exc:
        raise ConfigError(f"'agent.limits': {exc}") from None
    if limits.n_joints != config.joint_count:
        raise ConfigError(f"'agent.limits' are for {limits.n_joints} joints, "
                          f"'agent.joint_count' is {config.joint_count}")
    return limits


def _check_model_joint_names(forecaster: Any, config: AgentConfig) -> str:
    """A warning when the model's joint names and the ROS joint names are both known and
    differ (names differ between recordings and drivers, so this is not refused)."""
    trained = getattr(forecaster, "joint_names_", None)
    names = tuple(config.transport.ros_joint_names) if config.transport.kind == "ros1" else ()
    if trained is None or not names or tuple(trained) == names:
        return ""
    return (f"'agent.model_file' = {config.model_file!r} was trained on joints "
            f"{list(trained)}, the agent's are {list(names)}; they are matched by position")
