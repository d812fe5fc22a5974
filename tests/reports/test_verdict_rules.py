"""The verdict rules printed at the top of every report (reports/thesis.py RULES), pinned:
the band holds on both sides, fewer than 5 seeds is open, a smallest size needs a failure below
it and 3 seeds per size, the rank test is exact, and the plateau detector separates the
committed sweep's stuck runs from its healthy ones."""
import itertools
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from reports import thesis
from reports.ranktest import mann_whitney_exact
from reports.tables import spin_level, with_plateau
from reports.thesis import Measure, judge_ratio

INF = np.inf
COMMITTED = Path(__file__).resolve().parents[2] / "reports" / "cartpole"


def knockouts(controls, naive):
    rows = [dict(experiment="knockouts", config=g, seed=s, status="done", obs=o,
                 augmentation_group=g, steps_to_95=v, env_steps=v)
            for g, o, vals in (("controls", "augmented", controls), ("none", "naive", naive))
            for s, v in enumerate(vals)]
    return pd.DataFrame(rows)


def test_a_too_large_effect_is_not_reproduced():
    """The audit's case: controls alone 0.20x against the thesis's 0.50x (more than 2x apart)."""
    verdict, ok = judge_ratio("controls vs naive", 0.5, Measure(0.2))
    assert ok is False and "larger" in verdict and "Not reproduced" in verdict
    assert judge_ratio("x", 0.5, Measure(0.26))[1] is True  # within 2x: 0.25 .. 1.0
    assert judge_ratio("x", 0.5, Measure(0.24))[1] is False
    c = thesis.compare_knockouts(knockouts([1e6, 1.1e6, 1.2e6, 1.3e6, 1.4e6], [5e6, 6e6, 7e6, 8e6, 9e6]))
    controls = next(x for x in c if x.claim.startswith("controls"))
    assert controls.reproduced is False and controls.p_value < 0.01


def test_two_seeds_are_open_with_the_exact_p_beside_them():
    """2 vs 2 perfectly separated: the smallest two-sided p there can be is 2 / C(4, 2) = 1/3."""
    c = thesis.compare_knockouts(knockouts([1e6, 1.1e6], [5e6, 6e6]))
    controls = next(x for x in c if x.claim.startswith("controls"))
    assert controls.reproduced is None and controls.verdict.startswith("Open: fewer than 5 seeds")
    assert controls.p_value == pytest.approx(1 / 3) and "p = 0.33 (2 vs 2 seeds)" in controls.verdict


def test_five_seeds_without_a_significant_difference_are_open():
    c = thesis.compare_knockouts(knockouts([1e6, 5e6, 2e6, 7e6, 3e6], [1.5e6, 6e6, 8e6, 2.5e6, 9e6]))
    controls = next(x for x in c if x.claim.startswith("controls"))
    assert controls.reproduced is None and "do not differ at p < 0.05" in controls.verdict


def cap(rows):
    return pd.DataFrame([dict(config=f"{o} {a}", obs=o, actor=a, network_computations=nc,
                              thesis_success=None, finished=n, reached_median=ok,
                              median_steps_to_95=1.0 if ok else INF)
                         for o, a, nc, n, ok in rows])


def test_smallest_size_needs_a_failure_below_it_and_three_seeds():
    edge = cap([("augmented", "1x8", 104, 3, True), ("augmented", "1x14", 182, 3, True),
                ("naive", "3x8", 224, 3, True), ("naive", "2x16", 416, 3, False)])
    v = thesis.compare_capacity(edge)[1]
    assert v.reproduced is None and "no augmented size below 1x8 failed" in v.verdict
    one_seed = cap([("augmented", "1x4", 52, 1, False), ("augmented", "1x8", 104, 1, True),
                    ("naive", "2x8", 160, 1, False), ("naive", "3x8", 224, 1, True)])
    v = thesis.compare_capacity(one_seed)[1]
    assert v.reproduced is None and "fewer than 3" in v.verdict
    bracketed = cap([("augmented", "1x8", 104, 3, False), ("augmented", "1x14", 182, 3, True),
                     ("naive", "2x16", 416, 3, False), ("naive", "2x32", 1344, 3, True)])
    v = thesis.compare_capacity(bracketed)[1]
    assert v.reproduced is True and "7.4x" in v.verdict


def _brute_force_p(a, b):
    pooled = np.concatenate([a, b])
    ranks = np.array([(pooled < x).sum() + ((pooled == x).sum() + 1) / 2 for x in pooled])
    mean, obs = len(a) * (len(pooled) + 1) / 2, ranks[: len(a)].sum()
    sums = [ranks[list(c)].sum() for c in itertools.combinations(range(len(pooled)), len(a))]
    return np.mean([abs(s - mean) >= abs(obs - mean) - 1e-9 for s in sums])


def test_rank_test_is_exact_with_ties_and_censored_runs():
    assert mann_whitney_exact([1, 2, 3, 4, 5], [6, 7, 8, INF, INF]) == pytest.approx(2 / 252)
    assert mann_whitney_exact([INF, INF], [INF, INF]) == 1.0
    assert math.isnan(mann_whitney_exact([], [1.0]))
    rng = np.random.default_rng(0)
    for _ in range(50):
        a, b = (rng.integers(0, 4, n).astype(float) for n in rng.integers(1, 6, 2))
        a[a == 3], b[b == 3] = INF, INF
        assert mann_whitney_exact(a, b) == pytest.approx(_brute_force_p(a, b), abs=1e-12)


def test_plateau_level_follows_the_runs_reward():
    """A turning pole with the cart centred: 3 + 7 E[exp(-th^2/pi)] = 3 + 3.46 uncoupled; the
    coupling scales the cart term by E[exp(-th^2/sigma)] (0.79 at 4 pi)."""
    assert spin_level() == pytest.approx(6.458, abs=2e-3)
    assert spin_level(True, 4 * math.pi) == pytest.approx(5.828, abs=2e-3)


def test_plateau_separates_the_committed_sweeps_stuck_and_healthy_runs():
    """Stuck: every run that ended its budget below 95%. Healthy: every run that reached 95%
    within 2M env steps. The detector must flag all of the first and none of the second."""
    results = pd.read_csv(COMMITTED / "results.csv").drop_duplicates("trial")
    flagged = with_plateau(results, pd.read_csv(COMMITTED / "curves.csv.gz"))
    stuck = flagged[flagged["final_pole_stable"] < 0.95]
    healthy = flagged[flagged["steps_to_95"] <= 2e6]
    assert len(stuck) >= 4 and len(healthy) >= 8
    assert stuck["spinning_plateau"].astype(bool).all()
    assert not healthy["spinning_plateau"].astype(bool).any()
