"""Recorded delay traces: parsing, ordering, losses, replay, readable errors."""

from __future__ import annotations

import numpy as np
import pytest

from foreco.channel.trace import load_delay_trace, trace_delays
from foreco.errors import ConfigError, DataError


def write(tmp_path, text, name="trace.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_delays_losses_and_period(tmp_path):
    path = write(tmp_path, "seq,send_time,recv_time\n2,40,47\n0,0,3\n1,20,\n3,60,90.5\n")
    trace = load_delay_trace(path, time_unit="ms")
    np.testing.assert_allclose(trace.delays_s, [0.003, np.inf, 0.007, 0.0305])
    assert trace.period_s == pytest.approx(0.02) and trace.loss_fraction == 0.25


def test_replay_wraps_and_random_start_is_seeded(tmp_path):
    path = write(tmp_path, "send_time,recv_time\n0,0.001\n0.02,0.025\n0.04,lost\n")
    trace = load_delay_trace(path)
    np.testing.assert_allclose(trace_delays(trace, 5, start=1), [0.005, np.inf, 0.001, 0.005, np.inf])
    a = trace_delays(trace, 7, rng=np.random.default_rng(4))
    b = trace_delays(trace, 7, rng=np.random.default_rng(4))
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ConfigError, match="start"):
        trace_delays(trace, 3, start=3)
    with pytest.raises(ConfigError, match="start"):
        trace_delays(trace, 3, start=1.5)
    with pytest.raises(ConfigError, match="recorded every 20 ms, not every 10 ms"):
        trace_delays(trace, 3, period_s=0.01)
    assert trace_delays(trace, 3, period_s=0.02).shape == (3,)


@pytest.mark.parametrize("text, match", [
    ("send,recv_time\n0,1\n1,2\n", "missing column 'send_time'"),
    ("send_time,recv_time\n0,1\n0.02,abc\n", r"row 3, column 'recv_time': 'abc' is not a number"),
    ("send_time,recv_time\n0,1\n0,2\n", r"row 3, column 'send_time': send times must increase"),
    ("send_time,recv_time\n0,1\n1,0.5\n", "row 3: received at 0.5 before it was sent"),
    ("send_time,recv_time\n0,1\n", "at least 2 packets"),
    ("send_time,recv_time\n0,1\n1\n", "row 3, column 'recv_time': the row has too few fields"),
])
def test_bad_traces_name_row_and_column(tmp_path, text, match):
    with pytest.raises(DataError, match=match):
        load_delay_trace(write(tmp_path, text))


def test_missing_file_and_unit(tmp_path):
    with pytest.raises(DataError, match="does not exist"):
        load_delay_trace(tmp_path / "none.csv")
    with pytest.raises(ConfigError, match="time_unit"):
        load_delay_trace(write(tmp_path, "send_time,recv_time\n0,1\n1,2\n"), time_unit="h")


# ---------------------------------------------------------------------------------------------
# the manifest of a trace folder (one trace per sweep cell)
# ---------------------------------------------------------------------------------------------
def _folder(tmp_path, names=("a.csv", "b.csv")):
    folder = tmp_path / "traces"
    folder.mkdir(exist_ok=True)
    for name in names:
        write(folder, "send_time,recv_time\n0,0.001\n0.02,0.021\n", name)
    return folder


def test_manifest_round_trip_and_float_tolerance(tmp_path):
    import json

    from foreco.channel.trace import find_cell_trace, read_trace_manifest, write_trace_manifest

    folder = _folder(tmp_path)
    path = write_trace_manifest(folder, [(5, 0.01, 0.1, "a.csv"), (25, 2.35e-5, 0.9, "b.csv")])
    assert path == folder / "manifest.json"
    assert [p.name for p in folder.iterdir() if p.name.startswith(".")] == []  # no temp left
    doc = json.loads(path.read_text())
    assert doc["format"] == "foreco-delay-traces" and doc["version"] == 1
    manifest = read_trace_manifest(folder)
    assert manifest == {(5, 0.01, 0.1): folder / "a.csv", (25, 2.35e-5, 0.9): folder / "b.csv"}
    assert find_cell_trace(manifest, 5, 0.010000000001, 0.1) == folder / "a.csv"
    assert find_cell_trace(manifest, 25, 2.35e-5, 0.9 * (1 + 5e-10)) == folder / "b.csv"
    assert find_cell_trace(manifest, 5, 0.0101, 0.1) is None           # 1 % off: another cell
    assert find_cell_trace(manifest, 15, 0.01, 0.1) is None


