# reports/: the thesis's cartpole experiments as Ray sweeps, and reports/cartpole/REPORT.md.
# Included by the top-level Makefile, which defines PY and VENV_STAMP.
# Budgets (reports/experiments.py): local (default, this 2-core machine, about 4 hours from scratch), full (FULL=1:
# thesis-like, for a cluster: RAY_ADDRESS=ray://host:10001 make report FULL=1), quick (smoke).
REPORT_BUDGET := $(if $(FULL),full,local)
REPORT_OUT ?= reports/cartpole
REPORT_QUICK_DIR ?= build/report-quick
REPORT_ARGS ?=
# CARRY=reports/cartpole: trials matching a row of that report's committed tables are not re-run
# (reports/carry.py), e.g. to add seeds or experiments to the committed sweep without its folders
CARRY ?=
CARRY_ARGS = $(if $(CARRY),--carry-over $(call q,$(CARRY)))

##@ Reports
report: $(VENV_STAMP) ## run (or resume) the cartpole sweeps on Ray and write reports/cartpole/REPORT.md (FULL=1: thesis-like budget; CARRY=reports/cartpole: keep its committed trials)
	$(PY) -m reports all --budget $(REPORT_BUDGET) --out $(call q,$(REPORT_OUT)) $(CARRY_ARGS) $(REPORT_ARGS)

report-only: $(VENV_STAMP) ## rebuild REPORT.md, tables and figures from the finished trials, without training
	$(PY) -m reports report --budget $(REPORT_BUDGET) --out $(call q,$(REPORT_OUT)) $(CARRY_ARGS) $(REPORT_ARGS)

report-tables: $(VENV_STAMP) ## rebuild REPORT.md and figures from the tables committed beside it (no trial folders needed)
	$(PY) -m reports report --budget $(REPORT_BUDGET) --out $(call q,$(REPORT_OUT)) --from-tables $(REPORT_ARGS)

report-plan: $(VENV_STAMP) ## list the trials `make report` would run, and its budget
	$(PY) -m reports plan --budget $(REPORT_BUDGET) $(REPORT_ARGS)

# A quick report's folder, made afresh: removed only when it is a quick report's (its marker
# names that kind, as common/outputs.py writes it, or is an older quick report's empty one, or
# there is no marker but REPORT.md); an export's or a SIL output's marker is another kind's,
# never removed here. $(1): the folder, $(2): the target that says so.
REPORT_QUICK_MARK := written by tinypolicy as a quick report; the tool may replace this folder
define fresh_quick_report
	@d=$(call q,$(1)); m="$$d/.tinypolicy-output"; \
	if [ -L "$$d" ] || { [ -e "$$d" ] && [ -n "$$(ls -A "$$d")" ] \
	  && ! { [ -f "$$m" ] && { [ ! -s "$$m" ] || grep -qxF '$(REPORT_QUICK_MARK)' "$$m"; }; } \
	  && ! { [ ! -e "$$m" ] && [ -f "$$d/REPORT.md" ]; }; }; then \
	  echo "$(2): $$d holds files it did not write; refusing to remove it" >&2; exit 2; fi
	rm -rf $(call q,$(1)) && mkdir -p $(call q,$(1)) \
	  && echo '$(REPORT_QUICK_MARK)' > $(call q,$(1)/.tinypolicy-output)
endef

report-quick: $(VENV_STAMP) ## smoke version of `make report` (toy budget, minutes) into build/report-quick/
	$(call fresh_quick_report,$(REPORT_QUICK_DIR),report-quick)
	$(PY) -m reports all --budget quick --sweep-dir $(call q,$(REPORT_QUICK_DIR)/sweep) --out $(call q,$(REPORT_QUICK_DIR)) --no-progress $(REPORT_ARGS)

QUADRUPED_RUNS ?= $(sort $(wildcard runs/quadruped-aug-s* runs/quadruped-naive-s*))
QUADRUPED_RUNS_Q = $(foreach r,$(filter-out %.log,$(QUADRUPED_RUNS)),$(call q,$(r)))
compare-quadruped: $(VENV_STAMP) ## the Mini Cheetah jump, augmented vs naive at equal env steps, from the metrics.csv of the runs of `make train-quadruped` (reports/quadruped/compare.md)
	@[ -n "$(strip $(QUADRUPED_RUNS_Q))" ] || { echo "error: no runs/quadruped-* folders: run make train-quadruped first"; exit 2; }
	$(PY) -m reports.quadruped_compare $(QUADRUPED_RUNS_Q) --out reports/quadruped

# The thesis's quadruped experiments (issue 23): augmented vs naive x 5 seeds, the kinematics-only
# and forces-only knockouts x 3, in the same sweep machinery (runs/sweeps/quadruped-<budget>/).
# ADOPT="runs/quadruped-aug-s0 ...": hand-trained runs with a planned trial's config are copied
# in as that trial and finished there, not retrained (`make report-quadruped-plan` lists them).
QUADRUPED_OUT ?= reports/quadruped
QUADRUPED_QUICK_DIR ?= build/report-quadruped-quick
ADOPT ?=
ADOPT_ARGS = $(if $(strip $(ADOPT)),--adopt $(foreach r,$(ADOPT),$(call q,$(r))))
report-quadruped: $(VENV_STAMP) ## the thesis's quadruped experiments on Ray (resumable; FULL=1 for a cluster; ADOPT="runs/..." keeps hand-trained runs), then reports/quadruped/REPORT.md
	$(PY) -m reports all --system quadruped --budget $(REPORT_BUDGET) --out $(call q,$(QUADRUPED_OUT)) $(ADOPT_ARGS) $(REPORT_ARGS)

report-quadruped-plan: $(VENV_STAMP) ## list the trials `make report-quadruped` would run, and the runs/quadruped-* it could adopt
	$(PY) -m reports plan --system quadruped --budget $(REPORT_BUDGET) $(ADOPT_ARGS) $(REPORT_ARGS)

report-quadruped-only: $(VENV_STAMP) ## rebuild reports/quadruped/ from the quadruped sweep's finished trials, without training
	$(PY) -m reports report --system quadruped --budget $(REPORT_BUDGET) --out $(call q,$(QUADRUPED_OUT)) $(REPORT_ARGS)

report-quadruped-quick: $(VENV_STAMP) ## smoke version of `make report-quadruped` (4 toy trials, about a minute) into build/report-quadruped-quick/
	$(call fresh_quick_report,$(QUADRUPED_QUICK_DIR),report-quadruped-quick)
	$(PY) -m reports all --system quadruped --budget quick --sweep-dir $(call q,$(QUADRUPED_QUICK_DIR)/sweep) --out $(call q,$(QUADRUPED_QUICK_DIR)) --no-progress $(REPORT_ARGS)

bench-quadruped: $(VENV_STAMP) ## issue 23's jump targets (OK / MISSED / open) on the saved policies of runs/quadruped-* and the quadruped sweep (BENCH_RUNS="runs/..." to choose)
	$(PY) -m reports.quadruped_bench $(foreach r,$(BENCH_RUNS),$(call q,$(r)))

.PHONY: compare-quadruped report-quadruped report-quadruped-plan report-quadruped-only report-quadruped-quick bench-quadruped report report-only report-tables report-plan report-quick
