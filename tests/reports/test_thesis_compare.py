"""The thesis-vs-ours judgement: direction, size, censoring, and honest 'open' verdicts.
The verdict rules themselves (seeds, band, smallest size, rank test) are pinned in
test_verdict_rules.py."""
import math

import numpy as np
import pandas as pd

from reports import thesis
from reports.thesis import Measure, judge_ratio, ratio_of_medians

INF = np.inf


def results(speed_aug, speed_naive, budget=1_000_000):
    rows = []
    for obs, group, vals in (("augmented", "both", speed_aug), ("naive", "none", speed_naive)):
        for seed, v in enumerate(vals):
            rows.append(dict(experiment="speed", config=obs, seed=seed, status="done", obs=obs,
                             augmentation_group=group, steps_to_95=None if math.isinf(v) else v,
                             steps_to_99=None, wall_to_95=None if math.isinf(v) else v / 1000,
                             env_steps=budget if math.isinf(v) else v, wall_s=budget / 1000))
    return pd.DataFrame(rows)


def test_ratio_same_direction_similar_size():
    m = ratio_of_medians(np.array([1, 2, 3.0]), np.array([10, 12, 14.0]))
    assert m.bound == "=" and math.isclose(m.value, 2 / 12)
    verdict, ok = judge_ratio("x", 250 / 1350, m)
    assert ok is True and "similar size" in verdict


def test_ratio_opposite_direction_is_not_reproduced():
    verdict, ok = judge_ratio("x", 250 / 1350, Measure(1.5))
    assert ok is False and "Not reproduced" in verdict


def test_censored_when_the_slow_group_mostly_failed():
    """A bound inside the band is open; a bound already beyond it is not reproduced."""
    m = ratio_of_medians(np.array([100.0, 200, 300]), np.array([INF, INF, 500]), b_cap=1000)
    assert m.bound == "<" and math.isclose(m.value, 0.2)
    verdict, ok = judge_ratio("x", 0.185, m)
    assert ok is None and "at least 5.0x" in verdict
    assert judge_ratio("x", 0.5, Measure(0.2, "<"))[1] is False  # at least 5x vs the thesis's 2x
    assert ratio_of_medians(np.array([INF, INF]), np.array([INF])).value is None
    assert ratio_of_medians(np.array([INF]), np.array([5.0])).bound == ">"
    assert judge_ratio("x", 0.185, Measure(None, ">"))[1] is False


def test_compare_speed_rows():
    five = thesis.compare_speed(results([1e5, 2e5, 2.2e5, 2.5e5, 3e5], [6e5, 8e5, 1e6, 1.1e6, 1.3e6]))
    assert five[0].reproduced is True and "0.22" in five[0].ours and five[0].p_value < 0.01
    slower = thesis.compare_speed(results([9e5] * 5, [1e5, 2e5, 2e5, 3e5, 3e5]))
    assert slower[0].reproduced is False
    assert five[2].reproduced is None and "Not judged" in five[2].verdict  # wall-clock


def test_spread_to_99_is_bounded_when_some_naive_runs_did_not_reach_it():
    df = results([1e5, 2e5, 3e5, 2e5, 2e5], [6e5, INF, INF, 7e5, 8e5])
    df["steps_to_99"] = [1.5e5, 2.5e5, 3.5e5, 2e5, 2e5, 7e5, None, None, 8e5, 9e5]
    spread = thesis.compare_speed(df)[1]
    assert spread.reproduced is True and "at least 0.30M" in spread.verdict
    df["steps_to_99"] = [1e5, 2.5e5, 9.9e5, 2e5, 2e5, 7e5, None, None, 8e5, 9e5]  # 0.89M > 0.3M
    assert thesis.compare_speed(df)[1].reproduced is None


def cap_frame(rows, seeds=3):
    return pd.DataFrame([dict(config=f"{o} {a}", obs=o, actor=a, network_computations=nc,
                              thesis_success=ts, finished=seeds, reached_median=ok,
                              median_steps_to_95=1.0 if ok else np.inf)
                         for o, a, nc, ts, ok in rows])


def test_capacity_smallest_and_short_budget_is_open():
    cap = cap_frame([("augmented", "1x14", 182, True, True), ("augmented", "1x8", 104, False, False),
                     ("naive", "2x32", 1344, True, True), ("naive", "2x16", 416, False, False)])
    assert thesis.smallest_success(cap, "augmented") == ("1x14", 182)
    c = thesis.compare_capacity(cap)
    assert c[0].reproduced is True and c[1].reproduced is True and "7.4x" in c[1].verdict
    short = cap_frame([("augmented", "1x14", 182, True, False)])
    assert thesis.compare_capacity(short)[0].reproduced is None
    assert thesis.compare_capacity(short, thesis_budget=True)[0].reproduced is False


def test_coupled_needs_a_baseline_that_learned():
    def frame(base, coupled, plateau_base, seeds=5):
        rows = []
        for s in range(seeds):
            rows.append(dict(experiment="coupled", config="baseline reward", status="done",
                             coupled_reward=False, sigma_switch=None, final_pole_stable=base + s * 1e-3,
                             final_terminated=0.0, spinning_plateau=plateau_base))
            rows.append(dict(experiment="coupled", config="coupled, sigma_switch = 4 pi",
                             status="done", coupled_reward=True, sigma_switch=4 * math.pi,
                             final_pole_stable=coupled + s * 1e-3, final_terminated=0.1,
                             spinning_plateau=False))
        return pd.DataFrame(rows)

    c = thesis.compare_coupled(frame(0.95, 0.86, True))
    assert c[0].reproduced is True and "9.0 points below" in c[0].verdict
    assert c[-1].reproduced is True
    c = thesis.compare_coupled(frame(0.02, 0.01, False))
    assert c[0].reproduced is None and c[-1].reproduced is None
    assert thesis.compare_coupled(frame(0.95, 0.96, False))[0].reproduced is False
    two = thesis.compare_coupled(frame(0.95, 0.86, True, seeds=2))
    assert two[0].reproduced is None and two[0].verdict.startswith("Open: fewer than 5 seeds")
    # the committed sweep's case: one baseline seed stuck on the plateau pulls the baseline's
    # mean below a coupled reward that is lower on every other seed; the medians are not fooled
    stuck = frame(0.995, 0.90, True)
    stuck.loc[stuck.index[0], "final_pole_stable"] = 0.124
    c = thesis.compare_coupled(stuck)[0]
    assert "points below the baseline" in c.verdict and "median 90.2% (baseline 99.7%)" in c.ours
