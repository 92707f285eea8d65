"""``foreco live``: controller -> link -> agent -> robot on 127.0.0.1, without and with FoReCo.

Each *run* starts the four processes as threads of one Python process, on one transport
(``transport``: ``udp``, each bound to a free port on 127.0.0.1; ``zenoh``, four peer sessions
on free TCP ports of 127.0.0.1, each dialling the next; ``ros1``, topics of one ROS node under
the ROS master of ``ROS_MASTER_URI``, unauthenticated because ROS 1 has no tags): the controller replays ``duration_s`` of the inexperienced operator (the
paper's test operator), the link impairs it with a seeded channel, the agent recovers it, the
robot emulator executes it on the servo model and records its joint states. Each *scenario*
(one channel) is run twice with the same seed, hence the same impaired commands:

* ``hold``: the stock robot (Hold: repeat the last command on a miss), plain policy;
* ``foreco``: VAR(R) trained on the experienced operator, plus the optional policy.

Scenarios: ``burstsK`` (the paper's controlled experiment: bursts of exactly K consecutive
losses, up to ``n_bursts`` per run, >= ``min_gap`` commands apart) and ``jammer`` (the 802.11
model with a strong interferer: ``stations`` robots, ``p_if``, ``t_if_s``, AP queue; late and
lost commands, like the paper's jammer experiment); ``gilbert`` (Gilbert-Elliott bursts).

Data and period: ``source`` is the built-in inexperienced operator (20 ms) or any recording
(file or LeRobot folder), replayed at ITS period: ``period_s`` (``--period-ms``) resamples it
explicitly, so the send period, the agent's tick, the link's channel model (the jammer's 802.11
model included) and the servo all follow the data, and no other period can be given. A
recording of several segments is replayed whole, in order, each join held for
``join_hold_s`` (:func:`foreco.runtime.controller.load_replay`); the report says what was
replayed. The FoReCo model (``model_file``) must have been trained at that period: a model
file that records another period is refused with a clear error (one that records none is used
with a note). Without a model file, FoReCo is VAR(R) on the synthetic experienced operator at
that period (built at 20 ms and resampled when the data's period differs).

The arm: ``robot`` (``--robot niryo_one|piper|PATH.urdf``) maps the recording into its joints
where it is loaded (:meth:`foreco.robot.Robot.map_recording`), gives the kinematics of the
end-effector errors and the servo's velocity limits, and bounds the agent: its URDF limits
widened to the replayed recording (:func:`replay_limits`) are the decoder's bounds and the base
of a ``policy.limits`` switch (:func:`live_agent_config`), so over a perfect link every command
sent is executed as sent (the Piper's joint5 sits 1.73 mrad above its URDF's rounded limit).

Metric: the *ideal* trajectory is the controller's commands run through the same servo model
(same configuration and initial pose) over a perfect link; ``rmse_robot_mm`` is the end-effector
RMSE of the robot's recorded joint states against it, period by period. ``rmse_commands_mm``
compares the commands the agent executed with the commands sent (no servo), the quantity the
simulator reports.
"""

from __future__ import annotations

import dataclasses
import math
import secrets
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from foreco.errors import ConfigError
from foreco.runtime.link import LinkConfig, burst_count_for

__all__ = ["LiveConfig", "live_agent_config", "replay_limits", "resolve_live", "run_live",
           "run_pipeline", "scenario_link"]


@dataclass(frozen=True)
class LiveConfig:
    """Settings of :func:`run_live`."""

    duration_s: float = 30.0
    #: None: the source's own period; a value resamples the source to it
    period_s: float | None = None
    scenarios: tuple = ("bursts5", "bursts10", "bursts25", "jammer")
    seed: int = 0
    source: str = "inexperienced"
    start: int = 0
    lags: int = 5
    model_file: str | None = None
    policy: dict | None = None
    n_bursts: int = 5
    min_gap: int = 25
    stations: int = 25
    p_if: float = 0.3
    t_if_s: float = 0.01
    queue_size: int = 10
    authenticate: bool = True
    #: the parent folder: each run writes into a new ``<output_dir>/live-YYYYmmdd-HHMMSS``
    #: (see :func:`run_live`); the auto-trained VAR is cached in ``<output_dir>/cache``
    output_dir: str = "results"
    figure: bool = True
    transport: str = "udp"
    pauses: str = "split"
    join_hold_s: float = 1.0
    #: the arm: a bundled robot's name or a URDF path (its kinematics score the runs, its
    #: joint map maps the recording, its URDF widened to the recording bounds the agent)
    robot: str = "niryo_one"

    def __post_init__(self) -> None:
        from foreco.runtime.transport import TRANSPORTS

        if not float(self.duration_s) > 0:
            raise ConfigError(f"'live.duration_s' must be > 0, got {self.duration_s!r}")
        if not isinstance(self.robot, str) or not self.robot:
            raise ConfigError(f"'live.robot' must be a robot name or a URDF path, got "
                              f"{self.robot!r}")
        if self.transport not in TRANSPORTS:
            raise ConfigError(f"'live.transport' must be one of {list(TRANSPORTS)}, got "
                              f"{self.transport!r}")
        if self.period_s is not None and (isinstance(self.period_s, bool)
                                          or not float(self.period_s) > 0):
            raise ConfigError(f"'live.period_s' must be > 0 (or None: the source's own), got "
                              f"{self.period_s!r}")
        for name in self.scenarios:
            if self.period_s is None:
                _scenario_kind(name)  # the name; its size is checked once the period is known
            else:
                scenario_link(self, name)  # raises on an unknown or too long scenario

    @property
    def n_commands(self) -> int:
        """Commands per run (needs the period: see :func:`resolve_live`)."""
        if self.period_s is None:
            raise ConfigError("'live.period_s' is not resolved yet: the period comes from the "
                              "source (resolve_live)")
        return max(1, int(round(self.duration_s / self.period_s)))


def _scenario_kind(name: str) -> tuple[str, int | None]:
    """``("bursts", K)``, ``("jammer", None)``, ...; raises on an unknown scenario name."""
    if isinstance(name, str) and name.startswith("bursts"):
        try:
            return "bursts", int(name[len("bursts"):])
        except ValueError:
            raise ConfigError(f"scenario {name!r}: write burstsK with K an integer, e.g. "
                              f"bursts10") from None
    if name in ("jammer", "gilbert", "perfect"):
        return name, None
    raise ConfigError(f"unknown scenario {name!r}; use burstsK (e.g. bursts10), jammer, "
                      f"gilbert or perfect")


def resolve_live(config: LiveConfig):
    """``(config at the source's period, replay)``: load the source once, take its period.

    Returns
    -------
    LiveConfig
        ``config`` with ``period_s`` set to the replayed data's period.
    Replay
        :func:`foreco.runtime.controller.load_replay` of the source.
    """
    config, replay, _ = _resolve(config)
    return config, replay


def _resolve(config: LiveConfig):
    """:func:`resolve_live`, and the Robot of ``config.robot`` the replay was mapped into."""
    from foreco.robot import load_robot
    from foreco.runtime.controller import load_replay

    robot = load_robot(config.robot)
    replay = load_replay(config.source, config.period_s, config.pauses, config.join_hold_s,
                         robot=robot)
    return dataclasses.replace(config, period_s=replay.period_s), replay, robot


def replay_limits(robot, replay):
    """:meth:`~foreco.recovery.JointLimits.for_data` of ``robot`` on every segment of
    ``replay`` (its commands at the replay's period, never across a join): the limits the live
    agent's decoder and ``policy.limits`` use, never below a command the controller sends."""
    from foreco.data.trajectory import Trajectory
    from foreco.recovery import JointLimits

    segments = [Trajectory(replay.commands[replay.segment == k], replay.period_s,
                           replay.joint_names) for k in range(replay.n_segments)]
    return JointLimits.for_data(robot, segments)


