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
