"""REPORT.md from a sweep directory: figures, tables, the thesis's numbers beside ours."""
from __future__ import annotations

import datetime as dt
import json
import math
import os
import platform
import subprocess
from pathlib import Path

import pandas as pd

from common.atomic import atomic_path, atomic_write
from reports import experiments as E
from reports import figures, thesis
from reports.tables import (PLATEAU_LEVEL, PLATEAU_MAX_STABLE, PLATEAU_MIN_STEPS, PLATEAU_SMOOTH,
                            build_tables, read_trial, summarize, with_plateau, write_tables)



def _git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True, cwd=Path(__file__).parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _steps(v) -> str:
    if v is None or (isinstance(v, float) and (math.isnan(v))):
        return "-"
    if isinstance(v, float) and math.isinf(v):
        return "not reached"
    return f"{v / 1e6:.2f}M"


def _secs(v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return "not reached" if math.isinf(v) else f"{v:.0f} s"


def _duration(s: float) -> str:
    return f"{s / 3600:.2f} h" if s >= 3600 else f"{s:.0f} s"


def _steps_by_budget(budget: E.Budget, keys) -> list[tuple[int, list[str]]]:
    """The experiments grouped by their env-step budget, largest first."""
    by: dict[int, list[str]] = {}
    for k in keys:
        by.setdefault(budget.env_steps(k), []).append(k)
    return sorted(by.items(), reverse=True)


def _extended(sweep_dir: Path, trials) -> list[str]:
    """Trials that first ran to a smaller budget and were continued from their checkpoint."""
    out = []
    for name in trials:
        p = sweep_dir / "trials" / name / "trial.json"
        if p.is_file() and "extended_from" in read_trial(p):
            out.append(name)
    return out


def _pct(v) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v * 100:.1f}%"


def _md_table(header: list[str], rows: list[list]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return out + [""]


def _speed_table(results: pd.DataFrame, experiment: str) -> list[str]:
    s = summarize(results, experiment, "steps_to_95")
    w = summarize(results, experiment, "wall_to_95")
    i = summarize(results, experiment, "iterations_to_95")
    rows = []
    for (_, a), (_, b), (_, c) in zip(s.iterrows(), w.iterrows(), i.iterrows()):
        rows.append([a["config"], f"{a['reached']}/{a['finished']} (of {a['seeds']} planned)",
                     " / ".join(_steps(a[k]) for k in ("min", "median", "max")),
                     " / ".join(_secs(b[k]) for k in ("min", "median", "max")),
                     " / ".join("-" if math.isnan(c[k]) else ("not reached" if math.isinf(c[k])
                                                              else f"{c[k]:.0f}")
                                for k in ("min", "median", "max"))])
    return _md_table(["config", "reached 95% / finished", "env steps to 95% (min / median / max)",
                      "wall-clock to 95% (min / median / max)", "our iterations (min / median / max)"],
                     rows)


def _comparison_table(comps: list[thesis.Comparison]) -> list[str]:
    mark = {True: "yes", False: "**no**", None: "open"}
    p = lambda c: "-" if c.p_value is None or math.isnan(c.p_value) else f"{c.p_value:.2g}"  # noqa: E731
    return _md_table(["claim", "thesis", "ours", "reproduced?", "p (exact rank test)", "verdict"],
                     [[c.claim, c.thesis, c.ours, mark[c.reproduced], p(c), c.verdict] for c in comps])


def _rules() -> list[str]:
    return (["## Verdict rules", "",
             "Every verdict below follows these rules (reports/thesis.py `RULES`, pinned by "
             "tests/reports/test_verdict_rules.py); *yes* means reproduced, **no** not "
             "reproduced, *open* not decided by this data.", ""]
            + [f"{i}. {r}" for i, r in enumerate(thesis.RULES, 1)] + [""])


def _capacity_table(cap: pd.DataFrame) -> list[str]:
    rows = []
    for _, r in cap.iterrows():
        t = ("-" if r["thesis_success"] is None or (isinstance(r["thesis_success"], float)
                                                    and math.isnan(r["thesis_success"]))
             else (f"{int(r['thesis_iterations'])} it" if r["thesis_success"] else "fail"))
        ours = (_steps(r["median_steps_to_95"]) if r["reached_median"] else
                ("fail" if r["finished"] else "not run"))
        f = lambda k: "-" if r.get(k) is None or (isinstance(r.get(k), float) and math.isnan(r.get(k))) \
            else f"{r[k]:.0f}"  # noqa: E731
        rows.append([r["obs"], r["actor"], t, f"{ours} ({r['reached']}/{r['finished']})",
                     r["network_computations"], f("params"), f("checkpoint_bytes"),
                     f("actor_bytes"), f("c_weights_bytes"), f("m4f_flash_bytes"),
                     f("m4f_instructions_mean")])
    return _md_table(["obs", "actor", "thesis: iterations to 95%", "ours: env steps to 95% "
                      "(median; reached/finished)", "network computations (eq. 3.5)", "parameters",
                      "checkpoint B (model.zip)", "actor B (state dict)", "C weights B",
                      "Cortex-M4F flash B", "Cortex-M4F instructions / step (mean)"], rows)


def _coupled_table(results: pd.DataFrame) -> list[str]:
    sub = results[(results["experiment"] == "coupled")]
    rows = []
    for config, g in sub.groupby("config", sort=False):
        d = g[g["status"] == "done"]
        if d.empty:
            rows.append([config, f"0/{len(g)}", "-", "-", "-", "-"])
            continue
        fs = d["final_pole_stable"]
        rows.append([config, f"{len(d)}/{len(g)}",
                     f"{_pct(fs.mean())} ({_pct(fs.min())} to {_pct(fs.max())})",
                     _pct(d["final_terminated"].mean()), _pct(d["train_terminated_last"].mean()),
                     f"{int(d['spinning_plateau'].fillna(False).astype(bool).sum())}/{len(d)}"])
    return _md_table(["reward", "finished", "final pole-stable (mean, min to max)",
                      "final rail terminations (deterministic)", "training terminations (last iteration)",
                      "spinning-pole plateau"], rows)


def _scale_section(number: int, exp: E.Experiment, results: pd.DataFrame, curves: pd.DataFrame,
                   fig_dir: Path) -> list[str]:
    """Table 3.1's two readings of the theta_dot^2 / theta_dot^3 scales, per knockout group."""
    rows = thesis.compare_readings(results)
    p = lambda r: "-" if r.p_value is None or math.isnan(r.p_value) else f"{r.p_value:.2g}"  # noqa: E731
    default = E.PRESETS["train-min"].get("scale_reading", "spec")
    L = [f"## {number}. {exp.title} ({exp.thesis})", "",
         "Table 3.1 prints 0.0002 for theta_dot^2 and 0.0045 for a row labelled \"theta_dot\". "
         "The *spec* reading (SPEC.md) takes that row as theta_dot^3 (theta_dot^2 x 0.0002, "
         "theta_dot^3 x 0.0045); the *swapped* one reads 0.0045 ~ 0.0652^2 and 0.0002 ~ 0.0652^3 "
         "(0.0652 is theta_dot's own scale), so both terms are of order 1 at the speeds the pole "
         "reaches. The dynamics group holds theta_dot^2, the controls group theta_dot^3, both "
         "groups both. Each group trains with each reading on the same seeds; the spec rows are "
         "the knockout runs, and train-min's 1x14 actor (both groups, stop at 95%, its spec seed 0 "
         "the capacity trial) runs with each reading too. Not a thesis claim: the question is "
         "which reading to use, decided by rules 1 and 2 (two-sided). The same ablation with "
         "train-min's own recipe is in the README's tuning log (#10); `make train-min` uses the "
         f"{default} reading, the thesis "
         f"comparisons above the preset `{E.PRESET}`'s "
         f"{E.PRESETS[E.PRESET].get('scale_reading', 'spec')} reading.", "",
         f"![scale readings](figures/{figures.fig_scale(curves, fig_dir / 'scale.png').name})", ""]
    L += _md_table(["group", "spec reading: env steps to 95% (min / median / max)",
                    "swapped reading", "ratio swapped / spec (medians)", "p (exact rank test)",
                    "verdict"],
                   [[r.group, r.spec, r.swapped, r.ratio, p(r), r.verdict] for r in rows])
    return L


COST_FIELDS = ("params", "checkpoint_bytes", "actor_bytes", "c_weights_bytes", "m4f_flash_bytes",
               "m4f_instructions_mean", "m4f_instructions_max", "network_computations")


def _from_tables(out_dir: Path) -> tuple[pd.DataFrame, pd.DataFrame, dict, dict]:
    """results, curves, costs and the sweep's provenance from a report folder's committed tables
    (results.csv, curves.csv.gz, capacity.csv, report.json): a report rebuilt where the trial
    folders are not (a fresh checkout), with today's verdict rules and plateau definition."""
    for name in ("results.csv", "curves.csv.gz", "report.json"):
        if not (out_dir / name).is_file():
            raise FileNotFoundError(f"{out_dir / name}: no committed table to rebuild from")
    results = pd.read_csv(out_dir / "results.csv")
    curves = pd.read_csv(out_dir / "curves.csv.gz")
    if "scale_reading" not in results:  # tables written before the reading was selectable
        results["scale_reading"] = "spec"
    results = with_plateau(results, curves)
    return (results, curves, committed_costs(out_dir),
            json.loads((out_dir / "report.json").read_text()).get("sweep", {}))


def committed_costs(folder: Path) -> dict[str, dict]:
    """{config: cost fields} from a report folder's committed capacity.csv ({} without one)."""
    costs = {}
    if (Path(folder) / "capacity.csv").is_file():
        for _, r in pd.read_csv(Path(folder) / "capacity.csv").iterrows():
            costs[r["config"]] = {k: r[k] for k in COST_FIELDS if k in r and pd.notna(r[k])}
    return costs


def _evaluation_states_note(curves: pd.DataFrame) -> list[str]:
    """Which trials' evaluations drew fresh initial states (a seed per evaluation, ``eval_seed`` in
    their metrics) and which replayed one fixed set (trials run before evaluations had seeds)."""
    if "trial" not in curves or curves.empty:
        return []
    seeded = curves.groupby("trial")["eval_seed"].apply(lambda s: s.notna().any()) \
        if "eval_seed" in curves else pd.Series(False, index=curves["trial"].unique())
    fixed = sorted(seeded.index[~seeded.astype(bool)])
    if not fixed:
        return ["- Every evaluation drew fresh initial states (its seed is in the trial's "
                "metrics.csv, `eval_seed`)."]
    return [f"- {len(fixed)} of {len(seeded)} trials ran before evaluations had their own seeds: "
            "each of their evaluations replayed one fixed set of initial states (training is "
            "the same; only the evaluation that reads success, and so where a run stopped, can "
            "differ). The others drew fresh initial states for every evaluation (`eval_seed` "
            "in their metrics)."]


def _carried_sources(carry_over: Path, names: list[str]) -> dict[str, list[str]]:
    """{where a carried trial ran: its names}: a trial the earlier report had carried itself keeps
    the source it named; the others ran in the earlier report's own sweep."""
    prior = _prior_sweep(carry_over)
    here = (f"{carry_over}, the tables of the sweep `{prior.get('sweep_dir', '?')}` at commit "
            f"`{prior.get('commit', '?')}` ({prior.get('date', '?')})")
    earlier = {n: src for src, ns in prior.get("carried", {}).items() for n in ns}
    out: dict[str, list[str]] = {}
    for n in names:
        out.setdefault(earlier.get(n, here), []).append(n)
    return out


def _prior_sweep(folder: Path) -> dict:
    """The provenance an earlier report recorded (report.json), {} when it has none."""
    p = Path(folder) / "report.json"
    try:
        return json.loads(p.read_text()).get("sweep", {}) if p.is_file() else {}
    except (json.JSONDecodeError, OSError):
        return {}


def write_report(sweep_dir: Path, out_dir: Path, budget: E.Budget, keys=E.EXPERIMENT_KEYS,
                 measure_cost: bool | None = None, log=print, from_tables: bool = False,
                 carry_over: Path | None = None) -> Path:
    """REPORT.md and its tables from the trials in ``sweep_dir``, or (``from_tables``) from the
    tables an earlier report left in ``out_dir``; ``carry_over``: a report folder whose committed
    rows stand for the planned trials without a folder that they match (reports.carry)."""
    from reports.carry import load
    from reports.cost import capacity_costs

    sweep_dir, out_dir = Path(sweep_dir), Path(out_dir)
    base = E.base_config()
    tv = {**E.PRESETS[E.PRESET], **budget.trainer}
    if from_tables:
        results, curves, costs, sweep = _from_tables(out_dir)
        cost_note = sweep.get("cost_note", "cost columns from capacity.csv")
    else:
        rows = E.plan(budget, tuple(keys))
        carried = load(carry_over, budget) if carry_over is not None else None
        results, curves = build_tables(sweep_dir, rows, budget, write=False, carried=carried)
        carried_names = sorted(carried.served) if carried is not None else []
        ext = _extended(sweep_dir, results.drop_duplicates("trial")["trial"])  # reads trial.json
        ext += [n for n in _prior_sweep(carry_over).get("extended_trials", []) if n in carried_names] \
            if carried_names else []
        write_tables(sweep_dir, results, curves)  # every input read and checked: now write
        measure = budget.cost if measure_cost is None else measure_cost
        costs, cost_note = capacity_costs(results, sweep_dir, measure, log=log) \
            if "capacity" in keys else ({}, "")
        if carried is not None and "capacity" in keys:  # carried sizes: their committed costs
            old = {k: v for k, v in committed_costs(carry_over).items() if k not in costs}
            costs.update(old)
            if old:
                cost_note += (f"; for the {len(old)} carried size(s) the cost columns are "
                              f"those of {carry_over}/capacity.csv")
        sweep = {"sweep_dir": str(sweep_dir), "commit": _git_commit(),
                 "date": dt.date.today().isoformat(),
                 "machine": f"{platform.node()}, {os.cpu_count()} CPUs", "cost_note": cost_note,
                 "extended_trials": ext,
                 **({"carried": _carried_sources(carry_over, carried_names)}
                    if carried_names else {}),
                 "recipe": {k: tv.get(k, getattr(base, k)) for k in
                            ("n_envs", "n_steps", "eval_every", "screen_episodes", "eval_episodes")}}
    out_dir.mkdir(parents=True, exist_ok=True)
    fig_dir = out_dir / "figures"
    cap = thesis.capacity_rows(results, costs)
    comps = thesis.compare_all(results, cap, thesis_budget=budget.name == "full")
    exps = E.experiments(budget)
    tv = {**tv, **sweep.get("recipe", {})}  # the recipe the trials ran with
    n_envs, n_steps = tv.get("n_envs", base.n_envs), tv.get("n_steps", base.n_steps)
    done = results.drop_duplicates("trial")
    n_done = int((done["status"] == "done").sum())
    total_wall = float(done["wall_s"].fillna(0).sum())
    with atomic_path(out_dir / "results.csv") as tmp:
        results.to_csv(tmp, index=False)
    with atomic_path(out_dir / "capacity.csv") as tmp:
        cap.to_csv(tmp, index=False)
    if not from_tables:
        with atomic_path(out_dir / "curves.csv.gz") as tmp:
            curves.to_csv(tmp, index=False, compression="gzip")

    L: list[str] = []
    origin = (f"Rebuilt by `python -m reports report --budget {budget.name} --from-tables` on "
              f"{dt.date.today().isoformat()} at commit `{_git_commit()}` from the committed tables "
              f"beside it (results.csv, curves.csv.gz, capacity.csv), which the sweep "
              f"`{sweep.get('sweep_dir', '?')}` produced at commit `{sweep.get('commit', '?')}` on "
              f"{sweep.get('date', '?')}; its trial folders were not at hand, so the verdicts and "
              "the plateau are recomputed from those tables." if from_tables else
              f"Generated by `python -m reports report --budget {budget.name}` on "
              f"{sweep['date']} at commit `{sweep['commit']}` from `{sweep_dir}`.")
    L += ["# Cartpole: the thesis's results, reproduced on our MuJoCo cart-pole", "", origin, ""]
    L += _rules()
    L += ["## Budget of this report", "",
          f"**{budget.name}**: {budget.description}.", "",
          "- env steps per trial: " + "; ".join(
              f"{', '.join(ks)}: {steps:,} (= {steps / (n_envs * n_steps):.0f} of our iterations of "
              f"{n_envs} envs x {n_steps} steps = {steps / E.THESIS_ITERATION_STEPS:.1f} thesis "
              "iterations of 196,608 steps)" for steps, ks in _steps_by_budget(budget, keys)),
          "- seeds: " + ", ".join(f"{k} {v}" for k, v in budget.seeds.items() if k in keys),
          f"- trials finished: {n_done} of {len(done)} planned; their wall-clock adds up to "
          f"{_duration(total_wall)} ({sweep.get('machine', '?')})",
          f"- recipe: preset `{E.PRESET}` from training/presets.py, plain PPO frozen for the "
          f"thesis comparisons (each trial's config.json holds the exact values it ran with)", ""]
    if budget.name != "full":
        L += ["> **Read with care.** This budget is smaller than the thesis's (5000 iterations of "
              "196,608 env steps, and likely more seeds). A config that did not reach 95% here may "
              "reach it with more steps; \"not reached\" means *not within this budget*. "
              "`make report FULL=1` on a cluster runs the thesis-like budget.", ""]
    if (out_dir / "DISCUSSION.md").is_file():
        L += ["A discussion of these results, written by hand for the sweep it names, is in "
              "[DISCUSSION.md](DISCUSSION.md) (this file is generated; that one is not).", ""]
    if n_done < len(done):
        L += [f"> **Incomplete:** {len(done) - n_done} planned trial(s) have no result; the "
              "tables count them as not finished. Re-run the sweep to complete them.", ""]
    L += ["## The thesis's numbers and ours", "",
          "Thesis numbers are in its iterations (16,384 agents x 12 steps); ours in env steps, "
          "so only ratios, orderings and success rates are compared, by the verdict rules above.", ""]
    all_comps = [c for k in keys for c in comps[k]]
    L += _comparison_table(all_comps)

    section = iter(range(1, 100))
    if "speed" in keys:
        L += [f"## {next(section)}. {exps['speed'].title} ({exps['speed'].thesis})", "",
              f"Actor {E.arch(budget.full_actor)} for both observation sets (our choice: the thesis "
              "does not state its full-sized actor); runs stop at 99%.", "",
              f"![learning speed](figures/{figures.fig_speed(curves, fig_dir / 'speed.png').name})", ""]
        L += _speed_table(results, "speed")
    if "knockouts" in keys:
        L += [f"## {next(section)}. {exps['knockouts'].title} ({exps['knockouts'].thesis})", "",
              f"![knockouts](figures/{figures.fig_knockouts(curves, fig_dir / 'knockouts.png').name})", ""]
        L += _speed_table(results, "knockouts")
    if "scale" in keys:
        L += _scale_section(next(section), exps["scale"], results, curves, fig_dir)
    if "architecture" in keys:
        exp = exps["architecture"]
        L += [f"## {next(section)}. {exp.title} ({exp.thesis})", "",
              f"The headline A/B of section 1 uses {E.arch(budget.full_actor)} for both arms, which "
              "need not suit naive observations (in the committed local sweep naive 3x32 needed a "
              "third of naive 2x64's steps). "
              f"Here both arms use {E.arch(budget.control_actor)}, the fastest naive size of the "
              "capacity grid, so a bad naive architecture cannot make the augmented arm look fast; "
              "runs stop at 95%. Its verdict is in the table above.", "",
              f"![architecture control](figures/"
              f"{figures.fig_architecture(curves, fig_dir / 'architecture.png').name})", ""]
        L += _speed_table(results, "architecture")
    if "capacity" in keys:
        p = figures.fig_capacity(cap, budget.env_steps("capacity"), fig_dir / "capacity.png")
        sa, sn = thesis.smallest_success(cap, "augmented"), thesis.smallest_success(cap, "naive")
        L += [f"## {next(section)}. {exps['capacity'].title} ({exps['capacity'].thesis})", "",
              f"Success: median seed reaches 95% deterministic pole-stable success within "
              f"{budget.env_steps('capacity'):,} env steps (the thesis: within 5000 iterations). Smallest by "
              "eq. 3.5 network computations. " + cost_note + ".", "",
              f"- smallest augmented success: {f'{sa[0]} ({sa[1]} computations)' if sa else 'none'}",
              f"- smallest naive success: {f'{sn[0]} ({sn[1]} computations)' if sn else 'none'}",
              "", f"![capacity](figures/{p.name})", ""]
        L += _capacity_table(cap)
        L += ["The thesis's storage numbers (427.8 kB, 435.7 kB) are its training `.pt` files; "
              "our checkpoint column is the SB3 `model.zip` (actor, critic and optimizer state), the "
              "actor column the actor alone, the C column the float32 weights the generated C holds.", ""]
    if "coupled" in keys:
        cfgs = [c.name for c in exps["coupled"].configs]
        best = [cfgs[0]] + [c for c in cfgs if "4 pi" in c]
        L += [f"## {next(section)}. {exps['coupled'].title} ({exps['coupled'].thesis})", "",
              f"Naive observations, actor {E.arch(budget.full_actor)}, every run trains to the end of "
              "its budget (no early stop): \"at convergence\" here means at the end of the budget.", "",
              f"![sigma sweep](figures/{figures.fig_coupled_sweep(curves, fig_dir / 'coupled_sweep.png').name})",
              "", f"![baseline vs 4 pi](figures/"
              f"{figures.fig_coupled_best(curves, fig_dir / 'coupled_best.png', best).name})", ""]
        L += _coupled_table(results)
        L += [f"Spinning-pole plateau: the per-step training reward (mean over {PLATEAU_SMOOTH} "
              f"iterations) at or above {PLATEAU_LEVEL:.0%} of what a pole turning at constant speed "
              "with the cart centred collects under the run's reward (6.46 per step uncoupled, "
              "5.83 with sigma_switch = 4 pi, 3.99 with (0.2 pi)^2), while the deterministic "
              f"pole-stable success stays below {PLATEAU_MAX_STABLE:.0%}, for at least "
              f"{PLATEAU_MIN_STEPS / 1e6:g}M env steps. The thesis saw it in its pole-position "
              "reward curve; our metrics hold the summed reward, so the level is set per reward. "
              "Validated on this sweep: it flags every run that ended its budget below 95% and "
              "none of the runs that reached 95% within 2M steps.", ""]
    L += ["## Method", "",
          "- Each trial is one `Trainer(TrainConfig(...)).run()` in a Ray task (1 CPU, one torch "
          "and one MuJoCo thread), its run folder under the sweep directory; the tables "
          "(`results.csv`, `curves.csv.gz` beside this report) are rebuilt from those folders.",
          "- Success is the deterministic policy's pole-stable rate on fresh episodes, evaluated "
          f"every {tv.get('eval_every', base.eval_every)} iterations on "
          f"{tv.get('screen_episodes', base.screen_episodes)} episodes, and on "
          f"{tv.get('eval_episodes', base.eval_episodes)} when that screen reaches the run's "
          "target, which then decides (the thesis plots training success); env steps to 95% are "
          "those of the first evaluation at or above 95% (in runs that stop at 99%, a screen), "
          "so they are resolved to one evaluation interval.",
          *_evaluation_states_note(curves),
          *([f"- {len(ext)} trial(s) first ran to a smaller env-step budget and were continued "
             "from their last checkpoint when the budget grew (fresh episodes and random stream "
             "from there; `extended_from` in their trial.json): " + ", ".join(ext) + "."]
            if (ext := sweep.get("extended_trials")) else []),
          *[f"- {len(names)} trial(s) were carried over from {source}, whose trial folders were "
            "not at hand: their rows and curves are those tables' (same name, observation group, "
            "scale reading, actor, reward and target, frozen preset; reports/carry.py): "
            + ", ".join(names) + "." for source, names in sweep.get("carried", {}).items()],
          "- Curves: median over seeds, band from min to max; a run that stopped at its target is "
          "held at its last evaluation.",
          "- Choices the thesis leaves open, made here:", *[f"  - {c}" for c in E.CHOICES],
          *([f"  - this budget uses a {E.arch(budget.full_actor)} actor instead of "
             f"{E.arch(E.FULL_ACTOR)} (smaller, faster)"] if budget.full_actor != E.FULL_ACTOR else []),
          "",
          "## Reproduce", "",
          "```", "make report          # local budget on this machine (about 4 hours from scratch; resumable)",
          "make report CARRY=reports/cartpole   # only the trials the committed tables do not hold",
          "make report FULL=1   # thesis-like budget; RAY_ADDRESS=... to run it on a cluster",
          "make report-quick    # the smoke version (build/report-quick/)", "```", ""]
    path = out_dir / "REPORT.md"
    atomic_write(path, "\n".join(L))
    atomic_write(out_dir / "report.json", json.dumps({
        "budget": budget.name, "env_steps_per_trial": budget.env_steps(),
        "env_steps_by_experiment": {k: budget.env_steps(k) for k in keys}, "trials_finished": n_done,
        "trials_planned": len(done), "sweep": sweep,
        "comparisons": {k: [c.__dict__ for c in comps[k]] for k in keys},
    }, indent=2, default=str))
    return path