def live_agent_config(config: LiveConfig, replay, robot):
    """The agent's settings of a live run (both variants; FoReCo adds ``config.policy``): the
    replay's period and joints, and the robot's limits widened to the replay
    (:func:`replay_limits`) as the decoder's bounds and the base of ``policy.limits``, so that
    over a perfect link every command the controller sends is executed as sent."""
    from foreco.runtime.agent_config import AgentConfig

    return AgentConfig(joint_count=replay.commands.shape[1], period_s=replay.period_s,
                       limits_robot=config.robot,
                       limits=replay_limits(robot, replay).to_mapping())


def scenario_link(config: LiveConfig, name: str) -> LinkConfig:
    """The link config of scenario ``name`` (``burstsK``, ``jammer``, ``gilbert``, ``perfect``)."""
    kind, k = _scenario_kind(name)
    n = config.n_commands
    common = dict(seed=config.seed, n_commands=n, period_s=config.period_s)
    if kind == "bursts":
        count = burst_count_for(n, k, config.n_bursts, config.min_gap, config.min_gap)
        if count < 1:
            raise ConfigError(f"scenario {name!r}: {config.duration_s} s ({n} commands) is too "
                              f"short for a burst of {k} losses with {config.min_gap} commands "
                              f"before it and {config.min_gap} after it "
                              f"({k + 2 * config.min_gap} commands)")
        return LinkConfig(mode="bursts", burst_len=k, n_bursts=count, min_gap=config.min_gap,
                          margin=config.min_gap, **common)
    if kind == "jammer":
        return LinkConfig(mode="wifi", stations=config.stations, p_if=config.p_if,
                          t_if_s=config.t_if_s, queue_size=config.queue_size, **common)
    if kind == "gilbert":
        return LinkConfig(mode="gilbert", p_good_to_bad=0.02, p_bad_to_good=0.1, **common)
    return LinkConfig(mode="perfect", **common)


class _Wiring:
    """Transports and addresses of the four components of one run on one transport kind."""

    def __init__(self, kind: str) -> None:
        from foreco.runtime.transport import TransportConfig, open_transport

        self.kind = kind
        self._owned: list = []
        tag = secrets.token_hex(4)  # fresh names: nothing of an earlier run can arrive
        if kind == "udp":
            self.transports = dict.fromkeys(("controller", "link", "agent", "robot"), None)
            self.addresses = {"link": "127.0.0.1:0", "agent": "127.0.0.1:0",
                              "robot": "127.0.0.1:0"}
            return
        if kind == "zenoh":
            from foreco.runtime.net import free_tcp_port

            ports = {name: free_tcp_port() for name in ("link", "agent", "robot")}
            listen = {name: (f"tcp/127.0.0.1:{port}",) for name, port in ports.items()}
            dials = {"controller": "link", "link": "agent", "agent": "robot"}
            self.transports = {}
            try:
                for name in ("robot", "agent", "link", "controller"):
                    config = TransportConfig(kind="zenoh", zenoh_listen=listen.get(name, ()),
                                             zenoh_connect=listen[dials[name]] if name in dials
                                             else ())
                    self.transports[name] = open_transport(config)
                    self._owned.append(self.transports[name])
            except BaseException:
                self.close()
                raise
            self.addresses = {"link": f"foreco/live-{tag}/op", "agent": f"foreco/live-{tag}/cmd",
                              "robot": f"foreco/live-{tag}/exec"}
            return
        shared = open_transport(TransportConfig(kind="ros1", ros_node="foreco_live"))
        self._owned.append(shared)
        self.transports = dict.fromkeys(("controller", "link", "agent", "robot"), shared)
        self.addresses = {"link": f"/foreco_live_{tag}/op", "agent": f"/foreco_live_{tag}/cmd",
                          "robot": f"/foreco_live_{tag}/exec"}

    def close(self) -> None:
        for transport in self._owned:
            transport.close()


