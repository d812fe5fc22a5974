"""An emulated call that does not return within its instruction cap is an error, never a
measurement (a 10,000-unit layer once read "10000000 instructions")."""
import pytest


def test_a_capped_call_is_an_error(exported, tmp_path):
    from export.measure.emulate import EmulationError, Machine
    from export.measure.target import TARGETS, build

    target = TARGETS["cortex-m4f"]
    b = build(exported.out_dir, tmp_path / "m4f", target, "policy", exported.full is not None)
    m = Machine(b.boot_elf, target)
    full = m.call("policy_self_test")
    assert full.instructions > 100
    with pytest.raises(EmulationError, match="did not return within 100 emulated instructions"):
        m.call("policy_self_test", max_instructions=100)
