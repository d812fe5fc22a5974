"""The thesis's cartpole numbers (SPEC.md) and the judgement of ours against them.

Thesis numbers are iterations of 196,608 env steps; ours are env steps. Only unit-free
quantities are compared: ratios (augmented / naive steps to 95%), orderings, success/fail per
size, and differences in success rates. The rules a verdict follows are ``RULES``, printed at the
top of every report; the tests pin them (tests/reports/test_verdict_rules.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from reports.experiments import arch
from reports.ranktest import mann_whitney_exact

SIZE_FACTOR = 2.0
"""a ratio is the thesis's size when ours is within this factor of it, on either side"""
MIN_SEEDS = 5
"""seeds per arm below which a comparison reads "open", whatever it shows"""
ALPHA = 0.05
"""a direction counts (with >= MIN_SEEDS per arm) only when the exact rank test's p is below this"""
MIN_SIZE_SEEDS = 3
"""seeds per size for a capacity verdict; a size succeeds when a majority of them reach 95%"""
RATE_TOLERANCE = 0.05
"""success-rate differences within 5 points count as "about the same" """

RULES = [
    f"**Seeds.** A comparison of two arms is decided only with at least {MIN_SEEDS} seeds per arm; "
    f"with fewer it reads *open*, whatever it shows, with the two-sided p-value of an exact "
    "Mann-Whitney rank test beside it (runs that did not reach 95% rank as the slowest, tied).",
    f"**Direction.** With {MIN_SEEDS} or more seeds per arm a difference in the thesis's direction "
    f"counts only when that test gives p < {ALPHA:g}; otherwise it is *open*. The opposite "
    f"direction at p < {ALPHA:g} is *no*.",
    f"**Size.** A ratio (medians of ours against the thesis's) is *reproduced* only when ours lies "
    f"within {SIZE_FACTOR:g}x of the thesis's on both sides: an effect more than {SIZE_FACTOR:g}x "
    "larger than the thesis's is not a reproduction any more than one more than "
    f"{SIZE_FACTOR:g}x smaller (*no*, same direction). A censored ratio (the slower arm's median "
    "did not reach 95% within the budget) is a bound: *open* unless the bound alone falls outside "
    "the band.",
    f"**Smallest size.** A size succeeds when a majority of its seeds (at least {MIN_SIZE_SEEDS}) "
    "reach 95%. The smallest success is a result only when a smaller size in the grid failed by the "
    "same rule; otherwise the grid, not the data, decided it: *open*.",
    "**Spinning-pole plateau.** The per-step training reward (rolling mean) holds at or above "
    "93% of what a pole turning at constant speed with the cart centred collects under the run's "
    "reward, while the deterministic pole-stable success stays below 50%, for at least 2M env "
    "steps. Validated on the committed sweep: it flags every run that ended its budget below 95% "
    "and none of the runs that reached 95% within 2M steps.",
    "**Wall-clock.** Reported, never judged: the trials shared the machine (several at a time, "
    "other work beside them), so their wall-clock ratios are not measurements of the method.",
    "**Coupled rewards.** A success drop is the difference of the medians over seeds (one seed "
    "stuck on the plateau does not move it), judged only against a baseline that learned the "
    "task (a median of at least 50%), by the seed and direction rules above.",
]

SPEED = {"augmented": 250, "naive": 1350}
SPREAD_99 = {"augmented": (100, 350), "naive": (800, 1600)}
KNOCKOUTS = {"dynamics": 209, "controls": 669, "both": 250, "none": 1350}
CAPACITY = [  # (obs, hidden, iterations or None for fail, eq. 3.5 computations or None)
    ("naive", (128,) * 3, 1142, 34304), ("naive", (32,) * 3, 1572, 2432),
    ("naive", (16,) * 3, 2284, 704), ("naive", (8,) * 3, None, 224),
    ("naive", (64,) * 2, 3768, 4736), ("naive", (32,) * 2, 4754, 1344),
    ("naive", (16,) * 2, None, 416),
    ("augmented", (128,) * 3, 120, None), ("augmented", (32,) * 2, 497, 1504),
    ("augmented", (32,), 756, 416), ("augmented", (16,), 229, 208),
    ("augmented", (8,), None, 104), ("augmented", (12,), None, None),
    ("augmented", (14,), 1266, 182),
]
BASELINE_LEARNED = 0.5
"""a coupled-reward drop is judged only against a baseline that reached this success"""
COUPLED = {"intuitive_drop": 0.20, "best_sigma": 4 * math.pi, "best_drop": 0.09}