def run_pipeline(commands: np.ndarray, link_config: LinkConfig, setup, servo=None,
                 key: bytes | None = None, transport: str = "udp") -> dict:
    """One run: robot, agent and link threads, the controller in this thread.

    Parameters
    ----------
    commands : ndarray of shape (T, d)
    link_config : LinkConfig
    setup : AgentSetup
        From :func:`~foreco.runtime.agent_config.prepare_agent` (``listen``/``robot`` of its
        config are replaced by free ports).
    servo : ServoConfig, optional
    key : bytes, optional
        The controller's key (must match the agent's).
    transport : str
        ``udp``, ``zenoh`` or ``ros1`` (the agent's own ``transport`` setting is replaced).

    Returns
    -------
    dict
        ``agent`` (summary), ``link`` (counts), ``controller`` (stats), ``robot`` (record),
        ``executed`` (ndarray (ticks, d)), ``status`` (list of names).
    """
    from foreco.experiments.metrics import longest_run
    from foreco.runtime.link import link_delays

    delays = link_delays(link_config)
    # the agent exits once the controller is done; a burst must not look like the end
    idle = 0.3 + setup.config.period_s * (longest_run(~(delays <= setup.config.period_s)) + 4)
    import gc
    import sys

    switch = sys.getswitchinterval()
    sys.setswitchinterval(1e-4)  # four loops share one interpreter: hand the GIL over quickly
    wiring = _Wiring(transport)
    try:
        return _run_wired(commands, link_config, setup, servo, key, wiring, delays, idle)
    finally:
        wiring.close()
        gc.unfreeze()  # frozen for the run (below); the run's garbage is collectable again
        sys.setswitchinterval(switch)


def _run_wired(commands, link_config, setup, servo, key, wiring, delays, idle) -> dict:
    from foreco.runtime.agent import Agent
    from foreco.runtime.controller import Controller
    from foreco.runtime.link import Link
    from foreco.runtime.robot import RobotEmulator
    from foreco.runtime.transport import TransportConfig

    tr, where = wiring.transports, wiring.addresses
    robot = RobotEmulator(where["robot"], servo=servo, initial=commands[0],
                          idle_timeout_s=idle + 0.3, transport=tr["robot"])
    cfg = dataclasses.replace(setup.config, transport=TransportConfig(kind=wiring.kind),
                              listen=where["agent"], robot=robot.endpoint, idle_timeout_s=idle,
                              exit_on_idle=True)
    executed, status = [], []

    def sink(slot, q, st):
        executed.append(np.array(q))
        status.append(st.name)

    agent = Agent(dataclasses.replace(setup, config=cfg), sink=sink, transport=tr["agent"])
    link = Link(link_config, target=agent.endpoint, listen=where["link"], delays_s=delays,
                transport=tr["link"])
    controller = Controller(commands, link.endpoint, period_s=cfg.period_s, key=key,
                            transport=tr["controller"])
    # pub/sub transports drop what is published before the subscriber is connected
    agent.wait_ready()
    link.outbox.wait_ready()
    import gc

    gc.collect()
    gc.freeze()  # no full collection rescans the start-up objects during the run
    out: dict = {}
    threads = [threading.Thread(target=lambda: out.__setitem__("robot", robot.run()), daemon=True),
               threading.Thread(target=lambda: out.__setitem__("agent", agent.run()), daemon=True),
               threading.Thread(target=lambda: out.__setitem__("link", link.run()), daemon=True)]
    for thread in threads:
        thread.start()
    try:
        controller.run(start_delay_s=0.2)
    finally:
        threads[1].join(timeout=30)
        agent.stop()
        threads[1].join()
        link.stop()
        threads[2].join()
        threads[0].join(timeout=30)
        robot.stop()
        threads[0].join()
    out["controller"] = controller.stats.to_dict()
    out["executed"] = np.array(executed).reshape(-1, commands.shape[1])
    out["status"] = status
    return out


