"""Issue 23's Mini Cheetah jump targets against the runs it finds (``make bench-quadruped``).

    python -m reports.quadruped_bench [RUN ...] [--episodes 256] [--seed 12345]

Without RUN it reads the runs of ``make train-quadruped`` (runs/quadruped-aug-s*,
runs/quadruped-naive-s*) and the trials of the quadruped sweep (runs/sweeps/quadruped-local/
trials/both-*, none-*). Per arm and seed one run counts: a finished one before an unfinished
one, the sweep's before a hand-trained one; a run of another recipe than the arm's preset today (a
config field or the task digest differs: ``recipe_difference``) is listed and not read. Every
run's saved actor.pt is evaluated here on fresh episodes (reports/quadruped_eval.py;
metrics.csv is not read for any target).

Targets (common/targets.py, ``QUADRUPED``): one run, augmented, seed 0: accurate jump,
median apex error, apex-vs-command slope, env steps and training wall-clock; 5 seeds of the
augmented arm: median and worst accurate jump. Each prints OK, MISSED or open (not measurable
yet: no such run, a run still training, fewer than 5 finished seeds). The augmented-vs-naive
verdict by the report's rules (reports/thesis.py) is printed beside, not judged. Exit status 1
when a measured target is missed, 2 when no run is found.
"""
from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

from common import cli
from common.targets import QUADRUPED

PRESET_OF = {"both": "quadruped-aug", "none": "quadruped-naive"}
NOT_RECIPE = ("name", "seed", "max_env_steps", "eval_every", "eval_episodes", "screen_episodes",
              "checkpoint_every", "eval_seed")
"""config fields a run may differ in from its arm's preset and still be the recipe's: its seed
and name, the env-step budget (a target line judges it) and what only evaluates or saves"""
DEFAULT_GLOBS = ("runs/quadruped-aug-s*", "runs/quadruped-naive-s*",
                 "runs/sweeps/quadruped-local/trials/both-*",
                 "runs/sweeps/quadruped-local/trials/none-*")
ARMS = {"both": "augmented", "none": "naive"}


@dataclass
class Line:
    status: str
    """OK, MISSED or open"""
    text: str


def find_runs(root: Path = Path(".")) -> list[Path]:
    out = []
    for g in DEFAULT_GLOBS:
        out += [p for p in sorted(root.glob(g)) if p.is_dir() and (p / "config.json").is_file()
                and (p / "actor.pt").is_file()]
    return out


def recipe_difference(run: Path, group: str) -> list[str]:
    """What makes ``run`` another recipe than its arm's preset today: the config fields that
    differ (those of ``NOT_RECIPE`` aside; fields added since it ran at their defaults), and the
    task, when its checkpoint was trained on another one (plants.task_digest). [] when none."""
    from reports.recipe import identity, with_defaults
    from training.checkpoint import other_task
    from training.config import TrainConfig
    from training.presets import PRESETS

    saved = with_defaults(json.loads((Path(run) / "config.json").read_text()))
    preset = identity(TrainConfig(**PRESETS[PRESET_OF[group]]))
    out = [f"{k} {saved.get(k)!r}, the preset's {preset.get(k)!r}"
           for k in sorted(set(saved) | set(preset))
           if k not in NOT_RECIPE and saved.get(k) != preset.get(k)]
    other = other_task(run, "quadruped")
    if other is not None:
        out.append(f"task digest {other[0]}, today's {other[1]}")
    return out


def pick(runs: list[Path]) -> tuple[dict[tuple[str, int], dict], list[str]]:
    """{(group, seed): info} of the quadruped augmented / naive runs, one per arm and seed;
    and the notes on runs not used."""
    from reports.quadruped_eval import run_info

    chosen: dict[tuple[str, int], dict] = {}
    notes = []
    for r in runs:
        try:
            info = run_info(r)
        except (OSError, ValueError) as exc:
            notes.append(f"{r}: unreadable ({type(exc).__name__})")
            continue
        if info["system"] != "quadruped" or info["group"] not in ARMS:
            notes.append(f"{r}: not an augmented or naive quadruped run, not read")
            continue
        other = recipe_difference(r, info["group"])
        if other:
            notes.append(f"{r}: another recipe than today's preset ({'; '.join(other)}), not read")
            continue
        info["run"] = r
        info["sweep"] = "sweeps" in r.parts
        key = (info["group"], int(info["seed"]))
        old = chosen.get(key)
        rank = lambda i: (bool(i["finished"]), bool(i["sweep"]))  # noqa: E731
        if old is None or rank(info) > rank(old):
            if old is not None:
                notes.append(f"{old['run']}: {ARMS[key[0]]} seed {key[1]} read from {r} instead")
            chosen[key] = info
        else:
            notes.append(f"{r}: {ARMS[key[0]]} seed {key[1]} read from {old['run']} instead")
    return chosen, notes


