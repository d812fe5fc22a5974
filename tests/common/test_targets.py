"""The benches' verdict on their targets (common.targets): every line printed, the exit status
1 with one line on stderr when any target is missed."""
from common import targets


def test_a_missed_target_fails_the_bench_with_one_line(capsys):
    checks = [targets.check("flash", 1712, 2048), targets.check("parity", 2e-5, targets.PARITY_ATOL)]
    assert targets.print_checks(checks, "targets (x)", "bench") == 1
    out, err = capsys.readouterr()
    assert out.splitlines() == ["targets (x):", "  flash 1712 <= 2048 OK", "  parity 2e-05 <= 1e-05 NOT OK"]
    assert err == "bench: 1 target(s) missed\n"
    assert targets.print_checks(checks[:1], "targets (x)", "bench") == 0
    assert capsys.readouterr().err == ""
