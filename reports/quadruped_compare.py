"""The Mini Cheetah jump, augmented against naive at equal env steps: the evaluations that
training wrote (metrics.csv of each run) drawn per arm and seed, and a table at equal steps.

    python -m reports.quadruped_compare runs/quadruped-aug-s0 runs/quadruped-naive-s0 ... \
        --out reports/quadruped

Writes OUT/curves.png (accurate-jump and height-reached success, apex-height error and
terminations over env steps) and OUT/compare.md (the same at about every million steps, means
over the seeds of each arm, with the seeds and the steps each run reached). The arm of a run is
its config.json's augmentation group. Each evaluation is the run's deterministic screen
(``screen_episodes`` fresh episodes, a new seed each time), so single points are noisy: the
table averages the evaluations within +-0.5M steps of each mark. With fewer than 5 seeds per arm
any difference reads "open" (the verdict rules of reports/thesis.py).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from common import cli
from common.atomic import atomic_path, atomic_write
from common.cli import UserError
from common.run_name import run_dir_arg

ARMS = {"both": "augmented", "none": "naive"}
COLUMNS = ("eval_accurate_jump", "eval_height_reached", "eval_apex_error", "eval_terminated")
LABELS = {"eval_accurate_jump": "accurate jump (%)", "eval_height_reached": "height reached (%)",
          "eval_apex_error": "apex error (m)", "eval_terminated": "terminated (%)"}
PERCENT = {"eval_accurate_jump", "eval_height_reached", "eval_terminated"}
MIN_SEEDS = 5


class CompareError(UserError):
    """A run folder this comparison cannot read."""


def load_runs(paths: list[Path]):
    """[(arm, seed, evaluation rows as a DataFrame)] of the quadruped runs given."""
    import pandas as pd

    runs = []
    for p in paths:
        cfg_path, csv_path = p / "config.json", p / "metrics.csv"
        if not cfg_path.is_file() or not csv_path.is_file():
            raise CompareError(f"{p}: not a run folder (needs config.json and metrics.csv)")
        cfg = json.loads(cfg_path.read_text())
        if cfg.get("system") != "quadruped":
            raise CompareError(f"{p}: a {cfg.get('system')!r} run, not a quadruped one")
        df = pd.read_csv(csv_path)
        missing = [c for c in COLUMNS if c not in df.columns]
        if missing:
            raise CompareError(f"{p}: metrics.csv has no {', '.join(missing)} (trained before the "
                               "apex error existed?)")
        ev = df.dropna(subset=["eval_accurate_jump"])
        arm = ARMS.get(cfg["augmentation_group"], cfg["augmentation_group"])
        runs.append((arm, int(cfg["seed"]), ev.reset_index(drop=True)))
    if not runs:
        raise CompareError("no runs given")
    return runs


def table(runs, marks: list[float]) -> str:
    arms = sorted({a for a, _, _ in runs})
    seeds = {a: sorted(s for b, s, _ in runs if b == a) for a in arms}
    head = "| env steps | " + " | ".join(
        f"{a}: {LABELS[c]}" for c in COLUMNS[:3] for a in arms) + " |"
    lines = [head, "|---|" + "---|" * (3 * len(arms))]
    for m in marks:
        cells = []
        for c in COLUMNS[:3]:
            for a in arms:
                vals = []
                for b, _, ev in runs:
                    near = ev[(ev["env_steps"] - m).abs() <= 0.5e6]
                    if b == a and len(near):
                        vals.append(float(np.nanmean(near[c])))
                v = np.nanmean(vals) if vals and np.isfinite(vals).any() else np.nan
                scale = 100 if c in PERCENT else 1
                cells.append("-" if np.isnan(v) else
                             f"{v * scale:.1f}" if c in PERCENT else f"{v:.3f}")
        lines.append(f"| {m / 1e6:.0f}M | " + " | ".join(cells) + " |")
    reached = ", ".join(f"{a} seed {s}: {int(ev['env_steps'].iloc[-1]):,}"
                        for a, s, ev in sorted(runs, key=lambda r: (r[0], r[1])))
    n = min(len(v) for v in seeds.values())
    verdict = ("open: fewer than 5 seeds per arm, whatever the table shows"
               if n < MIN_SEEDS or len(arms) < 2 else "decide with reports.ranktest")
    return "\n".join([*lines, "", "Seeds: " + "; ".join(f"{a} {seeds[a]}" for a in arms),
                      f"Last evaluation at: {reached}.", f"Augmented ahead at equal steps: {verdict}."])


def plot(runs, out_png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colors = {"augmented": "tab:blue", "naive": "tab:orange"}
    styles = ["-", "--", ":", "-."]
    fig, axes = plt.subplots(1, 4, figsize=(18, 4.4))
    for arm, seed, ev in runs:
        x = ev["env_steps"] / 1e6
        for ax, c in zip(axes, COLUMNS):
            y = ev[c] * (100 if c in PERCENT else 1)
            smooth = y.rolling(3, min_periods=1, center=True).mean()
            ax.plot(x, y, ".", color=colors.get(arm, "k"), alpha=0.3, ms=4)
            ax.plot(x, smooth, styles[seed % len(styles)], color=colors.get(arm, "k"),
                    label=f"{arm} seed {seed}")
    for ax, c in zip(axes, COLUMNS):
        ax.set(xlabel="environment steps (M)", title=LABELS[c])
        if c in PERCENT:
            ax.set_ylim(-2, 102)
        else:
            ax.set_ylim(bottom=0)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.17), ncol=2, fontsize=8,
                  frameon=False)
    fig.suptitle("Mini Cheetah jump: deterministic evaluations during training "
                 "(dots: each screen; lines: mean of 3)", fontsize=10)
    fig.tight_layout()
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def _main(argv: list[str] | None) -> int:
    p = cli.ArgumentParser(prog="python -m reports.quadruped_compare",
                           name="reports.quadruped_compare", description=__doc__.splitlines()[0])
    p.add_argument("runs", type=run_dir_arg, nargs="+", help="quadruped run folders")
    p.add_argument("--out", type=Path, default=Path("reports/quadruped"))
    args = p.parse_args(argv)
    runs = load_runs(args.runs)
    last = max(float(ev["env_steps"].iloc[-1]) for _, _, ev in runs)
    marks = [float(m) * 1e6 for m in range(1, int(last // 1e6) + 1)]
    text = table(runs, marks)
    args.out.mkdir(parents=True, exist_ok=True)
    plot(runs, args.out / "curves.png")
    atomic_write(args.out / "compare.md", "# Mini Cheetah jump: augmented vs naive\n\n"
                 "![curves](curves.png)\n\n" + text + "\n")
    print(text)
    print(f"wrote {args.out / 'curves.png'} and {args.out / 'compare.md'}")
    return 0


def main(argv: list[str] | None = None) -> int:
    from common import cli

    return cli.run("reports.quadruped_compare", _main, argv)


if __name__ == "__main__":
    sys.exit(main())