@dataclass
class Measure:
    """A value that may be censored: ``bound`` '=' exact, '<' or '>' when runs did not reach."""

    value: float | None
    bound: str = "="

    def fmt(self, f=lambda v: f"{v:.3g}") -> str:
        if self.value is None or (isinstance(self.value, float) and math.isnan(self.value)):
            return "not measured"
        return ("" if self.bound == "=" else self.bound + " ") + f(self.value)


@dataclass
class Comparison:
    claim: str
    thesis: str
    ours: str
    verdict: str
    reproduced: bool | None
    """True: same direction and size; False: not reproduced; None: open (not decided here)"""
    p_value: float | None = None
    """two-sided exact Mann-Whitney p of the two arms, where the claim compares two arms"""


def ratio_of_medians(a: np.ndarray, b: np.ndarray, b_cap: float | None = None) -> Measure:
    """median(a) / median(b) with not-reached seeds as +inf. When b's median did not reach,
    the ratio is censored: below median(a) / b_cap (b_cap: what b's runs spent, the budget)."""
    if not len(a) or not len(b):
        return Measure(None)
    ma, mb = float(np.median(a)), float(np.median(b))
    if math.isinf(ma) and math.isinf(mb):
        return Measure(None)
    if math.isinf(mb):
        return Measure(ma / b_cap if b_cap else None, "<")
    if math.isinf(ma):
        return Measure(None, ">")
    return Measure(ma / mb)


def judge_ratio(what: str, thesis_ratio: float, ours: Measure) -> tuple[str, bool | None]:
    """Direction and size of a ratio against the thesis's, before the seed rules (``decide``)."""
    if ours.value is None and ours.bound == "=":
        return f"{what}: not measurable in this sweep (too few runs reached 95%).", None
    if ours.value is None and ours.bound == ">":
        return (f"{what}: opposite direction: the first group did not reach 95% within the "
                f"budget (in the median). Not reproduced.", False)
    r = ours.value
    lo, hi = thesis_ratio / SIZE_FACTOR, thesis_ratio * SIZE_FACTOR
    if ours.bound == "<":
        if r is None or r >= 1:
            return (f"{what}: the slower group mostly did not reach 95% within the budget; "
                    f"not enough to compare with the thesis's {thesis_ratio:.2f}.", None)
        if r < lo:
            return (f"{what}: same direction, but at least {1 / r:.1f}x (thesis "
                    f"{1 / thesis_ratio:.1f}x): more than {SIZE_FACTOR:g}x larger than the thesis's "
                    f"effect even as a bound. Not reproduced (size).", False)
        return (f"{what}: same direction, at least {1 / r:.1f}x (thesis {1 / thesis_ratio:.1f}x); "
                f"a bound, because the slower group mostly did not reach 95% within the budget, "
                f"so the size is open.", None)
    same_dir = (r < 1) == (thesis_ratio < 1)
    if not same_dir:
        return (f"{what}: opposite direction (ours {r:.2f}, thesis {thesis_ratio:.2f}). "
                f"Not reproduced.", False)
    if lo <= r <= hi:
        return (f"{what}: same direction and similar size (ours {r:.2f}, thesis "
                f"{thesis_ratio:.2f}, within {SIZE_FACTOR:g}x).", True)
    size = "smaller" if abs(math.log(r)) < abs(math.log(thesis_ratio)) else "larger"
    return (f"{what}: same direction, but the effect is {size} here (ours {r:.2f}, thesis "
            f"{thesis_ratio:.2f}, more than {SIZE_FACTOR:g}x apart). Not reproduced (size).", False)


def _p_text(p: float, n_a: int, n_b: int) -> str:
    return ("" if p is None or math.isnan(p) else
            f" Exact Mann-Whitney p = {p:.2g} ({n_a} vs {n_b} seeds).")


