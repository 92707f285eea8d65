"""Dask executor: same results as the local computation, on a LocalCluster on 127.0.0.1."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from foreco.errors import ConfigError
from foreco.experiments.dask_executor import DaskExecutor, check_scheduler_address
from foreco.experiments.metrics import longest_run


def _masks() -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [rng.random(200) < p for p in np.linspace(0.05, 0.95, 12)]


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address="127.0.0.1:0") as local:
        yield local


def test_local_cluster_results_equal_local_computation():
    pytest.importorskip("distributed")
    tasks = list(range(30))
    with DaskExecutor(n_workers=2) as executor:
        assert executor.client.scheduler_info()["workers"].__len__() == 2
        got = list(executor.map(math.factorial, tasks))
        masks = _masks()
        runs = list(executor.map(longest_run, masks))
    assert sorted(got) == sorted(math.factorial(n) for n in tasks)
    assert len(got) == len(tasks)
    assert sorted(runs) == sorted(longest_run(m) for m in masks)
    assert executor._client is None and executor._cluster is None  # closed by __exit__


def test_existing_scheduler_by_address(cluster):
    executor = DaskExecutor(address=cluster.scheduler_address)
    try:
        got = list(executor.map(longest_run, _masks()))
        assert sorted(got) == sorted(longest_run(m) for m in _masks())
        assert list(executor.map(math.factorial, [])) == []
        with pytest.raises(ValueError):  # a task's exception comes back to the caller
            list(executor.map(math.factorial, [3, -1]))
    finally:
        executor.close()
        executor.close()  # idempotent
    assert cluster.scheduler_info["workers"]  # an external cluster stays up


def test_equal_tasks_each_run_once(cluster):
    with DaskExecutor(address=cluster.scheduler_address) as executor:
        assert list(executor.map(math.factorial, [5, 5, 5])) == [120, 120, 120]


@pytest.mark.parametrize("address", ["localhost:8786", "http://1.2.3.4:8786", "tcp://", "tcp://host",
                                     "tcp://host:0", "tcp://host:99999", "tcp://a b:1", ""])
def test_malformed_address_raises_config_error(address):
    with pytest.raises(ConfigError, match="tcp://HOST:PORT"):
        DaskExecutor(address=address)


def test_valid_addresses():
    for address in ("tcp://127.0.0.1:8786", "tls://sched.example.org:8786", "tcp://[::1]:8786",
                    "inproc://10.0.0.1/123/1"):
        assert check_scheduler_address(address) == address


@pytest.mark.parametrize("kwargs", [{"n_workers": 0}, {"n_workers": 1.5}, {"threads_per_worker": 0},
                                    {"address": "tcp://h:1", "n_workers": 2}])
def test_bad_arguments_raise_config_error(kwargs):
    with pytest.raises(ConfigError):
        DaskExecutor(**kwargs)


def test_missing_dask_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # makes `import distributed` fail
    with pytest.raises(ConfigError, match=r"pip install 'foreco\[dask\]'"):
        DaskExecutor(n_workers=1)


def test_module_import_does_not_load_dask():
    code = ("import sys, foreco.experiments.dask_executor; "
            "print(','.join(m for m in ('dask', 'distributed') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_sweep_rows_equal_local_executor_rows(tmp_path):
    pytest.importorskip("distributed")
    pytest.importorskip("pyarrow")
    sweep = pytest.importorskip("foreco.experiments.sweep")
    spec = sweep.quick_spec()

    def rows(folder):
        table = sweep.load_results(folder)
        return sorted(table.to_pylist(), key=lambda r: (r["cell_index"], r["repetition"],
                                                        r["policy"]))

    local = sweep.run_sweep(spec, tmp_path / "local", executor=sweep.LocalExecutor(n_workers=1),
                            show_progress=False, report=False)
    with DaskExecutor(n_workers=2) as executor:
        dask = sweep.run_sweep(spec, tmp_path / "dask", executor=executor, show_progress=False,
                               report=False)
    expected, got = rows(local), rows(dask)
    assert len(got) == spec.n_cells * spec.repetitions * len(spec.policies)
    assert got == expected
