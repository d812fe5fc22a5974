"""The cost report of the fixture run's export (ARM builds, emulation, counts, bytes)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from common.targets import M4F_BUDGET, PARITY_ATOL, SELF_TEST_TOL

pytestmark = pytest.mark.slow  # the fixture run exported with its ARM cost report


def test_report_counts(exported):
    """report.json carries the thesis count (eq. 3.5: 10*14 + 2*14 + 14*1 = 182), parameters
    (10*14 + 14 + 14 + 1 = 169), MACs (154), the math calls (sin 1, cos 1, exp 14) and bytes."""
    r = json.loads((exported.out_dir / "report.json").read_text())
    assert r["network_computations"] == 182 and r["params"] == 169 and r["macs"] == 154
    assert r["math_calls_per_step"] == {"sin": 1, "cos": 1, "exp": 14}
    assert r["bytes"]["c_weights"] == 4 * 169
    assert r["bytes"]["checkpoint"] > r["bytes"]["actor"] > r["bytes"]["c_weights"]
    assert r["flops"]["total"] == sum(v for k, v in r["flops"].items() if k != "total")
    assert (exported.out_dir / "report.md").read_text().startswith("# Cost report")


def test_targets_run_and_agree(exported, cpolicy):
    """For the M4F and M0+ builds: the emulated self-test passes, the emulated commands equal
    the host C commands (PARITY_ATOL), the stack bound covers the measured stack on M4F (no external
    calls), and sizes and instruction counts are present and plausible."""
    from export.measure.report import representative_inputs

    r = json.loads((exported.out_dir / "report.json").read_text())
    states = representative_inputs(exported)
    for name, t in r["targets"].items():
        assert t["self_test_on_target"] <= SELF_TEST_TOL, name
        cpolicy.reset()
        host = np.array([cpolicy.step(s)[1] for s in states])
        assert np.abs(np.array(t["outputs"]) - host).max() <= PARITY_ATOL, name
        assert t["policy_module"]["flash"] > 676  # at least the weights
        assert t["minimal_image"]["text"] >= t["policy_module"]["text"]
        ips = t["instructions_per_step"]
        assert 100 < ips["min"] <= ips["mean"] <= ips["max"]
        assert t["cycles_per_step_estimate"]["low"] <= t["cycles_per_step_estimate"]["high"]
    m4 = r["targets"]["cortex-m4f"]
    # The M4F budget for the 1x14 cartpole step (with the augmentation math), and the
    # plain-C-load build (no VLDM) computing bit for bit the same commands.
    assert m4["instructions_per_step"]["max"] <= M4F_BUDGET.max_instructions
    assert m4["policy_module"]["flash"] <= M4F_BUDGET.max_flash_bytes
    assert m4["stack_bound_bytes"]["bytes"] <= M4F_BUDGET.max_stack_bytes
    plain = m4["instructions_per_step"]["plain_c_loads"]
    assert plain["bit_identical_outputs"] and plain["min"] > m4["instructions_per_step"]["min"]
    assert r["targets"]["cortex-m0plus"]["instructions_per_step"]["plain_c_loads"] is None
    assert m4["stack_bound_bytes"]["external_calls"] == []
    assert m4["stack_bound_bytes"]["bytes"] >= m4["stack_measured_bytes"]