def decide(verdict: str, ok: bool | None, a: np.ndarray, b: np.ndarray
           ) -> tuple[str, bool | None, float]:
    """The seed and direction rules (``RULES``) over a verdict of arms ``a`` and ``b``: fewer than
    MIN_SEEDS per arm is open; a difference without p < ALPHA is open. Returns (verdict, ok, p)."""
    p = mann_whitney_exact(a, b)
    n_a, n_b = len(a), len(b)
    if min(n_a, n_b) < MIN_SEEDS:
        return (f"Open: fewer than {MIN_SEEDS} seeds per arm ({n_a} vs {n_b}). As measured: "
                f"{verdict}" + _p_text(p, n_a, n_b)), None, p
    if ok is not None and not p < ALPHA:
        return (f"Open: the arms do not differ at p < {ALPHA:g}. As measured: {verdict}"
                + _p_text(p, n_a, n_b)), None, p
    return verdict + _p_text(p, n_a, n_b), ok, p


def _vals(results: pd.DataFrame, experiment: str, where, column: str = "steps_to_95") -> np.ndarray:
    sub = results[(results["experiment"] == experiment) & (results["status"] == "done") & where(results)]
    return np.array([np.inf if pd.isna(v) else float(v) for v in sub[column]])


def _cap(results: pd.DataFrame, experiment: str, obs: str, column: str) -> float | None:
    """What the slower group's runs spent (the most env steps or wall-clock of any of them)."""
    sub = results[(results["experiment"] == experiment) & (results["obs"] == obs)
                  & (results["status"] == "done")]
    return float(sub[column].max()) if len(sub) and sub[column].notna().any() else None


def _fmt_steps(v: float) -> str:
    return "not reached" if math.isinf(v) else f"{v / 1e6:.2f}M"


def _spread(v: np.ndarray) -> str:
    if not len(v):
        return "no runs"
    return (f"{_fmt_steps(v.min())} / {_fmt_steps(np.median(v))} / {_fmt_steps(v.max())} "
            f"({int(np.isfinite(v).sum())}/{len(v)} reached)")