def _var_model(config: LiveConfig):
    """``(model, note)``: VAR(lags) trained on the synthetic experienced operator at the period
    (cached in ``<output_dir>/cache``), the FoReCo model of a run without ``model_file``."""
    from foreco.experiments.datasets import DatasetConfig, operator_at_period
    from foreco.forecast import load_forecaster
    from foreco.forecast.var import VAR

    note = (f"FoReCo model: VAR({config.lags}) trained on the synthetic experienced operator at "
            f"{config.period_s * 1e3:.4g} ms (--model-file for one trained on your operator)")
    path = (Path(config.output_dir) / "cache"
            / f"var{config.lags}-auto-experienced-p{config.period_s:g}.npz")
    if path.is_file():
        return load_forecaster(path), note
    from foreco.experiments.variants import calibration_split
    from foreco.recovery.calibrate import calibrate
    from foreco.recovery.policy import policy_to_mapping

    train, made = operator_at_period("experienced", DatasetConfig(), config.period_s)
    model = VAR(lags=config.lags).fit(train)
    # as 'foreco train' does: the calibrated policy travels with the model
    model.recovery_policy_ = policy_to_mapping(calibrate(model, calibration_split(train),
                                                         robot=config.robot))
    model.save(path)
    return model, note + (f"; {made}" if made else "")


def _prepare(config: LiveConfig, base, log):
    """``(hold, foreco)``: the two agents' setups, loaded and checked by
    :func:`~foreco.runtime.agent_config.prepare_agent` exactly as ``foreco agent`` checks its
    own (a model file that is missing, corrupt, for another number of joints or trained at
    another period is a ConfigError); its warnings are logged as ``live: warning: ...``."""
    import contextlib
    import io

    from foreco.runtime.agent_config import prepare_agent

    def prepare(agent_config):
        with contextlib.redirect_stderr(io.StringIO()):  # its warnings: logged below, as live's
            setup = prepare_agent(agent_config)
        for note in setup.warnings:
            log(f"live: warning: {note}")
        return setup

    hold = prepare(base)
    if config.model_file:
        # FoReCo runs --policy, else the model's calibrated policy (as 'foreco agent' does)
        return hold, prepare(dataclasses.replace(base, model_file=config.model_file,
                                                 policy=config.policy)), None
    model, note = _var_model(config)
    wanted = config.policy if config.policy is not None else model.recovery_policy_
    foreco = prepare(dataclasses.replace(base, policy=wanted))
    foreco.forecaster = model
    return hold, foreco, note


def _check_commands(config: LiveConfig, commands: np.ndarray, setups) -> None:
    """Every command the controller will send lies inside the bounds of each agent's decoder
    (plus its tolerance): else the agent would refuse them; a DataError naming the first."""
    from foreco.errors import DataError

    for variant, setup in setups:
        limits = setup.decoder.limits
        if limits is None:
            continue
        tol = setup.decoder.tolerance
        lower, upper = np.asarray(limits[0], float), np.asarray(limits[1], float)
        bad = (commands < lower - tol) | (commands > upper + tol)
        if bad.any():
            row, joint = (int(v) for v in np.argwhere(bad)[0])
            raise DataError(f"'live.source' = {config.source!r}: command {config.start + row} "
                            f"joint {joint + 1} = {commands[row, joint]:.6g} rad lies outside "
                            f"the {variant} agent's bounds [{lower[joint]:.6g}, "
                            f"{upper[joint]:.6g}] rad (tolerance {tol:g}); its decoder would "
                            f"refuse it ({int(bad.any(axis=1).sum())} of {len(commands)} "
                            f"commands are outside)")


