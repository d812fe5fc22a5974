# tinypolicy: train tiny augmented control policies, export them to C, fly them in SIL.
# `make help` lists the targets. The venv is (re)built from pyproject.toml when missing or stale;
# the Debian packages of .ci/apt-packages.txt are installed (as root) or asked for when missing.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
VENV_STAMP := $(VENV)/.installed
APT_LIST := .ci/apt-packages.txt
APT_STAMP := build/.system-packages
CC ?= cc
# the newest train-min run whose name is in the safe set of common/run_name.py (any other
# folder under runs/ is never picked: its name could be shell code)
RUN ?= $(shell ls -td runs/train-min* 2>/dev/null | grep -xE 'runs/[A-Za-z0-9][A-Za-z0-9._-]*' | head -1)
# $(call q,VALUE): VALUE as one single-quoted shell word; every value a user can set (RUN and
# the paths made from it, SEEDS, ...) reaches a recipe's shell line through it
q = '$(subst ','\'',$(1))'
export PYTHONPATH := $(CURDIR)

.DEFAULT_GOAL := help

##@ Main
help: ## list the targets
	@awk 'BEGIN {FS = ":.*##"} /^##@/ {printf "\n%s\n", substr($$0, 5)} \
	     /^[a-zA-Z0-9_-]+:.*##/ {printf "  make %-14s %s\n", $$1, $$2}' $(MAKEFILE_LIST)

demo: $(APT_STAMP) $(VENV_STAMP) ## the main job: train-min, then export-c and sil on that run
	$(MAKE) train-min
	$(MAKE) export-c
	$(MAKE) sil

test: $(APT_STAMP) $(VENV_STAMP) ## run the whole test suite (what CI runs; trains the end-to-end policy once)
	$(PY) -m pytest -q

test-fast: $(APT_STAMP) $(VENV_STAMP) ## the edit-test loop: no training, no slow tests (about 3 minutes here)
	$(PY) -m pytest -q -m "not slow and not e2e" --timeout=120

venv: $(VENV_STAMP) ## create .venv from pyproject.toml (automatic for every target)

system-packages: $(APT_STAMP) ## install the Debian packages in .ci/apt-packages.txt (automatic for demo and test)

# Missing packages (and python3-venv when the interpreter lacks ensurepip): as root apt-get
# installs them; otherwise the one command to run is printed and make stops.
$(APT_STAMP): $(APT_LIST)
	@if ! command -v dpkg-query >/dev/null; then \
	  echo "not a Debian system: install the equivalents of $$(grep -v '^#' $< | xargs)" >&2; \
	else \
	  missing=$$(for p in $$(grep -v '^#' $< | xargs); do \
	    dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q "ok installed" || echo $$p; \
	  done; $(PYTHON) -c "import ensurepip" 2>/dev/null || echo python3-venv); \
	  missing=$$(echo $$missing); \
	  if [ -n "$$missing" ] && [ "$$(id -u)" = 0 ]; then \
	    echo "installing Debian packages: $$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing \
	      >/dev/null || exit 1; \
	  elif [ -n "$$missing" ]; then \
	    echo "missing Debian packages; run:  sudo apt-get install -y $$missing" >&2; exit 1; \
	  fi; \
	fi
	@mkdir -p $(@D) && touch $@

$(VENV_STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	@# setuptools warns on every editable install that local folders may shadow the package:
	@# true of any checkout, and the one line left in a quiet install (issue 20, item 14)
	PYTHONWARNINGS='ignore:Editable installation' $(VENV)/bin/pip install -q -e '.[test,bench]'
	touch $@

##@ Training
train-min: $(VENV_STAMP) ## train the 1x14 augmented actor to >=95% pole-stable success (runs/train-min-*)
	$(PY) -m training --preset train-min

SEEDS ?= 0-9
seed-table: $(VENV_STAMP) ## train-min on seeds 0-9 one after another, table of steps/wall-clock/CPU-s to 95% (runs/seed-table; SEEDS=0-3; run again to continue)
	$(PY) -m training.seed_table --seeds $(call q,$(SEEDS)) --out runs/seed-table

QUADRUPED_SEEDS ?= 0
train-quadruped: $(VENV_STAMP) ## the Mini Cheetah jump: augmented then naive actor, 10M env steps each (~25 min per run here, measured two at a time; run again to resume; QUADRUPED_SEEDS="0 1")
	@for s in $(QUADRUPED_SEEDS); do for p in quadruped-aug quadruped-naive; do \
	  r=; [ -f runs/$$p-s$$s/config.json ] && r=--resume; \
	  $(PY) -m training --preset $$p --seed $$s --name $$p-s$$s $$r || exit $$?; done; done

train: $(VENV_STAMP) ## train with your own options: make train ARGS="--actor-hidden 32 32 --augmentation-group none"
	$(PY) -m training $(ARGS)

evaluate: $(VENV_STAMP) ## deterministic evaluation of a run on 1000 fresh episodes: make evaluate RUN=runs/<name>
	$(PY) -m training.evaluate $(if $(RUN),$(call q,$(RUN)))

render: $(APT_STAMP) $(VENV_STAMP) ## a GIF of 3 evaluation episodes of a run, rendered headless (EGL): make render RUN=runs/<name> [ARGS="--seconds 5"] (build/render/<name>.gif)
	MUJOCO_GL=egl $(PY) -m sim.render $(call q,$(RUN)) $(ARGS)

baseline: $(VENV_STAMP) ## the model-based reference controller (energy pumping + LQR), same success metrics
	$(PY) -m plants.reference_controller

bench: $(VENV_STAMP) ## all benchmarks: env throughput ratio, a fresh train-min to 95%, export parity/cost/latency, SIL
	$(PY) -m sim.bench
	$(PY) -m training --preset train-min --name train-min-bench-$$(date +%Y%m%d-%H%M%S)
	$(MAKE) --no-print-directory bench-export bench-sil "RUN=$$(ls -td runs/train-min* | head -1)"

clean: ## remove build/ (runs/ and .venv are kept)
	rm -rf build

-include export/export.mk
-include firmware/firmware.mk
-include sim/sil/sil.mk
-include reports/reports.mk

# A path that reaches a shell line outside the safe set is refused before any recipe runs (the
# compiler lines of firmware.mk paste POLICY_DIR into flags, where one quote cannot cover it).
unsafe_path = $(shell printf '%s' $(call q,$(1)) | tr -d 'A-Za-z0-9._/+-')
$(foreach v,RUN POLICY_DIR FW_BUILD EXPORT_OUT,$(if $(call unsafe_path,$($(v))),\
  $(error $(v)=$($(v)): only letters, digits and . _ / + - may reach the shell lines)))

.PHONY: help demo test test-fast venv system-packages train-min seed-table train-quadruped train evaluate render baseline bench clean