def compare_speed(results: pd.DataFrame) -> list[Comparison]:
    aug = _vals(results, "speed", lambda d: d["obs"] == "augmented")
    nai = _vals(results, "speed", lambda d: d["obs"] == "naive")
    out = []
    t_ratio = SPEED["augmented"] / SPEED["naive"]
    m = ratio_of_medians(aug, nai, _cap(results, "speed", "naive", "env_steps"))
    verdict, ok, p = decide(*judge_ratio("Augmented vs naive steps to 95%", t_ratio, m), aug, nai)
    out.append(Comparison(
        "Steps to 95% pole-stable, augmented vs naive (median)",
        f"~{SPEED['augmented']} vs ~{SPEED['naive']} iterations: ratio {t_ratio:.2f} (81% fewer)",
        f"{_spread(aug)} vs {_spread(nai)} (min / median / max): ratio {m.fmt(lambda v: f'{v:.2f}')}",
        verdict, ok, p))
    aug99 = _vals(results, "speed", lambda d: d["obs"] == "augmented", "steps_to_99")
    nai99 = _vals(results, "speed", lambda d: d["obs"] == "naive", "steps_to_99")
    ta, tn = (SPREAD_99["augmented"][1] - SPREAD_99["augmented"][0],
              SPREAD_99["naive"][1] - SPREAD_99["naive"][0])
    if len(aug99) and len(nai99) and np.isfinite(aug99).all() and np.isfinite(nai99).all() \
            and len(aug99) > 1 and len(nai99) > 1:
        sa, sn = aug99.max() - aug99.min(), nai99.max() - nai99.min()
        narrower = sa < sn
        ours = f"first/last to 99%: {_fmt_steps(aug99.min())}/{_fmt_steps(aug99.max())} vs " \
               f"{_fmt_steps(nai99.min())}/{_fmt_steps(nai99.max())}"
        verdict = ("Same direction: the augmented spread is narrower." if narrower else
                   "Not reproduced: the augmented spread is not narrower here.")
        ok = narrower
    elif (len(aug99) > 1 and np.isfinite(aug99).all() and np.isfinite(nai99).any()
          and (cap := _cap(results, "speed", "naive", "env_steps")) is not None):
        # some naive runs did not reach 99%: their last run is beyond the budget, so the naive
        # spread is at least (budget - first)
        sa, sn_min = aug99.max() - aug99.min(), cap - nai99.min()
        ours = f"first/last to 99%: {_fmt_steps(aug99.min())}/{_fmt_steps(aug99.max())} vs " \
               f"{_fmt_steps(nai99.min())}/not reached ({int(np.isfinite(nai99).sum())}/" \
               f"{len(nai99)} naive runs reached 99% within {_fmt_steps(cap)})"
        if sa < sn_min:
            verdict, ok = ("Same direction: the augmented spread is narrower (the naive spread is "
                           f"at least {_fmt_steps(sn_min)}, a bound, as not every naive run "
                           "reached 99% within the budget)."), True
        else:
            verdict, ok = ("Not measurable: not every naive run reached 99% within the budget, "
                           "and the bound on its spread does not exceed the augmented one."), None
    else:
        ours = f"99% reached by {int(np.isfinite(aug99).sum())}/{len(aug99)} augmented and " \
               f"{int(np.isfinite(nai99).sum())}/{len(nai99)} naive runs"
        verdict = "Not measurable: not every run (or too few runs) reached 99% within the budget."
        ok = None
    if min(len(aug99), len(nai99)) < MIN_SEEDS:
        verdict, ok = (f"Open: fewer than {MIN_SEEDS} seeds per arm ({len(aug99)} vs "
                       f"{len(nai99)}). As measured: {verdict}"), None
    out.append(Comparison("Spread of the runs, first/last to 99% success",
                          f"augmented 100/350 (spread {ta}), naive 800/1600 (spread {tn}) iterations",
                          ours, verdict, ok))
    wa = _vals(results, "speed", lambda d: d["obs"] == "augmented", "wall_to_95")
    wn = _vals(results, "speed", lambda d: d["obs"] == "naive", "wall_to_95")
    wm = ratio_of_medians(wa, wn, _cap(results, "speed", "naive", "wall_s"))
    fmt = lambda v: "not reached" if math.isinf(v) else f"{v:.0f} s"  # noqa: E731
    ours = (f"median {fmt(np.median(wa)) if len(wa) else '-'} vs {fmt(np.median(wn)) if len(wn) else '-'}: "
            f"ratio {wm.fmt(lambda v: f'{v:.2f}')}")
    verdict, _ = judge_ratio("as measured", t_ratio, wm)
    p = mann_whitney_exact(wa, wn)
    out.append(Comparison("Wall-clock to 95%, augmented vs naive", "not reported (iterations only)",
                          ours, "Not judged: the trials shared the machine, so wall-clock ratios are "
                          f"indicative only ({verdict})" + _p_text(p, len(wa), len(wn)), None, p))
    return out


def compare_knockouts(results: pd.DataFrame) -> list[Comparison]:
    v = {g: _vals(results, "knockouts", lambda d, g=g: d["augmentation_group"] == g)
         for g in KNOCKOUTS}
    out = []
    for g in ("dynamics", "controls", "both"):
        if not len(v[g]) or not len(v["none"]):
            out.append(Comparison(f"{g} vs naive, steps to 95%",
                                  f"{KNOCKOUTS[g]} vs {KNOCKOUTS['none']} iterations", "not run",
                                  "Not measured in this budget.", None))
            continue
        t = KNOCKOUTS[g] / KNOCKOUTS["none"]
        m = ratio_of_medians(v[g], v["none"], _cap(results, "knockouts", "naive", "env_steps"))
        verdict, ok, p = decide(*judge_ratio(f"{g} vs naive", t, m), v[g], v["none"])
        out.append(Comparison(f"{g} vs naive, steps to 95% (median)",
                              f"~{KNOCKOUTS[g]} vs ~{KNOCKOUTS['none']} iterations: ratio {t:.2f}",
                              f"{_spread(v[g])} vs {_spread(v['none'])}: ratio "
                              f"{m.fmt(lambda x: f'{x:.2f}')}", verdict, ok, p))
    if len(v["dynamics"]) and len(v["controls"]):
        md, mc = np.median(v["dynamics"]), np.median(v["controls"])
        if math.isinf(md) and math.isinf(mc):
            verdict, ok = "Not measurable: neither single group reached 95% in the median.", None
        elif md < mc:
            verdict, ok = "Same ordering: the dynamics group alone learns faster than the controls group.", True
        else:
            verdict, ok = "Not reproduced: the controls group alone is as fast or faster here.", False
        verdict, ok, p = decide(verdict, ok, v["dynamics"], v["controls"])
        out.append(Comparison("Ordering of the single groups", "dynamics (209) < controls (669)",
                              f"dynamics {_fmt_steps(md)} vs controls {_fmt_steps(mc)} (median)",
                              verdict, ok, p))
    return out


