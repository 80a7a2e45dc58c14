# Two commands on a fresh machine: `make serve` and `make test`. Each creates the virtual environment first.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: serve demo test test-all lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# The API on 127.0.0.1:8000 with the shipped checkpoints and the SQLite store under var/ (DRP_* to configure).
serve: $(STAMP)
	$(PY) -m service --host 127.0.0.1 --port 8000

demo: $(STAMP)
	$(PY) -m sim run --domain prisoner_escape --policy straight --episodes 5 --render out/demo

test: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m pytest -q -n 2

test-all: $(STAMP)
	$(PY) -m pytest -q -n 2 -m ''

bench: $(STAMP)
	$(PY) benchmarks/sim_speed.py

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache
