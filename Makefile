# tinypolicy: train tiny augmented control policies, export them to C, fly them in SIL.
# `make help` lists the targets. The venv is (re)built from pyproject.toml when missing or stale.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
VENV_STAMP := $(VENV)/.installed
CC ?= cc
RUN ?= $(shell ls -td runs/train-min* 2>/dev/null | head -1)
export PYTHONPATH := $(CURDIR)

.DEFAULT_GOAL := help

##@ Main
help: ## list the targets
	@awk 'BEGIN {FS = ":.*##"} /^##@/ {printf "\n%s\n", substr($$0, 5)} \
	     /^[a-zA-Z0-9_-]+:.*##/ {printf "  make %-14s %s\n", $$1, $$2}' $(MAKEFILE_LIST)

demo: $(VENV_STAMP) ## the main job: train-min, then export-c and sil on that run
	$(MAKE) train-min
	$(MAKE) export-c
	$(MAKE) sil

test: $(VENV_STAMP) ## run the whole test suite (what CI runs)
	$(PY) -m pytest -q

venv: $(VENV_STAMP) ## create .venv from pyproject.toml (automatic for every target)

$(VENV_STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q -e '.[test]'
	touch $@

##@ Training
train-min: $(VENV_STAMP) ## train the 1x14 augmented actor to >=95% pole-stable success (runs/train-min-*)
	$(PY) -m training --preset train-min

train: $(VENV_STAMP) ## train with your own options: make train ARGS="--actor-hidden 32 32 --augmentation-group none"
	$(PY) -m training $(ARGS)

evaluate: $(VENV_STAMP) ## deterministic evaluation of a run on 1000 fresh episodes: make evaluate RUN=runs/<name>
	$(PY) -m training.evaluate $(RUN)

baseline: $(VENV_STAMP) ## the model-based reference controller (energy pumping + LQR), same success metrics
	$(PY) -m plants.reference_controller

bench: $(VENV_STAMP) ## all benchmarks: env throughput ratio, a fresh train-min to 95%, export parity/cost/latency, SIL
	$(PY) -m sim.bench
	$(PY) -m training --preset train-min --name train-min-bench-$$(date +%Y%m%d-%H%M%S)
	$(MAKE) --no-print-directory bench-export bench-sil RUN=$$(ls -td runs/train-min* | head -1)

clean: ## remove build/ (runs/ and .venv are kept)
	rm -rf build

-include export/export.mk
-include firmware/firmware.mk
-include reports/reports.mk

.PHONY: help demo test venv train-min train evaluate baseline bench clean
