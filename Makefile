# Two commands on a fresh machine: `make serve` and `make test`. Each creates the virtual environment first.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: serve demo test test-all system-packages lint bench bench-service table1 table2 fit train-all clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[service,dev,rl,cluster]'
	# compile every kernel a request or a vector batch runs into numba's cache, once (service/warm.py)
	$(PY) -m service.warm
	touch $(STAMP)

# The API on 127.0.0.1:8000 (DRP_HOST, DRP_PORT and every DRP_* setting apply) with the shipped checkpoints and
# the SQLite store under var/.
serve: $(STAMP)
	$(PY) -m service

demo: $(STAMP)
	$(PY) -m sim run --domain prisoner_escape --policy straight --episodes 5 --render out/demo

# The Debian packages the tests use (deploy/system_packages.sh: installed when missing, as root; else named).
system-packages:
	bash deploy/system_packages.sh

test: $(STAMP) system-packages
	$(PY) -m ruff check .
	$(PY) -m pytest -q -n 2

# Also the tests marked slow (pyproject.toml): seconds-long runs of every builder and trainer, the long sweeps.
test-all: $(STAMP) system-packages
	$(PY) -m ruff check .
	$(PY) -m pytest -q -n 2 -m ''

bench: $(STAMP)
	$(PY) benchmarks/sim_speed.py

# The service's speed goals under wrk (apt-get install wrk), 3 back-to-back repeats, ~6 min.
bench-service: $(STAMP)
	$(PY) benchmarks/service_wrk.py --seconds 6 --repeats 3

# The paper's Table I on our simulator: 8 methods, global and local view, on two seed sets: the paper's (100
# episodes from 1,000,001) and a held-out set no choice was ever made on (300 episodes from 8,000,001, folders
# *_heldout). `make table1 DOMAIN=narco_interdiction` for Narco (folders narco_table1_*). About 10 min a domain.
TABLE1 = a_star,rrt_star,vo,ddpg,sac,diffusion_only,diffusion_rl,diffusion_rl_map
DOMAIN ?= prisoner_escape
PREFIX = $(if $(filter narco_interdiction,$(DOMAIN)),narco_,)
table1: $(STAMP)
	for set in "1000001 100 " "8000001 300 _heldout"; do set -- $$set; \
	  for view in global local; do \
	    $(PY) -m sim.bench --domain $(DOMAIN) --plugin models.learned_methods --methods $(TABLE1) --view $$view \
	      --episodes $$2 --first-seed $$1 --workers 2 --out benchmarks/results/$(PREFIX)table1_$$view$$3 || exit 1; \
	    $(PY) -m sim.bench --domain $(DOMAIN) --plugin models.learned_methods \
	      --methods diffusion_rl_det,diffusion_rl_map_det --view $$view --episodes $$2 --first-seed $$1 --workers 2 \
	      --out benchmarks/results/$(PREFIX)table1_$${view}_det$$3 || exit 1; \
	    $(PY) -m sim.bench --domain $(DOMAIN) --plugin models.learned_methods \
	      --methods diffusion_rl_replan,diffusion_rl_map_replan --view $$view --episodes $$2 --first-seed $$1 \
	      --workers 2 --out benchmarks/results/$(PREFIX)table1_$${view}_replan$$3 || exit 1; \
	  done; \
	  $(PY) benchmarks/table1.py benchmarks/results --domain $(DOMAIN) --suffix "$$3"; \
	done

# The paper's Table II: a new sensor layout, only the costmap rebuilt (Algorithm 3; built once, `rm` it to rebuild),
# the planner and the low level reused; the original costmap as an extra row. Both seed sets, as Table I (folders
# table2_<domain>[_heldout], the table in table2.md). `make table2 DOMAIN=narco_interdiction` for Narco's sensors.
VARIANT = $(if $(filter narco_interdiction,$(DOMAIN)),narco_interdiction_new_sensors,prisoner_escape_new_cameras)
T2 = benchmarks/results/table2_$(if $(filter narco_interdiction,$(DOMAIN)),narco,prisoner)
table2: $(STAMP)
	test -f models/checkpoints/$(VARIANT)_costmap.safetensors || \
	  $(PY) -m models.costmap --domain $(VARIANT) --episodes 1500 --batch 250 --threads 1
	for set in "1000001 100 " "8000001 300 _heldout"; do set -- $$set; \
	  $(PY) -m sim.bench --domain $(VARIANT) --plugin models.learned_methods --methods $(TABLE1) --view global \
	    --episodes $$2 --first-seed $$1 --workers 2 --out $(T2)$$3 || exit 1; \
	  $(PY) -m sim.bench --domain $(VARIANT) --plugin models.learned_methods --methods diffusion_rl_map_old_costmap \
	    --view global --episodes $$2 --first-seed $$1 --workers 2 --out $(T2)$$3_old_costmap || exit 1; \
	  $(PY) benchmarks/table2.py $(T2)$$3 --extra $(T2)$$3_old_costmap > $(T2)$$3/table2.md || exit 1; \
	done

# Fit the whole hierarchy to a world file (docs/worlds.md): `make fit WORLD=worlds/harbour.toml` writes the bundle
# bundles/harbour (world copy, checkpoints, costmap, report.md) in about BUDGET minutes on 2 cores; `make serve`
# then serves it. Stages whose inputs did not change are skipped, an interrupted fit resumes.
WORLD ?= worlds/harbour.toml
BUDGET ?= 45
fit: $(STAMP)
	$(PY) -m models.fit $(WORLD) --out bundles/$(basename $(notdir $(WORLD))) --budget-minutes $(BUDGET)

# Rebuild every shipped bundle from scratch (BUDGET minutes each), then the paper domains' cheap artifacts in
# models/checkpoints by the commands their manifests record (costmaps, calibrations, training support: minutes).
# Their trained networks take hours each on two cores: `python -m models.rebuild` lists their commands.
# `python -m models.rebuild --check` reruns the cheap ones into a temporary folder and compares them instead.
train-all: $(STAMP)
	for world in bundles/*/world.toml; do \
	  $(PY) -m models.fit $$world --out $$(dirname $$world) --budget-minutes $(BUDGET) --force || exit 1; \
	done
	$(PY) -m models.rebuild --in-place

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache
