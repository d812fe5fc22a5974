"""make bench-export judges its figures against common/targets.py and fails on a miss."""
from __future__ import annotations

import copy

from common import targets
from export.bench import target_checks


def _result(**m4) -> dict:
    cmp = {"max_abs": 1e-6, "max_ulps": 3, "n": 100}
    group = {"c": cmp, "eigen": cmp, "status_mismatch_c": 0, "status_mismatch_eigen": 0}
    return {"parity": {"n_inputs": 13183, "all": {"c": cmp, "eigen": cmp},
                       "cortex_m4f_emulated": cmp, "groups": {"random": group, "edge": group}},
            "cost": {"cortex-m4f": {
                "self_test_on_target": 2e-6, "policy_module": {"flash": 1712},
                "stack_bound_bytes": {"bytes": 112},
                "instructions_per_step": {"max": m4.get("max_instructions", 548),
                                          "plain_c_loads": {"define": "TP_NO_VLDM",
                                                            "bit_identical_outputs": True}}}}}


def test_all_targets_met_passes():
    checks = target_checks(_result())
    assert all(ok for ok, _ in checks) and len(checks) == 10


def test_each_missed_target_fails():
    over = _result(max_instructions=targets.M4F_BUDGET.max_instructions + 1)
    assert [line for ok, line in target_checks(over) if not ok] == [
        "M4F instructions/step (max) 601 <= 600 NOT OK"]
    worse = copy.deepcopy(_result())
    worse["parity"]["groups"]["edge"]["status_mismatch_c"] = 1
    worse["parity"]["all"]["eigen"] = {"max_abs": 2 * targets.PARITY_ATOL, "max_ulps": 9, "n": 1}
    missed = [line for ok, line in target_checks(worse) if not ok]
    assert len(missed) == 2 and missed[0].startswith("parity Eigen max abs 2e-05")
