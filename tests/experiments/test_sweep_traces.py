"""The sweep replaying recorded delay traces (``SweepSpec.delay_traces``) instead of the model:
per-cell traces from a manifest, exact replay, seeds, errors before any work, the config hash
and the report."""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import pytest

from foreco.channel.trace import write_trace_manifest
from foreco.config import load_toml_config
from foreco.data import Trajectory
from foreco.errors import ConfigError, DataError
from foreco.experiments import sweep as sw
from foreco.experiments.sweep_spec import cell_trace_files
from foreco.forecast import VAR, Hold
from foreco.recovery.policy import JointLimits

from ..conftest import smooth_stream

PERIOD = 0.02
N_TEST = 300          # commands of the test data
N_TRACE = 500         # packets of each trace: longer than a run, not a multiple of 3
WIDE = JointLimits((-100.0,) * 6, (100.0,) * 6, (1e3,), (1e6,))


def identity_fk(q: np.ndarray) -> np.ndarray:
    return np.asarray(q)[:, :3]


def lossy_delays(n: int = N_TRACE) -> np.ndarray:
    """Every 3rd packet lost, every 7th (not lost) 45 ms late (> one period), else 2 ms."""
    k = np.arange(n)
    delays = np.full(n, 0.002)
    delays[k % 7 == 0] = 0.045
    delays[k % 3 == 2] = np.inf
    return delays


def write_trace(path, delays, period_s: float = PERIOD):
    lines = ["seq,send_time,recv_time"]
    for k, d in enumerate(delays):
        sent = float(k * period_s)
        lines.append(f"{k},{sent!r},{'' if np.isinf(d) else repr(float(sent + d))}")
    path.write_text("\n".join(lines) + "\n")
    return path


def tiny_spec(folder=None, **kw) -> sw.SweepSpec:
    """Two cells of one robot count: (5, 50 ms, 0.1) and (5, 50 ms, 0.6)."""
    base = dict(robots=(5,), t_if_s=(0.05,), p_if=(0.1, 0.6), repetitions=3,
                policies=("hold", "var"), n_commands=N_TEST)
    base.update(kw)
    return sw.SweepSpec(delay_traces=None if folder is None else str(folder), **base)


@pytest.fixture
def traces(tmp_path):
    """Cell 0 (p_if 0.1): the lossy trace; cell 1 (p_if 0.6, where the model jams most
    commands): a perfect one (every packet 1 ms). The manifest's p_if of cell 1 is off by
    1e-13 relative: matched to 1e-9."""
    folder = tmp_path / "traces"
    folder.mkdir()
    write_trace(folder / "lossy.csv", lossy_delays())
    write_trace(folder / "perfect.csv", np.full(N_TRACE, 0.001))
    write_trace_manifest(folder, [(5, 0.05, 0.1, "lossy.csv"),
                                  (5, 0.05, 0.6 * (1 + 1e-13), "perfect.csv")])
    return folder


@pytest.fixture(scope="module")
def data():
    q = smooth_stream(N_TEST, d=6, seed=3) * 0.5
    test = Trajectory(q, PERIOD)
    return test, {"hold": Hold().fit(test), "var": VAR(lags=3).fit(test)}


def run(spec, data, **kw):
    test, policies = data
    return sw.sweep_in_memory(spec, test, policies, identity_fk, limits=WIDE,
                              show_progress=False, **kw)


def replayed_window(spec, cell_index, repetition, n=N_TEST, size=N_TRACE):
    """Packet indices a run replays: the start is the first draw of its run-seed generator."""
    k = sw.run_index(spec, cell_index, repetition)
    start = int(np.random.default_rng(sw.run_seed_sequence(spec, k)).integers(size))
    return (start + np.arange(n)) % size


def test_perfect_trace_cell_has_no_misses_and_executes_what_was_sent(traces, data):
    spec = tiny_spec(traces)
    result = run(spec, data, cells=[1])
    assert len(result.rows) == spec.repetitions * 2
    for row in result.rows:
        assert (row["robots"], row["t_if_s"], row["p_if"]) == (5, 0.05, 0.6)
        assert row["on_time_fraction"] == 1.0
        assert row["lost_fraction"] == row["late_fraction"] == 0.0
        assert row["longest_miss_run"] == 0
        assert row["rmse_mm"] == row["max_dev_mm"] == row["joint_rmse_rad"] == 0.0
        assert row["arm_rmse_mm"] == 0.0
    # the model of the same cell (5 robots, a 50 ms interferer on 60 % of the time) misses
    model = run(tiny_spec(None), data, cells=[1])
    assert all(r["on_time_fraction"] < 0.9 for r in model.rows)


