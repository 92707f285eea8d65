"""Every hostile input of the hardening issue (14), end to end through ``foreco``'s CLI.

One table, used twice: the test asserts each case's exit code and that the error is one line
naming what is wrong; ``python -m tests.test_hostile_cases`` prints the same table in Markdown
(case, exit code, the first line printed) for docs/hardening.md.
"""

from __future__ import annotations

import contextlib
import io
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pytest

from foreco.cli import main


@dataclass(frozen=True)
class Case:
    name: str
    argv: Callable[[Path], list[str]]   # builds its files under the folder, returns the argv
    code: int                           # the exit code expected
    says: str                           # a fragment the first printed line must contain


def _blocker(tmp: Path) -> Path:
    path = tmp / "a-file"
    path.write_text("x")
    return path


def _stream(n=600, d=6, offset=0.0) -> np.ndarray:
    t = np.arange(n)[:, None] * 0.02
    return offset + 0.3 * np.sin(0.5 * t + np.arange(d)[None, :])


def _npz(tmp: Path, name="data.npz", q=None, period_s=0.02) -> Path:
    from foreco.data import Trajectory, save_trajectory

    return save_trajectory(Trajectory(_stream() if q is None else q, period_s), tmp / name)


def _model(tmp: Path, joints=6) -> Path:
    from foreco.forecast import VAR

    path = tmp / f"model{joints}.npz"
    VAR(lags=3).fit(_stream(d=joints)).save(path)
    return path


def _truncated_model(tmp: Path) -> Path:
    path = _model(tmp)
    path.write_bytes(path.read_bytes()[:200])
    return path


def _bit_flipped_model(tmp: Path) -> Path:
    path = _model(tmp)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    return path


def _overflowing(tmp: Path) -> Path:
    q = _stream()
    q[100, 1] = 1e308
    return _npz(tmp, "big.npz", q)


def _toml(tmp: Path, text: str) -> Path:
    path = tmp / "c.toml"
    path.write_text(text)
    return path


def _traces_missing_a_cell(tmp: Path) -> Path:
    """A ``--quick`` config whose trace folder has a trace for one of its 8 cells only."""
    from foreco.channel.trace import write_trace_manifest

    folder = tmp / "traces"
    folder.mkdir()
    (folder / "t.csv").write_text("send_time,recv_time\n0,0.001\n0.02,0.021\n")
    write_trace_manifest(folder, [(5, 1e-3, 0.1, "t.csv")])
    return _toml(tmp, f"delay_traces = '{folder}'\n")


def _binary(tmp: Path, name: str) -> Path:
    path = tmp / name
    path.write_bytes(b"\xff\xfe\x00\x81garbage\x00")
    return path


def _pickled_npz(tmp: Path) -> Path:
    path = tmp / "pickled.npz"
    np.savez(path, q=np.array([{"not": "an array"}], dtype=object), period_s=0.02)
    return path


def _bom_csv(tmp: Path) -> Path:
    path = tmp / "bom.csv"
    rows = ["time," + ",".join(f"j{i}" for i in range(6))]
    rows += [f"{k * 0.02:.2f}," + ",".join(f"{v:.5f}" for v in row) for k, row in
             enumerate(_stream(300))]
    path.write_bytes(b"\xef\xbb\xbf" + "\n".join(rows).encode())
    return path


def _niryo_bad_row_51(tmp: Path) -> Path:
    from tests.data.test_boundary_inputs import _niryo

    return _niryo(tmp, bad_row=51)


def _npy(tmp: Path) -> Path:
    path = tmp / "q.npy"
    np.save(path, _stream())
    return path


CASES: list[Case] = [
    # 1. outputs: not writable, a folder, under a file, the input itself
    Case("demo --output-dir under a file",
         lambda t: ["demo", "--quick", "--output-dir", f"{_blocker(t)}/out"], 2, "not a folder"),
    Case("sweep --output-dir is a file",
         lambda t: ["sweep", "--quick", "--output-dir", str(_blocker(t))], 2, "not a folder"),
    Case("channel --output-dir under a file",
         lambda t: ["channel", "--output-dir", f"{_blocker(t)}/x"], 2, "not a folder"),
    Case("data generate -o under a file",
         lambda t: ["data", "generate", "-o", f"{_blocker(t)}/t.npz"], 2, "not a folder"),
    Case("train -o a folder",
         lambda t: ["train", str(_npz(t)), "-o", str(t)], 2, "is a folder"),
    Case("train -o the input file",
         lambda t: ["train", str(_npz(t)), "-o", str(t / "data.npz")], 2, "is the input file"),
    Case("live --output-dir is a file",
         lambda t: ["live", "--duration", "1", "--output-dir", str(_blocker(t))], 2,
         "not a folder"),
    Case("robot -o under a file",
         lambda t: ["robot", "--duration", "1", "-o", f"{_blocker(t)}/r.npz"], 2, "not a folder"),
    Case("agent --log-file a folder",
         lambda t: ["agent", "--duration", "1", "--log-file", str(t)], 2, "is a folder"),
    # a folder where a file is read
    Case("data check a folder", lambda t: ["data", "check", str(t)], 2,
         "missing meta/info.json"),
    Case("train a folder", lambda t: ["train", str(t), "-o", str(t / "m.npz")], 2,
         "missing meta/info.json"),
    Case("demo --config a folder", lambda t: ["demo", "--config", str(t)], 2, "is a folder"),
    # 2. data sanity
    Case("train on data with 1e308",
         lambda t: ["train", str(_overflowing(t)), "-o", str(t / "m.npz")], 2, "row 100 joint 1"),
    Case("train on data 100 rad outside the limits",
         lambda t: ["train", str(_npz(t, q=_stream(offset=100.0))), "--robot", "niryo_one",
                    "-o", str(t / "m.npz")], 2, "--accept-outside-limits"),
    Case("train with timestamps in ms read as s (period 20 s)",
         lambda t: ["train", str(_npz(t, period_s=20.0)), "-o", str(t / "m.npz")], 2,
         "milliseconds"),
    Case("train with period 2e-11 s",
         lambda t: ["train", str(_npz(t, period_s=2e-11)), "-o", str(t / "m.npz")], 2,
         "period"),
    Case("train --alpha 1.5",
         lambda t: ["train", str(_npz(t)), "--alpha", "1.5", "-o", str(t / "m.npz")], 2,
         "alpha"),
    # 3. live validates before the first run
    Case("live --model-file truncated",
         lambda t: ["live", "--duration", "2", "--model-file", str(_truncated_model(t)),
                    "--output-dir", str(t / "r")], 2, "model"),
    Case("live --model-file bit-flipped",
         lambda t: ["live", "--duration", "2", "--model-file", str(_bit_flipped_model(t)),
                    "--output-dir", str(t / "r")], 2, "model"),
    Case("live --model-file for 3 joints",
         lambda t: ["live", "--duration", "2", "--model-file", str(_model(t, joints=3)),
                    "--output-dir", str(t / "r")], 2, "3"),
    Case("live --source outside the limits",
         lambda t: ["live", "--duration", "2", "--source",
                    str(_npz(t, q=_stream(offset=100.0))), "--output-dir", str(t / "r")], 2,
         "its decoder would refuse it"),
    # 5. configs and flags
    Case("sweep --workers 0",
         lambda t: ["sweep", "--quick", "--workers", "0", "--output-dir", str(t / "s")], 2,
         "'--workers' must be >= 1, got 0"),
    Case("sweep --workers -2",
         lambda t: ["sweep", "--quick", "--workers", "-2", "--output-dir", str(t / "s")], 2,
         "'--workers' must be >= 1, got -2"),
    Case("sweep config delay_traces is not a folder",
         lambda t: ["sweep", "--quick", "--config", str(_toml(t, "delay_traces = 'nowhere'\n")),
                    "--output-dir", str(t / "s")], 2,
         "sweep.delay_traces = 'nowhere': trace folder 'nowhere' does not exist"),
    Case("sweep config delay_traces without a trace for every cell",
         lambda t: ["sweep", "--quick", "--config", str(_traces_missing_a_cell(t)),
                    "--output-dir", str(t / "s")], 2,
         "has no trace for cell (robots=5, t_if_s=0.001, p_if=0.6) (7 of the grid's 8 cells"),
    Case("demo config runs = true",
         lambda t: ["demo", "--config", str(_toml(t, "[controlled]\nruns = true\n"))], 2,
         "'runs' must be a number, got True"),
    Case("demo config run_duration_s = inf",
         lambda t: ["demo", "--config", str(_toml(t, "[controlled]\nrun_duration_s = inf\n"))],
         2, "finite"),
    Case("channel --deadline-ms -5",
         lambda t: ["channel", "--deadline-ms", "-5", "--no-figure"], 2, "deadline"),
    Case("channel --t-if-ms inf",
         lambda t: ["channel", "--t-if-ms", "inf", "--no-figure"], 2, "t_if"),
    Case("agent --duration -5", lambda t: ["agent", "--duration", "-5"], 2, "--duration"),
    # 4. bad files
    Case("data check a binary .csv",
         lambda t: ["data", "check", str(_binary(t, "bin.csv"))], 2, "bin.csv"),
    Case("demo --config a binary .toml",
         lambda t: ["demo", "--config", str(_binary(t, "bin.toml"))], 2, "bin.toml"),
    Case("data check a pickled .npz",
         lambda t: ["data", "check", str(_pickled_npz(t))], 2, "pickled.npz"),
    Case("data check a Niryo log with a bad gripper word at row 51",
         lambda t: ["data", "check", str(_niryo_bad_row_51(t))], 2, "row 51 (line 52)"),
    Case("data check a .npy without --period-ms",
         lambda t: ["data", "check", str(_npy(t))], 2, "--period-ms"),
    # inputs that used to fail and now work: exit 0, nothing on stderr
    Case("data check a .npy with --period-ms 20",
         lambda t: ["data", "check", str(_npy(t)), "--period-ms", "20"], 0, ""),
    Case("data check a CSV with a UTF-8 BOM",
         lambda t: ["data", "check", str(_bom_csv(t))], 0, ""),
    Case("train a .npy with --period-ms 20",
         lambda t: ["train", str(_npy(t)), "--period-ms", "20", "--no-calibrate",
                    "-o", str(t / "m.npz")], 0, ""),
]


def run_case(case: Case, folder: Path) -> tuple[int, str]:
    """The exit code and the first line ``foreco`` prints on stderr for ``case``."""
    argv = case.argv(folder)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(argv)
        except SystemExit as exc:          # argparse's own errors
            code = exc.code
    lines = [line for line in err.getvalue().splitlines() if line.strip()]
    return code, (lines[0] if lines else "")


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_hostile_case(case, tmp_path):
    code, first = run_case(case, tmp_path)
    assert code == case.code, first
    if case.code == 0:
        assert "error" not in first.lower() and "Traceback" not in first, first
        return
    assert first.startswith("foreco: error: ") and "Traceback" not in first
    assert case.says in first


def markdown_table() -> str:
    rows = ["| case | exit | first line |", "|---|---|---|"]
    for case in CASES:
        with tempfile.TemporaryDirectory() as folder:
            code, first = run_case(case, Path(folder))
        first = first.replace(folder, "TMP").replace("|", "\\|")
        rows.append(f"| {case.name} | {code} | `{first}` |")
    return "\n".join(rows)


if __name__ == "__main__":
    print(markdown_table())