ARCHITECTURE = {"augmented": 120, "naive": 1142}
"""Table 3.3's only size run in both arms, 3x128 (iterations to 95%)"""


def compare_architecture(results: pd.DataFrame) -> list[Comparison]:
    """The headline A/B at one size for both arms (the architecture control): judged against the
    thesis's learning-speed ratio, with its same-size pair of Table 3.3 beside it."""
    sub = results[results["experiment"] == "architecture"]
    if sub.empty:
        return []
    size = str(sub["actor"].iloc[0])
    aug = _vals(results, "architecture", lambda d: d["obs"] == "augmented")
    nai = _vals(results, "architecture", lambda d: d["obs"] == "naive")
    t_ratio = SPEED["augmented"] / SPEED["naive"]
    t_same = ARCHITECTURE["augmented"] / ARCHITECTURE["naive"]
    m = ratio_of_medians(aug, nai, _cap(results, "architecture", "naive", "env_steps"))
    verdict, ok, p = decide(*judge_ratio(f"Augmented vs naive at {size}", t_ratio, m), aug, nai)
    return [Comparison(
        f"Architecture control: steps to 95%, augmented vs naive, both {size} (median)",
        f"ratio {t_ratio:.2f} (figure 3-1); at one size, 3x128 in Table 3.3: {ARCHITECTURE['augmented']}"
        f" vs {ARCHITECTURE['naive']} iterations, ratio {t_same:.2f}",
        f"{_spread(aug)} vs {_spread(nai)}: ratio {m.fmt(lambda v: f'{v:.2f}')}", verdict, ok, p)]


@dataclass
class ReadingRow:
    """One knockout group's scale-reading ablation (no thesis claim: which reading learns faster)."""

    group: str
    spec: str
    swapped: str
    ratio: str
    p_value: float | None
    verdict: str
    faster: str | None
    """the reading that learns faster by the seed and direction rules, None while open"""


def compare_readings(results: pd.DataFrame) -> list[ReadingRow]:
    """Per group of the scale experiment: steps to 95% with the spec vs the swapped reading,
    decided by the seed and direction rules (rules 1 and 2), two-sided."""
    sub = results[results["experiment"] == "scale"]
    out = []
    arms = list(dict.fromkeys(zip(sub["augmentation_group"], sub["actor"])))
    for g, actor in arms:
        v = {r: _vals(results, "scale", lambda d, r=r, g=g, a=actor: (d["augmentation_group"] == g)
                      & (d["actor"] == a) & (d["scale_reading"].fillna("spec") == r))
             for r in ("spec", "swapped")}
        cap = sub[(sub["augmentation_group"] == g) & (sub["actor"] == actor)]["env_steps"].max()
        m = ratio_of_medians(v["swapped"], v["spec"], float(cap) if pd.notna(cap) else None)
        p = mann_whitney_exact(v["swapped"], v["spec"])
        n = min(len(v["spec"]), len(v["swapped"]))
        ms, mw = (float(np.median(v[r])) if len(v[r]) else math.nan for r in ("spec", "swapped"))
        faster = None if ms == mw else ("swapped" if mw < ms else "spec")
        if n < MIN_SEEDS:
            verdict = (f"Open: fewer than {MIN_SEEDS} seeds per reading "
                       f"({len(v['spec'])} vs {len(v['swapped'])}).")
            faster = None
        elif faster is None or not p < ALPHA:
            verdict, faster = f"Open: the readings do not differ at p < {ALPHA:g}.", None
        else:
            verdict = f"The {faster} reading learns faster."
        label = GROUP_LABELS.get(g, g) + (f", {actor}" if len(arms) > 1 else "")
        out.append(ReadingRow(label, _spread(v["spec"]), _spread(v["swapped"]),
                              m.fmt(lambda x: f"{x:.2f}"), p, verdict + _p_text(
                                  p, len(v["swapped"]), len(v["spec"])), faster))
    return out


GROUP_LABELS = {"both": "both groups", "dynamics": "dynamics only (theta_dot^2)",
                "controls": "controls only (theta_dot^3)"}