def run_live(config: LiveConfig, log=print) -> dict:
    """Every scenario, without and with FoReCo; returns the report data.

    Everything is loaded and checked first (the transport, the source, both agents as
    ``foreco agent`` checks them, the source against their bounds, every scenario); only then
    is a new folder ``<config.output_dir>/live-YYYYmmdd-HHMMSS`` (``-N`` when taken) created
    (:func:`foreco.fileio.new_run_dir`), into which ``live.json``, ``live.md``, the joint states
    and the figure are written; a run that fails part-way removes it. The returned data has
    ``run_dir``, that folder."""
    import shutil

    from foreco.fileio import new_run_dir
    from foreco.runtime.live_report import run_metrics, write_live_report
    from foreco.runtime.robot import save_joint_states
    from foreco.runtime.servo import ServoConfig

    import sys

    sys.setswitchinterval(1e-4)  # four loops share one interpreter: hand the GIL over quickly
    if config.transport != "udp":  # a missing extra or ROS master fails now, not after a run
        from foreco.runtime.transport import TransportConfig, open_transport

        open_transport(TransportConfig(kind=config.transport, ros_node="foreco_live")).close()
    config, replay, robot = _resolve(config)
    commands = replay.window(config.start, config.n_commands)
    notes = [replay.note + f"; this run: commands {config.start}..{config.start + len(commands) - 1}"
             f" ({len(commands)} at {config.period_s * 1e3:.4g} ms)"]
    links = {name: scenario_link(config, name) for name in config.scenarios}
    # the arm's URDF velocity limits; ~1 ms internal steps that divide the period (15 fps:
    # 66.7 ms = 67 steps of 0.995 ms)
    substeps = max(1, round(config.period_s / 0.001))
    step = 0.001 if math.isclose(substeps * 0.001, config.period_s, rel_tol=1e-9) \
        else config.period_s / substeps
    servo = ServoConfig(n_joints=commands.shape[1], period_s=config.period_s, step_s=step,
                        initial_position=tuple(commands[0]), robot=config.robot)
    key = secrets.token_bytes(32) if config.authenticate and config.transport != "ros1" else None
    base = live_agent_config(config, replay, robot)
    hold, foreco, model_note = _prepare(config, base, log)
    _check_commands(config, commands, (("hold", hold), ("foreco", foreco)))
    notes += [model_note] if model_note else []
    for item in (hold, foreco):
        if key is not None:
            item.decoder = type(item.decoder)(commands.shape[1], key=key,
                                              limits=item.decoder.limits,
                                              tolerance=item.decoder.tolerance)
            item.key = key
    out_dir = new_run_dir(config.output_dir, "live-")  # every check has passed
    log(f"live: writing into {out_dir}")
    for note in notes:
        log(f"live: {note}")
    try:
        runs = []
        for name, link_config in links.items():
            for variant, setup in (("hold", hold), ("foreco", foreco)):
                setup.decoder.guard.reset()
                setup.decoder.reset_counters()
                log(f"live: {name} / {variant}: {config.duration_s:g} s ...")
                result = run_pipeline(commands, link_config, setup, servo, key, config.transport)
                metrics = run_metrics(commands, result, servo, robot)
                runs.append({"scenario": name, "variant": variant,
                             "transport": config.transport,
                             "link_config": link_config.to_dict(),
                             "policy": setup.policy.label(), "forecaster": repr(setup.forecaster),
                             **metrics, "agent": result["agent"], "link": result["link"],
                             "controller": result["controller"]})
                save_joint_states({**result["robot"], "executed": result["executed"]},
                                  out_dir / f"joint_states-{name}-{variant}.npz")
                log(f"live: {name} / {variant}: rmse robot {metrics['rmse_robot_mm']:.2f} mm, "
                    f"commands {metrics['rmse_commands_mm']:.2f} mm")
        data = write_live_report(config, commands, servo, runs, out_dir, log=log, notes=notes,
                                 robot=robot)
    except BaseException:
        shutil.rmtree(out_dir, ignore_errors=True)  # no half-written run folder
        raise
    return {**data, "run_dir": str(out_dir)}