def test_lossy_cell_misses_are_the_replayed_window_of_its_trace(traces, data):
    spec = tiny_spec(traces)
    result = run(spec, data, cells=[0])
    trace = lossy_delays()
    deadline = PERIOD
    starts = set()
    for row in result.rows:
        window = replayed_window(spec, 0, row["repetition"])
        starts.add(int(window[0]))
        delays = trace[window]
        lost = int(np.count_nonzero(np.isinf(delays)))
        late = int(np.count_nonzero(np.isfinite(delays) & (delays > deadline)))
        assert row["lost_fraction"] * N_TEST == pytest.approx(lost)
        assert row["late_fraction"] * N_TEST == pytest.approx(late)
        assert row["on_time_fraction"] * N_TEST == pytest.approx(N_TEST - lost - late)
        assert row["run_seed"] == sw.run_index(spec, 0, row["repetition"])
        assert row["rmse_mm"] > 0
    assert len(starts) == spec.repetitions   # each repetition its own stretch of the trace
    # hold and var saw the same delays (common random numbers)
    by_rep: dict[int, set] = {}
    for row in result.rows:
        by_rep.setdefault(row["repetition"], set()).add(row["on_time_fraction"])
    assert all(len(v) == 1 for v in by_rep.values())


def test_same_seed_same_rows_another_seed_other_stretches(traces, data):
    spec = tiny_spec(traces)
    first = run(spec, data).rows
    second = run(spec, data).rows
    assert first == second and len(first) == 2 * 3 * 2
    other = run(dataclasses.replace(spec, seed=1), data).rows
    assert [r["rmse_mm"] for r in other if r["p_if"] == 0.1] \
        != [r["rmse_mm"] for r in first if r["p_if"] == 0.1]


@pytest.mark.parametrize("breakage, match", [
    ("missing_cell", r"sweep.delay_traces = '.*': .*manifest.json has no trace for cell "
                     r"\(robots=5, t_if_s=0.05, p_if=0.6\) \(1 of the grid's 2 cells"),
    ("missing_file", r"sweep.delay_traces = '.*': the trace file '.*perfect.csv' of cell "
                     r"\(robots=5, t_if_s=0.05, p_if=0.6\) does not exist"),
    ("not_json", r"sweep.delay_traces = '.*': .*manifest.json: not a valid JSON"),
    ("bad_schema", r"sweep.delay_traces = '.*': .*manifest.json: traces\[1\]: missing key\(s\) "
                   r"\['file'\]"),
    ("no_manifest", r"sweep.delay_traces = '.*': trace folder '.*' has no manifest.json"),
    ("no_folder", r"sweep.delay_traces = '.*': trace folder '.*nowhere' does not exist"),
    ("period", r"sweep.delay_traces = '.*': the trace '.*perfect.csv' of cell \(robots=5, "
               r"t_if_s=0.05, p_if=0.6\) was recorded every 10 ms, but the sweep runs every "
               r"20 ms"),
    ("bad_csv", r"sweep.delay_traces = '.*': the trace of cell \(robots=5, t_if_s=0.05, "
                r"p_if=0.6\): .*perfect.csv: row 3, column 'recv_time': 'abc' is not a number"),
])
def test_bad_trace_folders_fail_before_any_work(traces, data, tmp_path, monkeypatch,
                                                breakage, match):
    folder = traces
    manifest = traces / "manifest.json"
    if breakage == "missing_cell":
        write_trace_manifest(traces, [(5, 0.05, 0.1, "lossy.csv")])
    elif breakage == "missing_file":
        (traces / "perfect.csv").unlink()
    elif breakage == "not_json":
        manifest.write_text("{not json")
    elif breakage == "bad_schema":
        doc = json.loads(manifest.read_text())
        del doc["traces"][1]["file"]
        manifest.write_text(json.dumps(doc))
    elif breakage == "no_manifest":
        manifest.unlink()
    elif breakage == "no_folder":
        folder = tmp_path / "nowhere"
    elif breakage == "period":
        write_trace(traces / "perfect.csv", np.full(N_TRACE, 0.001), period_s=0.01)
    elif breakage == "bad_csv":
        (traces / "perfect.csv").write_text("send_time,recv_time\n0,0.001\n0.02,abc\n")
    spec = tiny_spec(folder)
    error = DataError if breakage == "bad_csv" else ConfigError

    def no_work(*args, **kw):
        raise AssertionError("work started before the traces were checked")

    monkeypatch.setattr(sw, "make_context", no_work)
    monkeypatch.setattr(sw, "cell_rows", no_work)
    with pytest.raises(error, match=match):
        run(spec, data)
    out = tmp_path / "out"
    with pytest.raises(error, match=match):
        sw.run_sweep(spec, out, executor=_InProcess(), show_progress=False, report=False)
    assert not out.exists()      # nothing written: not even spec.json


