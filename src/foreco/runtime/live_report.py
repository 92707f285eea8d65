"""Metrics, report (markdown + JSON, atomic) and figure of ``foreco live``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["added_latency_ns", "ideal_states", "live_figure", "miss_spans", "run_metrics",
           "spread_per_slot", "write_live_report"]

#: the label of the band of the forecast spread in the live figure
SPREAD_LABEL = "forecast spread (1 sd)"


def ideal_states(commands: np.ndarray, servo) -> np.ndarray:
    """The commands run through a fresh servo (same config): the perfect-link trajectory."""
    from foreco.runtime.servo import ServoModel

    model = ServoModel(servo)
    model.reset(commands[0])
    return model.run(commands)[0]


def _fk(robot="niryo_one"):
    """Forward kinematics of ``robot`` (a Robot, a bundled robot's name or a URDF path)."""
    if hasattr(robot, "forward_kinematics"):
        return robot.forward_kinematics
    from foreco.robot import load_robot

    return load_robot(robot).forward_kinematics


def added_latency_ns(agent_summary: dict, arrivals: np.ndarray, period_s: float) -> np.ndarray:
    """Latency the agent adds, per tick of its first session, in ns.

    Tick ``k`` of a session is due at the session's ``due0_ns + k * period`` (slot send time
    plus the deadline: the instant the deadline rule decides); its executed command reaches the
    robot at ``arrivals`` time (robot record, same monotonic clock: the live runs share one
    process). The difference is what the agent and the robot-side transport hop add on top of
    the deadline rule: scheduling lateness, the core's tick, encoding, one hop.
    """
    sessions = [e for e in agent_summary.get("events", []) if e.get("event") == "session"]
    if not sessions or len(arrivals) == 0:
        return np.zeros(0, dtype=np.int64)
    first = sessions[0]
    ends = [e for e in agent_summary["events"] if e.get("event") != "session"]
    n_ticks = ends[0]["session_ticks"] if ends else agent_summary["ticks"]
    period_ns = int(round(period_s * 1e9))
    seq = arrivals[:, 0] - first["slot"]
    keep = (seq >= 0) & (seq < n_ticks)
    return arrivals[keep, 1] - (first["due0_ns"] + seq[keep] * period_ns)


_DELIVERED = ("ON_TIME", "REJOIN")


def miss_spans(status) -> list[tuple[int, int]]:
    """The contiguous runs of missed slots of a run, as ``(first, end)`` slot indices (end
    exclusive): every slot whose status is neither ON_TIME nor REJOIN (the slots counted as
    ``missed``: forecast, held or stopped)."""
    missed = np.array([name not in _DELIVERED for name in status], dtype=np.int8)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], missed, [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


def _union_spans(spans) -> list[tuple[int, int]]:
    """Overlapping or touching spans merged (the misses of several runs of one scenario)."""
    out: list[list[int]] = []
    for a, b in sorted(spans):
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


def _percentiles_us(values_ns: np.ndarray) -> dict:
    if len(values_ns) == 0:
        return {"n": 0, "p50_us": None, "p99_us": None, "max_us": None}
    p50, p99 = np.percentile(values_ns, [50, 99]) / 1e3
    return {"n": int(len(values_ns)), "p50_us": float(p50), "p99_us": float(p99),
            "max_us": float(np.max(values_ns) / 1e3)}


def run_metrics(commands: np.ndarray, result: dict, servo, robot="niryo_one") -> dict:
    """End-effector RMSE of one run (robot states and executed commands) and its counts.

    ``robot`` (a Robot, name or URDF path; the arm the commands are for) gives the
    kinematics."""
    from foreco.experiments.metrics import rmse_mm

    fk = _fk(robot)
    n = len(commands)
    ideal = ideal_states(commands, servo)
    robot_q = result["robot"]["q"][:n]
    executed = result["executed"][:n]
    m_robot, m_exec = len(robot_q), len(executed)
    agent = result["agent"]
    status = list(result["status"][:n])
    counts = {name.lower(): status.count(name)
              for name in ("ON_TIME", "FORECAST", "HOLD", "STOPPED", "REJOIN")}
    spans = miss_spans(status)
    longest = max((b - a for a, b in spans), default=0)
    return {
        "rmse_robot_mm": rmse_mm(fk(ideal[:m_robot]), fk(robot_q)) if m_robot else None,
        "rmse_commands_mm": rmse_mm(fk(commands[:m_exec]), fk(executed)) if m_exec else None,
        "robot_periods": int(m_robot),
        "executed_slots": int(m_exec),
        "slots_missing": int(n - min(m_robot, m_exec)),
        # counts over the stream's own slots (the agent keeps ticking until its idle timeout)
        "counts": {"ticks": len(status), **counts, "missed": len(status) - counts["on_time"]
                   - counts["rejoin"], "longest_burst": longest, "late": agent["late"],
                   "agent_deadline_misses": agent["agent_deadline_misses"]},
        "missed_spans": [list(span) for span in spans],
        "tick_lateness": agent["tick_lateness"],
        "agent_added_latency": _percentiles_us(added_latency_ns(
            agent, result["robot"]["arrivals"], servo.period_s)),
        "arrival_delay": agent.get("arrival_delay"),
    }


def _table(runs: list[dict]) -> list[str]:
    rows = ["| scenario | variant | RMSE robot (mm) | RMSE commands (mm) | on time | forecast "
            "| hold | stopped | missed (late) | longest burst | tick p50 / p99 (us) | agent misses "
            "| added p50 / p99 (us) |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in runs:
        c, j, a = r["counts"], r["tick_lateness"], r["agent_added_latency"]
        added = "-" if not a["n"] else f"{a['p50_us']:.0f} / {a['p99_us']:.0f}"
        rows.append(f"| {r['scenario']} | {r['variant']} | {r['rmse_robot_mm']:.2f} | "
                    f"{r['rmse_commands_mm']:.2f} | {c['on_time']} | {c['forecast']} | "
                    f"{c['hold']} | {c['stopped']} | {c['missed']} ({c['late']}) | "
                    f"{c['longest_burst']} | {j['p50_us']:.0f} / {j['p99_us']:.0f} | "
                    f"{c['agent_deadline_misses']} | {added} |")
    return rows


def spread_per_slot(agent_summary, n_slots: int, d: int) -> np.ndarray | None:
    """The forecast spread of a run per slot and joint (rad; NaN on slots without one), from
    the agent summary's ``forecast_spread`` record (:meth:`foreco.runtime.agent.Agent.summary`):
    its per-joint ``spread_rad`` where given, else its ``spread_max_rad`` for every joint.
    None when the summary records no spread (an older summary, or no forecast had one)."""
    record = (agent_summary or {}).get("forecast_spread") if isinstance(agent_summary, dict) \
        else None
    if not isinstance(record, dict) or not record.get("slot"):
        return None
    out = np.full((n_slots, d), np.nan)
    per_joint = record.get("spread_rad") or [None] * len(record["slot"])
    largest = record.get("spread_max_rad") or [None] * len(record["slot"])
    for slot, values, top in zip(record["slot"], per_joint, largest):
        if not 0 <= slot < n_slots:
            continue
        if values is not None and len(values) == d:
            out[slot] = values
        elif top is not None:
            out[slot] = top
    return None if np.all(np.isnan(out)) else out


def _ee_spread_mm(fk, q: np.ndarray, sd: np.ndarray, h: float = 1e-5) -> np.ndarray:
    """The joint spread ``sd`` (n, d) carried to the end effector at the poses ``q`` (n, d):
    per axis the first-order standard deviation ``sqrt(sum_j (J_aj sd_j)^2)`` (joints taken as
    independent; J by central differences), in mm (n, 3)."""
    n, d = q.shape
    steps = np.eye(d) * h
    plus = fk((q[:, None, :] + steps[None]).reshape(n * d, d)).reshape(n, d, -1)
    minus = fk((q[:, None, :] - steps[None]).reshape(n * d, d)).reshape(n, d, -1)
    jac = (plus - minus) / (2 * h)  # (n, joint, axis)
    return np.sqrt(np.sum((jac * sd[:, :, None]) ** 2, axis=1))[:, :3] * 1e3


def _spread_band(axes_row, fk, executed: np.ndarray, spread: np.ndarray, period_s: float,
                 color) -> None:
    """A band of +- the forecast spread (1 sd, at the end effector) around the executed
    command on the forecast slots that have one, one PolyCollection per axes: a run of slots
    ``a..b-1`` covers ``[a, b]`` periods, as the missed-slot shading does."""
    n = min(len(executed), len(spread))
    has = ~np.isnan(spread[:n]).any(axis=1)
    if not has.any():
        return
    slots = np.flatnonzero(has)
    centre = fk(executed[slots]) * 1e3
    width = _ee_spread_mm(fk, executed[slots], spread[slots])
    by_slot = {int(k): i for i, k in enumerate(slots)}
    xs, rows, mask = [], [], []
    for a, b in miss_spans(["ON_TIME" if not h else "FORECAST" for h in has]):
        # points at a..b periods; the last one keeps slot b-1's command (held for its period)
        for k in range(a, b + 1):
            xs.append(k * period_s)
            rows.append(by_slot[min(k, b - 1)])
            mask.append(True)
        xs.append(b * period_s)  # a separator, outside every band
        rows.append(by_slot[b - 1])
        mask.append(False)
    rows, x = np.array(rows), np.array(xs)
    for col, ax in enumerate(axes_row):
        ax.fill_between(x, centre[rows, col] - width[rows, col],
                        centre[rows, col] + width[rows, col], where=mask, interpolate=False,
                        color=color, alpha=0.25, lw=0, label=SPREAD_LABEL)


_VARIANT_STYLE = {"hold": dict(color="tab:red", ls="--"), "foreco": dict(color="tab:blue", ls="-")}
_SPARE = ("tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:cyan", "tab:olive")


def live_figure(config, commands, servo, runs, folder: Path, robot):
    """The live figure (a matplotlib Figure): per scenario (row) the end-effector x, y, z
    (columns) of each variant's robot and of the ideal trajectory; the slots missed in the
    scenario's runs (:func:`miss_spans`, merged over its variants) shaded light grey. The
    joint states come from ``folder/joint_states-<scenario>-<variant>.npz``. Where a run's agent
    summary records a forecast spread (:func:`spread_per_slot`), a band of +- one spread
    (labelled :data:`SPREAD_LABEL`, alpha 0.25, the variant's colour) surrounds the end effector
    of the executed command (the file's ``executed``, else its ``q``) on those forecast slots:
    the joints' spread carried through the kinematics' Jacobian (first order, joints
    independent). Without a recorded spread nothing is drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fk = _fk(robot)
    scenarios = list(dict.fromkeys(r["scenario"] for r in runs))
    variants = list(dict.fromkeys(r["variant"] for r in runs))
    spare = iter(_SPARE)
    styles = {v: _VARIANT_STYLE.get(v) or dict(color=next(spare, None), ls="-.") for v in variants}
    ideal_xyz = fk(ideal_states(commands, servo)) * 1e3
    t = np.arange(len(commands)) * config.period_s
    fig, axes = plt.subplots(len(scenarios), 3, figsize=(13, 2.6 * len(scenarios)),
                             squeeze=False, sharex=True)
    handles: dict[str, object] = {}
    for row, name in enumerate(scenarios):
        spans = _union_spans(span for r in runs if r["scenario"] == name
                             for span in r.get("missed_spans", ()))
        for col in range(3):
            ax = axes[row, col]
            for a, b in spans:
                patch = ax.axvspan(a * config.period_s, b * config.period_s, color="0.6",
                                   alpha=0.3, lw=0, zorder=0)
                handles.setdefault("missed commands", patch)
            ax.plot(t, ideal_xyz[:, col], color="k", lw=0.8, alpha=0.6, label="ideal")
        for r in (r for r in runs if r["scenario"] == name):
            states = np.load(folder / f"joint_states-{name}-{r['variant']}.npz")
            xyz = fk(states["q"]) * 1e3
            executed = states["executed"] if "executed" in states.files else states["q"]
            spread = spread_per_slot(r.get("agent"), len(commands), executed.shape[1])
            if spread is not None:
                _spread_band(axes[row], fk, executed[:len(commands)], spread, config.period_s,
                             styles[r["variant"]]["color"])
            for col in range(3):
                axes[row, col].plot(t[:len(xyz)], xyz[:len(t), col], lw=1.0,
                                    label=f"{r['variant']} ({r['rmse_robot_mm']:.1f} mm)",
                                    **styles[r["variant"]])
        for col, axis in enumerate("xyz"):
            axes[row, col].set_ylabel(f"{name}: {axis} (mm)")
            axes[row, col].grid(True, alpha=0.3)
        # the RMSE per variant differs by scenario: a small legend right of each row
        lines, labels = axes[row, 2].get_legend_handles_labels()
        axes[row, 2].legend(lines, labels, fontsize=7, loc="upper left",
                            bbox_to_anchor=(1.02, 1.0), frameon=False)
    for col in range(3):
        axes[-1, col].set_xlabel("time (s)")
    fig.suptitle("foreco live: end-effector trajectory, without (hold) and with FoReCo")
    fig.tight_layout()
    if handles:
        fig.legend(list(handles.values()), list(handles), loc="upper right",
                   bbox_to_anchor=(1.0, 1.0), fontsize=8, frameon=False)
    return fig


def _figure(config, commands, servo, runs, path: Path, robot) -> str | None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return "matplotlib is not installed: no figure"
    fig = live_figure(config, commands, servo, runs, path.parent, robot)
    from foreco.fileio import atomic_open

    with atomic_open(path) as handle:
        fig.savefig(handle, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return None


_TRANSPORT_NAMES = {"udp": "UDP", "zenoh": "Zenoh (peer mode, tcp)", "ros1": "ROS 1 topics"}


def _authenticated(config) -> bool:
    return bool(config.authenticate) and config.transport != "ros1"


def write_live_report(config, commands, servo, runs, out_dir: Path, log=print,
                      notes=(), robot=None) -> dict:
    """Write ``live.json`` and ``live.md`` (and ``live.png``) atomically; return the data.

    ``notes`` (what was replayed, at which period, which model) go into both; ``robot`` (a
    Robot; default: ``config.robot`` loaded) gives the figure's kinematics."""
    import dataclasses

    from foreco._version import __version__
    from foreco.fileio import atomic_write_text
    from foreco.runtime.telemetry import write_json_atomic

    robot = config.robot if robot is None else robot
    arm = config.robot
    note = _figure(config, commands, servo, runs, out_dir / "live.png", robot) \
        if config.figure else "figure disabled"
    data = {"foreco_version": __version__, "config": dataclasses.asdict(config),
            "seed": config.seed, "servo": dataclasses.asdict(servo), "n_commands": len(commands),
            "ideal": "controller commands through the same servo model over a perfect link",
            "runs": runs, "figure": None if note else "live.png", "figure_note": note,
            "notes": list(notes)}
    write_json_atomic(out_dir / "live.json", data)
    lines = [f"# foreco live ({config.duration_s:g} s per run)", "",
             f"foreco {__version__}, seed {config.seed}, operator `{config.source}` from command "
             f"{config.start}, period {config.period_s * 1e3:g} ms, "
             f"{'HMAC-authenticated' if _authenticated(config) else 'unauthenticated'} "
             f"{_TRANSPORT_NAMES[config.transport]} on "
             f"127.0.0.1. FoReCo: `{runs[1]['forecaster'] if len(runs) > 1 else '-'}`, policy "
             f"`{runs[1]['policy'] if len(runs) > 1 else '-'}`; without FoReCo: Hold. "
             "RMSE robot: the robot's recorded joint states against the controller's commands "
             "run through the same servo over a perfect link (end effector, mm, by the "
             f"kinematics of `{arm}`); RMSE commands: executed against sent commands. Added: "
             "from each tick's due time (slot send time + deadline) to the robot's receipt of "
             "the executed command.", ""] \
        + [f"- {n}" for n in notes] + ([""] if notes else []) + _table(runs) + [""]
    lines.append(f"![trajectories](live.png)" if not note else f"_{note}_")
    lines += ["", "Full config, per-run telemetry and link counts: `live.json`; joint states: "
              "`joint_states-<scenario>-<variant>.npz`.", ""]
    atomic_write_text(out_dir / "live.md", "\n".join(lines))
    log(f"live: report {out_dir / 'live.md'}")
    return data