def _budget_steps(run: Path, limit: int) -> int:
    """The env-step limit in whole iterations of the run (the trainer ends an iteration)."""
    cfg = json.loads((Path(run) / "config.json").read_text())
    per = int(cfg.get("n_envs", 1)) * int(cfg.get("n_steps", 1))
    return math.ceil(limit / per) * per


def judge(chosen: dict, evals: dict, t=QUADRUPED) -> list[Line]:
    """The target lines from the chosen runs and their fresh evaluations ({(group, seed):
    FreshEval}); pure, for the tests."""
    lines = []
    one = chosen.get(("both", 0))
    ev = evals.get(("both", 0))
    names = ("accurate jump", "median apex error", "apex-vs-command slope", "env steps",
             "training wall-clock")
    if one is None or ev is None:
        lines += [Line("open", f"{n} (one run, augmented seed 0): no such run") for n in names]
    elif not one["finished"]:
        steps = one["env_steps"] or 0
        lines += [Line("open", f"{n} (one run, augmented seed 0): {one['run']} is still training "
                               f"({steps:,} of {one['max_env_steps']:,} env steps)")
                  for n in names]
    else:
        src = f"{one['run']}, {ev.n} fresh episodes"
        aj, err, sl = ev.accurate_jump, ev.apex_error_median, ev.slope
        lo, hi = t.slope_range
        steps_cap = _budget_steps(one["run"], t.max_env_steps)
        checks = [
            (aj >= t.accurate_jump_min,
             f"accurate jump {aj * 100:.1f}% >= {t.accurate_jump_min * 100:.0f}% ({src})"),
            (not math.isnan(err) and err <= t.apex_error_median_max,
             f"median apex error {err * 100:.1f} cm <= {t.apex_error_median_max * 100:.0f} cm"),
            (not math.isnan(sl) and lo <= sl <= hi,
             f"apex-vs-command slope {sl:.3f} within {lo}-{hi}"),
            (one["env_steps"] <= steps_cap,
             f"env steps {one['env_steps']:,} <= {t.max_env_steps:,} (to the whole iteration: "
             f"{steps_cap:,})"),
            (one["wall_s"] is not None and one["wall_s"] <= t.max_wall_s,
             f"training wall-clock {one['wall_s'] or math.nan:.0f} s <= {t.max_wall_s:.0f} s"),
        ]
        lines += [Line("OK" if ok else "MISSED", text) for ok, text in checks]
    aug = sorted((s, evals[k].accurate_jump) for k, i in chosen.items()
                 if k[0] == "both" and i["finished"] and k in evals for s in [k[1]])
    rates = [r for _, r in aug]
    seeds = ", ".join(f"s{s} {r * 100:.1f}%" for s, r in aug)
    if len(rates) < t.seeds_per_arm:
        why = (f"{len(rates)} finished augmented seed(s) of {t.seeds_per_arm}"
               + (f" ({seeds})" if seeds else ""))
        lines += [Line("open", f"median augmented accurate jump >= "
                               f"{t.median_augmented_min * 100:.0f}%: {why}"),
                  Line("open", f"worst augmented seed >= {t.worst_augmented_min * 100:.0f}%: {why}")]
    else:
        import numpy as np

        med, worst = float(np.median(rates)), min(rates)
        lines += [Line("OK" if med >= t.median_augmented_min else "MISSED",
                       f"median augmented accurate jump {med * 100:.1f}% >= "
                       f"{t.median_augmented_min * 100:.0f}% ({seeds})"),
                  Line("OK" if worst >= t.worst_augmented_min else "MISSED",
                       f"worst augmented seed {worst * 100:.1f}% >= "
                       f"{t.worst_augmented_min * 100:.0f}%")]
    return lines


def precision(evals: dict) -> str:
    """Per arm, the median over seeds of each run's median apex error, at the highest apex (the
    target's) and of the typical jump (not a target: see plants/systems/quadruped.py)."""
    import numpy as np

    parts = []
    for group, arm in ARMS.items():
        evs = [ev for (g, _), ev in sorted(evals.items()) if g == group]
        if evs:
            hi = np.median([ev.apex_error_median for ev in evs]) * 100
            typ = np.median([ev.jump_error_median for ev in evs]) * 100
            parts.append(f"{arm} {hi:.1f} cm highest apex, {typ:.1f} cm typical jump "
                         f"({len(evs)} seeds)")
    return "precision (medians over seeds): " + "; ".join(parts)