def smallest_success(cap: pd.DataFrame, obs: str, min_seeds: int = 1) -> tuple[str, int] | None:
    """The size with the fewest network computations where a majority of the seeds (at least
    ``min_seeds`` finished) reached 95%."""
    sub = cap[(cap["obs"] == obs) & cap["reached_median"] & (cap["finished"] >= min_seeds)]
    if sub.empty:
        return None
    r = sub.sort_values("network_computations").iloc[0]
    return r["actor"], int(r["network_computations"])


def failure_below(cap: pd.DataFrame, obs: str, computations: int) -> tuple[str, int] | None:
    """The largest size below ``computations`` that failed (a majority of >= MIN_SIZE_SEEDS
    seeds did not reach 95%): what makes a smallest success a result and not the grid's edge."""
    sub = cap[(cap["obs"] == obs) & ~cap["reached_median"].astype(bool)
              & (cap["finished"] >= MIN_SIZE_SEEDS) & (cap["network_computations"] < computations)]
    if sub.empty:
        return None
    r = sub.sort_values("network_computations").iloc[-1]
    return r["actor"], int(r["network_computations"])


def capacity_rows(results: pd.DataFrame, costs: dict[str, dict] | None = None) -> pd.DataFrame:
    """Per (obs, size): thesis iterations, ours (median env steps to 95%, censored), reached."""
    from common.cost import network_computations

    costs = costs or {}
    sub = results[results["experiment"] == "capacity"]
    rows = []
    thesis = {(o, arch(h)): (it, nc) for o, h, it, nc in CAPACITY}
    for config, g in sub.groupby("config", sort=False):
        obs, actor = g["obs"].iloc[0], g["actor"].iloc[0]
        hidden = [int(x) for x in [actor.split("x")[1]] * int(actor.split("x")[0])] \
            if "x" in actor else [int(x) for x in actor.split("-")]
        n_in = 5 if obs == "naive" else 10
        done = g[g["status"] == "done"]
        vals = np.array([np.inf if pd.isna(x) else float(x) for x in done["steps_to_95"]])
        t_it, t_nc = thesis.get((obs, actor), (None, None))
        cost = costs.get(config, {})
        rows.append({
            "config": config, "obs": obs, "actor": actor,
            "network_computations": cost.get("network_computations",
                                             network_computations(n_in, hidden, 1)),
            "thesis_iterations": t_it, "thesis_network_computations": t_nc,
            "thesis_success": None if (obs, actor) not in thesis else t_it is not None,
            "seeds": len(g), "finished": len(done), "reached": int(np.isfinite(vals).sum()),
            "median_steps_to_95": float(np.median(vals)) if len(vals) else np.nan,
            "reached_median": bool(len(vals) and np.isfinite(np.median(vals))),
            **{k: cost.get(k) for k in ("params", "checkpoint_bytes", "actor_bytes",
                                        "c_weights_bytes", "m4f_flash_bytes",
                                        "m4f_instructions_mean", "m4f_instructions_max")},
        })
    return pd.DataFrame(rows)