def test_manifest_writer_refuses_bad_entries(tmp_path):
    from foreco.channel.trace import write_trace_manifest

    folder = _folder(tmp_path)
    with pytest.raises(ConfigError, match=r"entry 1: cell \(5, 0.010000000001, 0.1\) is "
                                          r"already entry 0"):
        write_trace_manifest(folder, [(5, 0.01, 0.1, "a.csv"), (5, 0.010000000001, 0.1, "b.csv")])
    with pytest.raises(ConfigError, match=r"entry 0: trace file '.*nope.csv' does not exist"):
        write_trace_manifest(folder, [(5, 0.01, 0.1, "nope.csv")])
    with pytest.raises(ConfigError, match="entry 0: 'p_if' must be in"):
        write_trace_manifest(folder, [(5, 0.01, 1.5, "a.csv")])
    with pytest.raises(ConfigError, match="entry 0: 'robots' must be an int"):
        write_trace_manifest(folder, [(2.5, 0.01, 0.1, "a.csv")])
    with pytest.raises(ConfigError, match="inside the trace folder"):
        write_trace_manifest(folder, [(5, 0.01, 0.1, "../a.csv")])
    with pytest.raises(ConfigError, match=r"expected \(robots, t_if_s, p_if, filename\)"):
        write_trace_manifest(folder, [(5, 0.01, "a.csv")])
    with pytest.raises(ConfigError, match="at least one entry"):
        write_trace_manifest(folder, [])
    assert not (folder / "manifest.json").exists()     # nothing written by a refused call
    # a file written later is fine with check_files=False
    write_trace_manifest(folder, [(5, 0.01, 0.1, "later.csv")], check_files=False)
    assert (folder / "manifest.json").is_file()


@pytest.mark.parametrize("text, match", [
    ("{oops", "not a valid JSON trace manifest"),
    ("[]", "a trace manifest is a JSON object, got list"),
    ('{"format": "x", "version": 1, "traces": []}', "'format' must be 'foreco-delay-traces'"),
    ('{"format": "foreco-delay-traces", "version": 2, "traces": []}', "unsupported 'version' 2"),
    ('{"format": "foreco-delay-traces", "version": 1, "traces": []}', "'traces' must be a "
                                                                      "non-empty list"),
    ('{"format": "foreco-delay-traces", "version": 1, "traces": [{"robots": 5, "t_if_s": 0.01,'
     ' "p_if": 0.1}]}', r"traces\[0\]: missing key\(s\) \['file'\]"),
    ('{"format": "foreco-delay-traces", "version": 1, "traces": [{"robots": 5, "t_if_s": "x",'
     ' "p_if": 0.1, "file": "a.csv"}]}', r"traces\[0\]: 't_if_s' must be a finite number"),
    ('{"format": "foreco-delay-traces", "version": 1, "traces": [{"robots": 5, "t_if_s": 0.01,'
     ' "p_if": 0.1, "file": "a.csv"}, {"robots": 5, "t_if_s": 0.01, "p_if": 0.1, "file": '
     '"b.csv"}]}', r"traces\[1\]: cell \(5, 0.01, 0.1\) is listed twice"),
    ('{"format": "foreco-delay-traces", "version": 1, "traces": [{"robots": 5, "t_if_s": 0.01,'
     ' "p_if": 0.1, "file": "/etc/passwd"}]}', "must be a path inside the trace folder"),
])
def test_malformed_manifests_name_the_file_and_entry(tmp_path, text, match):
    from foreco.channel.trace import read_trace_manifest

    folder = _folder(tmp_path)
    (folder / "manifest.json").write_text(text)
    with pytest.raises(DataError, match=match) as info:
        read_trace_manifest(folder)
    assert "manifest.json" in str(info.value)


def test_manifest_folder_errors(tmp_path):
    from foreco.channel.trace import read_trace_manifest

    with pytest.raises(ConfigError, match="does not exist"):
        read_trace_manifest(tmp_path / "none")
    with pytest.raises(ConfigError, match="is a file, not a folder"):
        read_trace_manifest(write(tmp_path, "x"))
    with pytest.raises(ConfigError, match="has no manifest.json"):
        read_trace_manifest(_folder(tmp_path))
