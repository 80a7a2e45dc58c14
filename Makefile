# Two commands on a fresh machine: `make serve` and `make test`. Each creates the virtual environment first.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: serve demo test test-all lint bench bench-service table1 clean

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

# The service's speed goals under wrk (apt-get install wrk), 3 back-to-back repeats, ~6 min.
bench-service: $(STAMP)
	$(PY) benchmarks/service_wrk.py --seconds 6 --repeats 3

# The paper's Table I on our simulator (issue 6): 8 methods x 100 episodes, global and local view, ~10 min.
TABLE1 = a_star,rrt_star,vo,ddpg,sac,diffusion_only,diffusion_rl,diffusion_rl_map
table1: $(STAMP)
	for view in global local; do \
	  $(PY) -m sim.bench --plugin models.bench_methods --methods $(TABLE1) --view $$view --episodes 100 \
	    --workers 2 --out benchmarks/results/table1_$$view || exit 1; \
	  $(PY) -m sim.bench --plugin models.bench_methods --methods diffusion_rl_det,diffusion_rl_map_det \
	    --view $$view --episodes 100 --workers 2 --out benchmarks/results/table1_$${view}_det || exit 1; \
	done
	$(PY) benchmarks/table1.py benchmarks/results

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache
