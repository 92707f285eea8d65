# foreco: two commands get you going (see README.md).
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip
STAMP  := $(VENV)/.installed

.PHONY: demo test bench install clean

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

test: $(STAMP)
	$(PY) -m pytest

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
	rm -rf $(VENV) results .cache build *.egg-info src/*.egg-info