def verdict(chosen: dict, evals: dict) -> str:
    """The augmented-vs-naive verdict by the report's rules, from the finished runs here."""
    import pandas as pd

    from reports.quadruped_report import compare

    rows = [{"trial": str(i["run"]), "group": k[0], "status": "done",
             "accurate_jump": evals[k].accurate_jump}
            for k, i in chosen.items() if i["finished"] and k in evals]
    df = pd.DataFrame(rows, columns=["trial", "group", "status", "accurate_jump"])
    c = compare(df)[0]
    return f"{c.claim}: {c.ours}. {c.verdict}"


def _main(argv: list[str] | None) -> int:
    p = cli.ArgumentParser(prog="python -m reports.quadruped_bench",
                           name="reports.quadruped_bench", description=__doc__.splitlines()[0])
    p.add_argument("runs", type=Path, nargs="*", help="quadruped run folders (default: see above)")
    p.add_argument("--episodes", type=int, default=QUADRUPED.eval_episodes)
    p.add_argument("--seed", type=int, default=None, help="fresh episodes' seed (default "
                                                          "reports.quadruped_eval.FRESH_SEED)")
    p.add_argument("--threads", type=int, default=0, help="MuJoCo threads (0: its default)")
    args = p.parse_args(argv)
    from reports.quadruped_eval import FRESH_SEED, cached_evaluation, evaluate_run

    runs = args.runs or find_runs()
    if not runs:
        print("bench-quadruped: no quadruped runs found (runs/quadruped-aug-s*, "
              "runs/quadruped-naive-s*, runs/sweeps/quadruped-local/trials/): train one with "
              "`make train-quadruped` or `make report-quadruped`", file=sys.stderr)
        return 2
    chosen, notes = pick(runs)
    seed = FRESH_SEED if args.seed is None else args.seed
    evals = {}
    print(f"bench-quadruped: the saved actor.pt of each run on {args.episodes} fresh episodes "
          f"(seed {seed}); runs read:")
    for key in sorted(chosen):
        info = chosen[key]
        run = Path(info["run"])
        # a sweep trial's evaluation is the report's, kept under its actor's digest in
        # <sweep>/evals/ (reports.quadruped_eval.cached_evaluation): the same episodes, not run twice
        evals[key] = ev = (cached_evaluation(run, run.parent.parent / "evals", run.name,
                                             args.episodes, seed, nthread=args.threads)
                           if info["sweep"] else
                           evaluate_run(run, args.episodes, seed, nthread=args.threads))
        state = "finished" if info["finished"] else "still training"
        print(f"  {ARMS[key[0]]} seed {key[1]}: {info['run']} ({state}, "
              f"{info['env_steps'] or 0:,} env steps, {info['wall_s'] or 0:.0f} s): accurate "
              f"jump {ev.accurate_jump * 100:.1f}%, median apex error "
              f"{ev.apex_error_median * 100:.1f} cm, slope {ev.slope:.2f}, terminated "
              f"{ev.terminated * 100:.1f}%; typical jump: median error "
              f"{ev.jump_error_median * 100:.1f} cm, slope {ev.jump_slope:.2f}, hop-to-hop "
              f"scatter {ev.jump_scatter_median * 100:.1f} cm")
    for n in notes:
        print(f"  ({n})")
    lines = judge(chosen, evals)
    if args.episodes != QUADRUPED.eval_episodes:
        lines = [Line("open" if ln.status != "open" else ln.status,
                      ln.text + f" [{args.episodes} episodes, not the target's "
                                f"{QUADRUPED.eval_episodes}]") for ln in lines]
    print("targets (issue 23; common/targets.py):")
    for ln in lines:
        print(f"  {ln.status:6s} {ln.text}")
    print(f"verdict: {verdict(chosen, evals)}")
    print(precision(evals))
    missed = [ln for ln in lines if ln.status == "MISSED"]
    if missed:
        print(f"bench-quadruped: {len(missed)} target(s) missed", file=sys.stderr)
    return 1 if missed else 0


def main(argv: list[str] | None = None) -> int:
    return cli.run("reports.quadruped_bench", _main, argv)


if __name__ == "__main__":
    sys.exit(main())
