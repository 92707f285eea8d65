"""Metrics, report (markdown + JSON, atomic) and figure of ``foreco live``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["ideal_states", "run_metrics", "write_live_report"]


def ideal_states(commands: np.ndarray, servo) -> np.ndarray:
    """The commands run through a fresh servo (same config): the perfect-link trajectory."""
    from foreco.runtime.servo import ServoModel

    model = ServoModel(servo)
    model.reset(commands[0])
    return model.run(commands)[0]


def _fk():
    from foreco.robot import load_robot

    return load_robot().forward_kinematics


def run_metrics(commands: np.ndarray, result: dict, servo) -> dict:
    """End-effector RMSE of one run (robot states and executed commands) and its counts."""
    from foreco.experiments.metrics import rmse_mm

    fk = _fk()
    n = len(commands)
    ideal = ideal_states(commands, servo)
    robot_q = result["robot"]["q"][:n]
    executed = result["executed"][:n]
    m_robot, m_exec = len(robot_q), len(executed)
    agent = result["agent"]
    status = list(result["status"][:n])
    counts = {name.lower(): status.count(name)
              for name in ("ON_TIME", "FORECAST", "HOLD", "STOPPED", "REJOIN")}
    longest = run = 0
    for name in status:
        run = 0 if name in ("ON_TIME", "REJOIN") else run + 1
        longest = max(longest, run)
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
        "tick_lateness": agent["tick_lateness"],
    }


def _table(runs: list[dict]) -> list[str]:
    rows = ["| scenario | variant | RMSE robot (mm) | RMSE commands (mm) | on time | forecast "
            "| hold | stopped | missed (late) | longest burst | tick p50 / p99 (us) | agent misses |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in runs:
        c, j = r["counts"], r["tick_lateness"]
        rows.append(f"| {r['scenario']} | {r['variant']} | {r['rmse_robot_mm']:.2f} | "
                    f"{r['rmse_commands_mm']:.2f} | {c['on_time']} | {c['forecast']} | "
                    f"{c['hold']} | {c['stopped']} | {c['missed']} ({c['late']}) | "
                    f"{c['longest_burst']} | {j['p50_us']:.0f} / {j['p99_us']:.0f} | "
                    f"{c['agent_deadline_misses']} |")
    return rows


def _figure(config, commands, servo, runs, path: Path) -> str | None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return "matplotlib is not installed: no figure"
    fk = _fk()
    scenarios = list(dict.fromkeys(r["scenario"] for r in runs))
    ideal_xyz = fk(ideal_states(commands, servo)) * 1e3
    t = np.arange(len(commands)) * config.period_s
    fig, axes = plt.subplots(len(scenarios), 3, figsize=(13, 2.6 * len(scenarios)),
                             squeeze=False, sharex=True)
    for row, name in enumerate(scenarios):
        for r in (r for r in runs if r["scenario"] == name):
            xyz = fk(np.load(path.parent / f"joint_states-{name}-{r['variant']}.npz")["q"]) * 1e3
            for col in range(3):
                axes[row, col].plot(t[:len(xyz)], xyz[:len(t), col],
                                    label=f"{r['variant']} ({r['rmse_robot_mm']:.1f} mm)",
                                    lw=1.0, ls="--" if r["variant"] == "hold" else "-")
        for col, axis in enumerate("xyz"):
            ax = axes[row, col]
            ax.plot(t, ideal_xyz[:, col], color="k", lw=0.8, alpha=0.6, label="ideal")
            ax.set_ylabel(f"{name}: {axis} (mm)")
        axes[row, 0].legend(fontsize=7, loc="best")
    for col in range(3):
        axes[-1, col].set_xlabel("time (s)")
    fig.suptitle("foreco live: end-effector trajectory, without (hold) and with FoReCo")
    fig.tight_layout()
    from foreco.fileio import atomic_open

    with atomic_open(path) as handle:
        fig.savefig(handle, format="png", dpi=110)
    plt.close(fig)
    return None


def write_live_report(config, commands, servo, runs, out_dir: Path, log=print) -> dict:
    """Write ``live.json`` and ``live.md`` (and ``live.png``) atomically; return the data."""
    import dataclasses

    from foreco import __version__
    from foreco.fileio import atomic_write_text
    from foreco.runtime.telemetry import write_json_atomic

    note = _figure(config, commands, servo, runs, out_dir / "live.png") if config.figure \
        else "figure disabled"
    data = {"foreco_version": __version__, "config": dataclasses.asdict(config),
            "seed": config.seed, "servo": dataclasses.asdict(servo), "n_commands": len(commands),
            "ideal": "controller commands through the same servo model over a perfect link",
            "runs": runs, "figure": None if note else "live.png", "figure_note": note}
    write_json_atomic(out_dir / "live.json", data)
    lines = [f"# foreco live ({config.duration_s:g} s per run)", "",
             f"foreco {__version__}, seed {config.seed}, operator `{config.source}` from command "
             f"{config.start}, period {config.period_s * 1e3:g} ms, "
             f"{'HMAC-authenticated' if config.authenticate else 'unauthenticated'} UDP on "
             f"127.0.0.1. FoReCo: `{runs[1]['forecaster'] if len(runs) > 1 else '-'}`, policy "
             f"`{runs[1]['policy'] if len(runs) > 1 else '-'}`; without FoReCo: Hold. "
             "RMSE robot: the robot's recorded joint states against the controller's commands "
             "run through the same servo over a perfect link (end effector, mm); RMSE commands: "
             "executed against sent commands.", ""] + _table(runs) + [""]
    lines.append(f"![trajectories](live.png)" if not note else f"_{note}_")
    lines += ["", "Full config, per-run telemetry and link counts: `live.json`; joint states: "
              "`joint_states-<scenario>-<variant>.npz`.", ""]
    atomic_write_text(out_dir / "live.md", "\n".join(lines))
    log(f"live: report {out_dir / 'live.md'}")
    return data
