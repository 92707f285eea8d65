# foreco: two commands get you going (see README.md).
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip
STAMP  := $(VENV)/.installed

.PHONY: demo test test-ns3 bench install clean

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip

# one install with every extra the demo, tests and benchmarks need
$(STAMP): pyproject.toml | $(VENV)/bin/python
	$(PIP) install --quiet -e '.[test,bench]'
	@touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/foreco demo

# two worker processes (the CI machine has 2 cores), a test file per worker: 5 min instead of
# 13.5 serially (measured, issue 15); plain `pytest` stays serial
test: $(STAMP)
	$(PY) -m pytest -n 2 --dist loadfile

# the ns-3 backend's tests, in an environment of their own (the ns3 wheel is ~520 MB)
NS3_VENV ?= .venv-ns3
test-ns3:
	test -x $(NS3_VENV)/bin/python || $(PYTHON) -m venv $(NS3_VENV)
	$(NS3_VENV)/bin/python -m pip install --quiet -e '.[ns3]' 'pytest>=8' 'hypothesis>=6.100'
	$(NS3_VENV)/bin/python -m pytest tests/channel/test_ns3_backend.py -o addopts= -rs

bench: $(STAMP)
	$(PY) benchmarks/bench_var.py
	$(PY) benchmarks/bench_fk.py
	$(PY) benchmarks/bench_queue.py
	$(PY) benchmarks/bench_recovery.py
	$(PY) benchmarks/bench_sweep.py
	$(PY) benchmarks/bench_forecasters.py
	$(PY) benchmarks/bench_live.py --duration 20
	$(PY) benchmarks/bench_transports.py --duration 20
	$(PY) benchmarks/bench_tick.py
	$(PY) benchmarks/bench_load.py --duration 20

clean:
	rm -rf $(VENV) $(NS3_VENV) results .cache build *.egg-info src/*.egg-info
