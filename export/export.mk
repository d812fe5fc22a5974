# export/: C99 + Eigen export of a run, its cost report, and the parity/latency bench.
# Included by the top-level Makefile, which defines PY, RUN and VENV_STAMP.
EXPORT_OUT ?= build/export

##@ Export
export-c: $(VENV_STAMP) ## C99 + Eigen export of the latest train-min run (RUN=runs/<name> picks another) into build/export/<name>/, prints its cost table
	@test -n $(call q,$(RUN)) || { echo "export-c: no run found: run 'make train-min' first or pass RUN=runs/<name>" >&2; exit 2; }
	$(PY) -m export $(call q,$(RUN)) --out $(call q,$(EXPORT_OUT)/$(notdir $(RUN)))

bench-export: $(VENV_STAMP) ## export parity (C, Eigen, emulated ARM vs torch, >=1e4 inputs), cost, host latency (RUN=... or a fixture actor), the generated C vs emlearn, emx-onnx-cgen and a naive loop, and int8 vs float on the M0+/M4F
	$(PY) -m export.bench $(if $(RUN),--run $(call q,$(RUN)))
	$(PY) -m export.peers
	$(PY) -m export.int8_cost $(if $(RUN),--run $(call q,$(RUN)) --episodes 200)

.PHONY: export-c bench-export
