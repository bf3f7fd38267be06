# Set-up, demo and tests on a fresh machine with nothing but Python 3.11.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: install demo test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	# torch's CPU build first (a plain `torch` requirement would pull a CUDA build of several GB)
	$(PY) -m pip install --quiet --disable-pip-version-check torch==2.13.0
	$(PY) -m pip install --quiet --disable-pip-version-check -e ".[plots,progress,dev,ray,zoo,contrib]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(PY) examples/demo_world.py --no-train
	$(VENV)/bin/sb3-mc train --env GridWorld4x3-v0 --n-envs 64 --timesteps 2000000 --seed 0 --save runs/mc_4x3 \
		--log-dir runs/mc_4x3_log
	$(VENV)/bin/sb3-mc show runs/mc_4x3 --png runs/mc_4x3.png
	$(VENV)/bin/sb3-mc evaluate runs/mc_4x3 --episodes 1000

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

test: lint
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) bench/bench_vecenv.py

clean:
	rm -rf $(VENV) build *.egg-info