class _InProcess:
    def map(self, fn, tasks):
        for task in tasks:
            yield fn(task)


def test_delay_traces_from_toml_and_a_bad_value(tmp_path, traces):
    path = tmp_path / "s.toml"
    path.write_text(f"robots = [5]\nt_if_s = [0.05]\np_if = [0.1, 0.6]\n"
                    f"delay_traces = {json.dumps(str(traces))}\n")
    spec = load_toml_config(sw.SweepSpec, path)
    assert spec.delay_traces == str(traces)
    assert [p.name for p in cell_trace_files(spec)] == ["lossy.csv", "perfect.csv"]
    path.write_text("delay_traces = 5\n")
    with pytest.raises(ConfigError, match="sweep.delay_traces must be the path of a trace "
                                          "folder .* got 5"):
        load_toml_config(sw.SweepSpec, path)


def test_default_hash_unchanged_and_traces_enter_the_hash(traces):
    assert sw.spec_hash(sw.SweepSpec()) == "e55d188064d2"
    assert sw.spec_hash(sw.SweepSpec(delay_traces=None)) == "e55d188064d2"
    plain = tiny_spec(None)
    with_traces = tiny_spec(traces)
    h = sw.spec_hash(with_traces)
    assert h != sw.spec_hash(plain) and sw.spec_hash(with_traces) == h
    assert json.loads(sw.spec_json(with_traces))["spec"]["delay_traces"] == str(traces)
    # one packet of one trace changes: a new hash (size kept, mtime moved on explicitly)
    path = traces / "perfect.csv"
    text = path.read_text()
    changed = text.replace(",0.02,0.021\n", ",0.02,0.022\n", 1)
    assert changed != text and len(changed) == len(text)
    stat = path.stat()
    path.write_text(changed)
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))
    h2 = sw.spec_hash(with_traces)
    assert h2 != h
    # the mapping counts too: the same two files swapped between the cells
    write_trace_manifest(traces, [(5, 0.05, 0.1, "perfect.csv"), (5, 0.05, 0.6, "lossy.csv")])
    assert sw.spec_hash(with_traces) not in (h, h2)


def test_a_sweep_on_traces_and_its_report(traces, tmp_path):
    """The whole driver (run_cell in a task, Parquet, report) on synthetic data."""
    spec = tiny_spec(traces, repetitions=1, n_commands=400,
                     cache_dir=str(tmp_path / "cache"))
    folder = sw.run_sweep(spec, tmp_path / "out", executor=_InProcess(), show_progress=False)
    rows = sw.load_results(folder).to_pylist()
    assert len(rows) == 2 * 2
    perfect = [r for r in rows if r["p_if"] == 0.6]
    lossy = [r for r in rows if r["p_if"] == 0.1]
    assert all(r["on_time_fraction"] == 1.0 and r["rmse_mm"] == 0.0 for r in perfect)
    window = replayed_window(spec, 0, 0, n=400)
    lost = int(np.count_nonzero(np.isinf(lossy_delays()[window])))
    assert all(r["lost_fraction"] * 400 == pytest.approx(lost) for r in lossy)
    report = (folder / "report.md").read_text()
    assert f"- delays: recorded traces, one per cell, from `{traces}`" in report
    assert "manifest.json" in report and "the 802.11 model and the AP queue were not used" in report
    assert "the 802.11 model, the queue, the deadline" not in report


def test_each_trace_is_loaded_once_per_process(traces, data, monkeypatch):
    import foreco.channel.trace as trace_module

    calls = []
    original = trace_module.load_delay_trace

    def counting(path, *args, **kw):
        calls.append(os.path.basename(path))
        return original(path, *args, **kw)

    monkeypatch.setattr(trace_module, "load_delay_trace", counting)
    spec = tiny_spec(traces)
    run(spec, data)                                # the check, then both cells
    run(spec, data)
    sw.cell_rows(spec, sw.make_context(data[0], data[1], identity_fk, WIDE), 0)
    assert sorted(calls) == ["lossy.csv", "perfect.csv"]
