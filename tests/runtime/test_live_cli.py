"""``foreco live`` and ``foreco controller`` from the command line: report files and counts that
add up, at the period of the data they replay."""

from __future__ import annotations

import json

import numpy as np
import pytest

from foreco.cli import main
from foreco.errors import ConfigError
from tests.runtime.live_helpers import model_file  # noqa: F401


def run_dir(parent):
    """The one ``live-*`` folder a ``foreco live --output-dir PARENT`` run made."""
    (folder,) = sorted(parent.glob("live-*"))
    return folder


@pytest.mark.parametrize("transport", ["udp", "zenoh"])
def test_foreco_live_cli_short_run(tmp_path, model_file, capsys, transport):
    code = main(["live", "--duration", "3", "--scenarios", "bursts5", "--model-file",
                 str(model_file), "--source", "synthetic:inexperienced:900:1", "--start", "600",
                 "--output-dir", str(tmp_path), "--transport", transport])
    assert code == 0
    out = run_dir(tmp_path)
    data = json.loads((out / "live.json").read_text())
    assert transport in (out / "live.md").read_text().lower()
    assert data["seed"] == 0 and data["foreco_version"] and data["config"]["transport"] == transport
    assert [r["variant"] for r in data["runs"]] == ["hold", "foreco"]
    for run in data["runs"]:
        counts = run["counts"]
        assert counts["ticks"] == sum(counts[k] for k in ("on_time", "forecast", "hold",
                                                          "stopped", "rejoin"))
        assert_rmse_from_the_files(run, out / f"joint_states-bursts5-{run['variant']}.npz",
                                   data)
        added = run["agent_added_latency"]  # one value per tick the robot received
        assert added["n"] == run["agent"]["robot_sent"] and added["p50_us"] > 0
        assert run["transport"] == run["agent"]["transport"] == transport
    hold, foreco = data["runs"]
    assert hold["counts"]["forecast"] == 0 and foreco["counts"]["forecast"] > 0
    printed = capsys.readouterr().out
    assert "report" in printed and f"results in {out}" in printed


def assert_rmse_from_the_files(run: dict, states_file, data: dict) -> None:
    """The published RMSEs are finite, >= 0 and what the run's own files give: the robot's
    recorded joint states and the executed commands (the ``.npz``) against the replayed commands
    (``config``'s source and start) and their perfect-link servo trajectory (``servo``)."""
    from foreco.robot import load_robot
    from foreco.runtime.controller import load_replay
    from foreco.runtime.servo import ServoConfig, ServoModel

    for key in ("rmse_robot_mm", "rmse_commands_mm"):
        assert isinstance(run[key], float) and np.isfinite(run[key]) and run[key] >= 0, run[key]
    config, n = data["config"], data["n_commands"]
    commands = load_replay(config["source"]).window(config["start"], n)
    states = np.load(states_file)
    robot_q, executed = states["q"][:n], states["executed"][:n]
    assert len(robot_q) == run["robot_periods"] and len(executed) == run["executed_slots"] == n
    servo = ServoModel(ServoConfig(**{**data["servo"], "initial_position":
                                      tuple(data["servo"]["initial_position"])}))
    servo.reset(commands[0])
    ideal = servo.run(commands)[0]
    fk = load_robot(config["robot"]).forward_kinematics

    def rmse_mm(a, b):
        return float(np.sqrt(np.mean(np.sum((fk(a) - fk(b)) ** 2, axis=-1))) * 1e3)

    assert run["rmse_robot_mm"] == pytest.approx(rmse_mm(ideal[:len(robot_q)], robot_q),
                                                 rel=1e-9, abs=1e-12)
    assert run["rmse_commands_mm"] == pytest.approx(rmse_mm(commands, executed),
                                                    rel=1e-9, abs=1e-12)
    if run["counts"]["on_time"] < n:  # something was forecast or held: not the commands
        assert run["rmse_commands_mm"] > 0


# ---------------------------------------------------------------------------------------------
# the data's period (issue 12: `live --source LOG` replayed 150 ms commands every 20 ms)
# ---------------------------------------------------------------------------------------------
def _recording(tmp_path, lengths=(40, 25, 30), period_s=0.15):
    from tests.experiments.recordings import write_csv

    return write_csv(tmp_path / "rec.csv", list(lengths), period_s)


def test_replay_keeps_every_segment_in_order_at_the_data_period(tmp_path):
    """Silent-drop case: the controller replayed the longest segment only."""
    from foreco.data.recording import load_recording
    from foreco.runtime.controller import load_replay

    path = _recording(tmp_path)
    segments = load_recording(path)
    replay = load_replay(str(path))
    assert replay.period_s == pytest.approx(0.15) and replay.n_segments == 3
    hold = 7  # 1 s at 150 ms
    assert len(replay) == 40 + 25 + 30 + 2 * hold
    labels = replay.segment
    for k, seg in enumerate(segments):
        np.testing.assert_array_equal(replay.commands[labels == k], seg.q)
    held = replay.commands[labels == -1]
    np.testing.assert_array_equal(held[:hold], np.repeat(segments[0].q[-1:], hold, axis=0))
    assert "3 segments" in replay.note and "150 ms" in replay.note and "2 joins" in replay.note
    # --period-ms resamples, explicitly, and says so
    fast = load_replay(str(path), period_s=0.05)
    assert fast.period_s == 0.05 and fast.resampled_from_s == pytest.approx(0.15)
    assert "resampled from 150 ms to 50 ms" in fast.note
    with pytest.raises(ConfigError, match=r"'n_commands' must be in 1\.\.109"):
        replay.window(0, 500)


def test_controller_sends_at_the_data_period(tmp_path, capsys):
    import socket

    from foreco.runtime.protocol import peek

    path = _recording(tmp_path, lengths=(30,))
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.settimeout(5.0)
    try:
        assert main(["controller", "--source", str(path), "--duration", "0.6", "--target",
                     f"127.0.0.1:{sink.getsockname()[1]}"]) == 0
        got = [peek(sink.recv(4096)) for _ in range(4)]  # 0.6 s at 150 ms
    finally:
        sink.close()
    assert [c.seq for c in got] == [0, 1, 2, 3]
    assert np.diff([c.sent_ns for c in got]).tolist() == [150_000_000] * 3
    out = capsys.readouterr().out
    assert "every 150 ms" in out and "sent 4 commands" in out


def test_live_refuses_a_model_trained_at_another_period(tmp_path, model_file, capsys):
    path = _recording(tmp_path)
    code = main(["live", "--duration", "1", "--scenarios", "perfect", "--source", str(path),
                 "--model-file", str(model_file), "--output-dir", str(tmp_path / "live")])
    assert code == 2
    err = capsys.readouterr().err
    assert str(model_file) in err and "20 ms" in err and "150 ms" in err
    assert not list((tmp_path / "live").glob("live-*"))  # refused before a run folder


@pytest.mark.parametrize("steps", [[], ["--forecast-steps", "3"]])
def test_controller_refuses_a_model_trained_at_another_period(tmp_path, model_file, capsys,
                                                              steps):
    from foreco.forecast import load_forecaster
    from foreco.runtime.controller import Controller

    path = _recording(tmp_path, lengths=(30,))  # 150 ms; the model was trained at 20 ms
    assert main(["controller", "--source", str(path), "--target", "127.0.0.1:9",
                 "--model-file", str(model_file), *steps]) == 2
    captured = capsys.readouterr()
    assert str(model_file) in captured.err and "20 ms" in captured.err
    assert "the controller's period is 150 ms" in captured.err
    assert "sending" not in captured.out  # refused before anything was sent
    # the library refuses it too, before it opens its outbox
    with pytest.raises(ConfigError, match=r"trained at a period of 20 ms.*'period_s' is 150 ms"):
        Controller(np.zeros((5, 6)), "127.0.0.1:9", period_s=0.15,
                   forecaster=load_forecaster(model_file), forecast_steps=2)


def test_foreco_live_runs_a_recording_at_its_period(tmp_path, capsys):
    from foreco.data.recording import load_recording
    from foreco.forecast import VAR

    path = _recording(tmp_path)
    model = VAR(lags=3).fit(load_recording(path)).save(tmp_path / "var150.npz")
    assert main(["live", "--duration", "1.5", "--scenarios", "perfect", "--source", str(path),
                 "--start", "30", "--model-file", str(model), "--output-dir",
                 str(tmp_path / "live"), "--no-figure"]) == 0
    out = run_dir(tmp_path / "live")
    data = json.loads((out / "live.json").read_text())
    assert data["config"]["period_s"] == pytest.approx(0.15) and data["n_commands"] == 10
    assert data["servo"]["period_s"] == pytest.approx(0.15)
    for run in data["runs"]:
        assert run["link_config"]["period_s"] == pytest.approx(0.15)
        assert run["counts"]["ticks"] == 10
    assert "3 segments" in data["notes"][0] and "commands 30..39" in data["notes"][0]
    assert "150 ms" in (out / "live.md").read_text()