def compare_capacity(cap: pd.DataFrame, thesis_budget: bool = False) -> list[Comparison]:
    """Per size, success/fail against Table 3.3, and the smallest successes (``RULES``). Where the
    thesis succeeded and we did not within a budget smaller than its own, that is no
    contradiction: counted as open, not as a failure."""
    out = []
    if cap.empty:
        return [Comparison("Minimal capacity", "table 3.3", "not run", "Not measured.", None)]
    ran = cap[cap["thesis_success"].notna() & (cap["finished"] > 0)]
    both = ran[ran["finished"] >= MIN_SIZE_SEEDS]
    seeds = f"{int(cap['finished'].min())}-{int(cap['finished'].max())}" \
        if cap["finished"].min() != cap["finished"].max() else f"{int(cap['finished'].max())}"
    ts_all, ours_all = ran["thesis_success"].astype(bool), ran["reached_median"].astype(bool)
    as_run = f"{int((ts_all == ours_all).sum())} of {len(ran)} sizes run here agree with the thesis's success/fail"
    ts, ours = both["thesis_success"].astype(bool), both["reached_median"].astype(bool)
    agree = int((ts == ours).sum())
    short = int((ts & ~ours).sum()) if not thesis_budget else 0
    better = int((~ts & ours).sum())
    differ = len(both) - agree - short
    if not len(ran):
        verdict, ok = "No size of Table 3.3 was run here.", None
    elif not len(both):
        verdict, ok = (f"Open: fewer than {MIN_SIZE_SEEDS} seeds per size ({seeds} here); "
                       f"as run, {as_run}."), None
    elif differ == 0 and short == 0:
        verdict, ok = (f"Same outcome for every size run with >= {MIN_SIZE_SEEDS} seeds "
                       f"({len(both)} of {len(ran)})."), True
    else:
        parts = []
        if short:
            parts.append(f"{short} size(s) that succeeded in the thesis did not reach 95% within "
                         f"this smaller budget (open, not a contradiction)")
        if better:
            parts.append(f"{better} size(s) that failed in the thesis succeeded here")
        if differ - better:
            parts.append(f"{differ - better} size(s) failed here that succeeded in the thesis, "
                         "with the thesis-like budget: not reproduced")
        verdict = "; ".join(parts) + "."
        ok = False if differ else None
    out.append(Comparison(
        "Success/fail per size (Table 3.3)", f"{len(CAPACITY)} sizes, 4 fail", as_run, verdict, ok))
    sa, sn = smallest_success(cap, "augmented"), smallest_success(cap, "naive")
    ours = (f"augmented {sa[0]} ({sa[1]}), naive {sn[0]} ({sn[1]})" if sa and sn else
            f"augmented {sa[0] if sa else 'none succeeded'}, naive {sn[0] if sn else 'none succeeded'}")
    thesis_ratios = (1344 / 182, 704 / 182)  # by the thesis's text and by its table
    lo, hi = min(thesis_ratios) / SIZE_FACTOR, max(thesis_ratios) * SIZE_FACTOR
    if sa and sn:
        r = sn[1] / sa[1]
        as_measured = (f"the smallest naive success needs {r:.1f}x the computations of the "
                       "smallest augmented one (thesis 7.4x by its text, 3.9x by its table)")
    elif sa:
        as_measured, r = "an augmented size succeeded and no naive size did within the budget", None
    elif sn:
        as_measured, r = "a naive size succeeded and no augmented size did", None
    else:
        as_measured, r = "no size reached 95% within the budget", None
    reasons = []
    for obs, small in (("augmented", sa), ("naive", sn)):
        if small is None:
            continue
        n = int(cap[(cap["obs"] == obs) & (cap["actor"] == small[0])]["finished"].max())
        if n < MIN_SIZE_SEEDS:
            reasons.append(f"{obs} {small[0]} has {n} seed(s), fewer than {MIN_SIZE_SEEDS}")
        elif failure_below(cap, obs, small[1]) is None:
            reasons.append(f"no {obs} size below {small[0]} failed (with >= {MIN_SIZE_SEEDS} seeds): "
                           "the grid decides, not the data")
    if sa is None or sn is None or reasons or r is None:
        verdict = ("Open: " + "; ".join(reasons or ["not both observation sets have a success"])
                   + f". As measured: {as_measured}.")
        ok = None
    elif r <= 1:
        verdict, ok = f"Opposite direction: {as_measured}; not reproduced.", False
    elif lo <= r <= hi:
        verdict, ok = f"Same direction and size: {as_measured}.", True
    else:
        verdict, ok = (f"Same direction, but not the thesis's size (more than {SIZE_FACTOR:g}x "
                       f"from both of its readings): {as_measured}. Not reproduced (size)."), False
    out.append(Comparison("Smallest successful actor (eq. 3.5 computations)",
                          "augmented 1x14 (182); naive 2x32 (1344) by the text, 3x16 (704) by the "
                          "table, whose caption also says 3x16", ours, verdict, ok))
    return out


