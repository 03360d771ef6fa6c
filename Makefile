# One-command entry points (see README.md):
#   make demo   set up everything, check, compile and draw the tasks, then a short toy training run
#   make test   set up everything, then run the test suite
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup demo test bench clean system-deps

setup: $(STAMP) system-deps

# torch first, pinned to the CPU build (a bare `torch` would pull CUDA wheels).
$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null || { echo "error: $(PYTHON) not found; install Python >= 3.11"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[rl,jax,ray,tune,report,dev]"
	@touch $(STAMP)

# Graphviz's `dot` draws PNG/SVG/PDF diagrams (.dot output works without it).
system-deps:
	@command -v dot >/dev/null || { \
	  if command -v apt-get >/dev/null && [ "$$(id -u)" = 0 ]; then \
	    echo "installing graphviz with apt-get"; \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq graphviz >/dev/null) \
	      || echo "warning: could not install graphviz; diagrams other than .dot will fail"; \
	  else \
	    echo "warning: Graphviz 'dot' not found; install it (apt-get install graphviz / brew install graphviz) to draw PNG/SVG/PDF"; \
	  fi; }

demo: setup
	mkdir -p out
	$(VENV)/bin/rmc check tasks/half_cheetah/*.rm tasks/ant/*.rm
	$(VENV)/bin/rmc compile tasks/half_cheetah/task1.rm --summary
	$(VENV)/bin/rmc check --equiv tasks/half_cheetah/task1.rm examples/reference/legacy_rm/half_cheetah_t1.txt --rename c=at_b,d=at_a
	for f in tasks/half_cheetah/*.rm tasks/ant/*.rm; do \
	  d=$$(basename $$(dirname $$f)); n=$$(basename $$f .rm); \
	  $(VENV)/bin/rmc render $$f -o out/$${d}_$${n}.png || exit 1; done
	@echo "diagrams in out/"
	rm -rf out/toy-sac-crm
	$(VENV)/bin/rmc train --config examples/toy_sac_crm.yaml --out out/toy-sac-crm
	$(VENV)/bin/rmc eval out/toy-sac-crm --episodes 3
	$(VENV)/bin/rmc sweep examples/studies/toy.yaml --out out/toy-study
	$(VENV)/bin/rmc report out/toy-study -o out/toy-report
	@echo "study figures and summary in out/toy-report/"

test: setup
	$(PY) -m pytest

bench: setup
	$(PY) -m pip install -q -e ".[bench]"
	$(PY) benchmarks/compile_speed.py
	$(PY) benchmarks/machine_steps.py
	$(PY) benchmarks/env_overhead.py
	$(PY) benchmarks/declared_quantities_overhead.py
	$(PY) benchmarks/learner_speed.py
	$(PY) benchmarks/denormal_speed.py

clean:
	rm -rf $(VENV) out .pytest_cache .hypothesis