def compare_coupled(results: pd.DataFrame) -> list[Comparison]:
    sub = results[(results["experiment"] == "coupled") & (results["status"] == "done")]
    if sub.empty:
        return [Comparison("Coupled rewards", "figures 4-1, 4-2", "not run", "Not measured.", None)]
    base = sub[~sub["coupled_reward"].astype(bool)]
    coup = sub[sub["coupled_reward"].astype(bool)]
    out = []
    # medians: a seed stuck on the plateau (success near 0) would carry a mean on its own
    b_succ, b_term = base["final_pole_stable"].median(), base["final_terminated"].mean()
    b_mean = base["final_pole_stable"].mean()
    learned = bool(len(base)) and b_succ >= BASELINE_LEARNED
    for (config, sigma), g in coup.groupby(["config", "sigma_switch"], sort=False):
        s, t = g["final_pole_stable"].median(), g["final_terminated"].mean()
        drop = b_succ - s
        best = math.isclose(sigma, COUPLED["best_sigma"])
        t_drop = COUPLED["best_drop"] if best else COUPLED["intuitive_drop"]
        if sigma < 4 * math.pi - 1e-9:
            thesis = "physically intuitive values: ~20 points lower success at convergence"
        elif best:
            thesis = "best: ~9% lower success than the baseline, more rail terminations"
        else:
            thesis = "not reported"
        if math.isnan(drop):
            verdict, ok = "Not measurable.", None
        elif not learned:
            verdict, ok = (f"Not measurable: the baseline itself reached only {b_succ * 100:.1f}% "
                           f"within the budget (a drop is judged against a baseline of at least "
                           f"{BASELINE_LEARNED:.0%}).", None)
        elif abs(drop) <= RATE_TOLERANCE:
            verdict = (f"About the same success as the baseline here (difference "
                       f"{drop * 100:+.1f} points)"
                       + (f"; the thesis saw a ~{t_drop * 100:.0f}-point drop: not reproduced."
                          if thesis != "not reported" else "."))
            ok = False if thesis != "not reported" else None
        elif drop > 0:
            verdict = (f"Same direction: {drop * 100:.1f} points below the baseline"
                       + (f" (thesis ~{t_drop * 100:.0f})" if thesis != "not reported" else "")
                       + (", similar size." if abs(drop - t_drop) <= 0.1 else "."))
            ok = True if thesis != "not reported" else None
        else:
            verdict = (f"Opposite direction: {-drop * 100:.1f} points above the baseline"
                       + ("; not reproduced." if thesis != "not reported" else "."))
            ok = False if thesis != "not reported" else None
        verdict, ok, p = decide(verdict, ok, base["final_pole_stable"].to_numpy(float),
                                g["final_pole_stable"].to_numpy(float))
        out.append(Comparison(
            f"Success at the end of the budget, {config}", thesis,
            f"median {s * 100:.1f}% (baseline {b_succ * 100:.1f}%), mean "
            f"{g['final_pole_stable'].mean() * 100:.1f}% (baseline {b_mean * 100:.1f}%); rail "
            f"terminations {t * 100:.1f}% (baseline {b_term * 100:.1f}%)", verdict, ok, p))
    b_plat = base["spinning_plateau"].fillna(False).astype(bool)
    c_plat = coup["spinning_plateau"].fillna(False).astype(bool)
    ours = (f"plateau in {int(b_plat.sum())}/{len(base)} baseline runs and "
            f"{int(c_plat.sum())}/{len(coup)} coupled runs")
    if b_plat.any() and c_plat.mean() < b_plat.mean():
        verdict, ok = "Same direction: the plateau shows in baseline runs and less with coupling.", True
    elif not b_plat.any() and not learned:
        verdict, ok = ("Not measurable: no baseline run shows the plateau, but the baseline did "
                       "not learn the task within the budget either."), None
    elif not b_plat.any():
        verdict, ok = ("Not reproduced: the baseline runs show no spinning-pole plateau by our "
                       "definition (it may be too strict, or the budget too short)."), False
    else:
        verdict, ok = "Not reproduced: the coupled runs show the plateau as often.", False
    verdict, ok, p = decide(verdict, ok, b_plat.to_numpy(float), c_plat.to_numpy(float))
    out.append(Comparison("Spinning-pole plateau", "in the baseline (300-800 iterations), "
                          "avoided by the coupled reward", ours, verdict, ok, p))
    return out


def compare_all(results: pd.DataFrame, cap: pd.DataFrame, thesis_budget: bool = False
                ) -> dict[str, list[Comparison]]:
    return {"speed": compare_speed(results), "knockouts": compare_knockouts(results),
            "scale": [], "architecture": compare_architecture(results),
            "capacity": compare_capacity(cap, thesis_budget), "coupled": compare_coupled(results)}
