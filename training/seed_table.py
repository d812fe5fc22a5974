"""Train a preset on several seeds, one after another, and tabulate each seed's time to target.

    python -m training.seed_table --seeds 0-9 --out runs/seed-table [--preset train-min]
                                  [-- --critic-hidden 32 32 ...]

Each seed is its own ``python -m training --preset P --seed N`` process (what ``make train-min``
runs), so its wall-clock includes start-up and its CPU-seconds (user + sys of that process and
its threads) are what the machine spent on it. Flags after ``--`` go to every run. After every
seed the table is rewritten (atomically) as ``<out>/seed-table.csv`` and ``<out>/seed-table.md``;
a seed whose run already finished under ``<out>/runs`` is read back, not trained again, so an
interrupted table continues where it stopped (with the same preset and flags: others are
refused). Wall-clock figures mean something only on a quiet machine; on a shared one compare
env steps and CPU-seconds.
"""
from __future__ import annotations

import csv
import io
import json
import os
import resource
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from common import cli
from common.atomic import atomic_write
from common.cli import UserError

PROG = "python -m training.seed_table"
FIELDS = ("seed", "reached", "env_steps_to_target", "wall_s_to_target", "wall_s_command",
          "cpu_s_command", "final_success", "final_episodes", "env_steps_run", "load_avg_1min")


class SeedTableError(UserError, ValueError):
    pass


@dataclass
class Row:
    seed: int
    reached: bool
    env_steps_to_target: int | None
    wall_s_to_target: float | None
    wall_s_command: float | None
    cpu_s_command: float | None
    final_success: float | None
    final_episodes: int | None
    env_steps_run: int
    load_avg_1min: float | None


def parse_seeds(text: str) -> list[int]:
    """``0-9``, ``3``, ``0,2,5-7`` -> a sorted list without repeats.

    >>> parse_seeds("0-3,7")
    [0, 1, 2, 3, 7]
    """
    seeds: set[int] = set()
    for part in text.split(","):
        lo, sep, hi = part.strip().partition("-")
        try:
            a = int(lo)
            b = int(hi) if sep else a
        except ValueError:
            raise SeedTableError(f"--seeds: {text!r} is not a list of seeds like 0-9 or 0,2,5-7") from None
        if a < 0 or b < a:
            raise SeedTableError(f"--seeds: {part!r} is not a range of seeds >= 0")
        seeds.update(range(a, b + 1))
    return sorted(seeds)


def finished_row(run_dir: Path, seed: int, timing: dict | None) -> Row | None:
    """The row of a finished run (its checkpoint.json and metrics.csv), or None if it did not
    finish (killed, or never started)."""
    ckpt, cfg_path, metrics = (run_dir / n for n in ("checkpoint.json", "config.json", "metrics.csv"))
    if not (ckpt.is_file() and cfg_path.is_file() and metrics.is_file()):
        return None
    state, cfg = json.loads(ckpt.read_text()), json.loads(cfg_path.read_text())
    steps = state.get("steps_to_target")
    if steps is None and state["env_steps"] < cfg["max_env_steps"]:
        return None  # a periodic checkpoint: the run stopped before its end
    last_eval = None
    with open(metrics, newline="") as f:
        for r in csv.DictReader(f):
            if r.get("eval_episodes"):
                last_eval = r
    headline = f"eval_{_headline(cfg)}"
    timing = timing or {}
    wall = state.get("wall_to_target")
    return Row(seed, steps is not None, steps, None if wall is None else round(wall, 1),
               timing.get("wall_s"), timing.get("cpu_s"),
               float(last_eval[headline]) if last_eval else None,
               int(last_eval["eval_episodes"]) if last_eval else None,
               int(state["env_steps"]), timing.get("load_avg_1min"))


def _headline(cfg: dict) -> str:
    from plants.systems import get_system

    return get_system(cfg["system"]).success_metrics[0]


def train_seed(preset: str, seed: int, runs: Path, extra: list[str]) -> dict:
    """Run one seed as its own process; its wall-clock, CPU-seconds and the load beforehand."""
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    cmd = [sys.executable, "-m", "training", "--preset", preset, "--seed", str(seed),
           "--runs-dir", str(runs), "--name", f"{preset}-s{seed}", "--no-progress", *extra]
    print(f"seed {seed}: {' '.join(cmd[1:])}", flush=True)
    rc = subprocess.run(cmd).returncode
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if rc not in (0, 1):  # 1: ran its budget without reaching the target
        raise SeedTableError(f"seed {seed}: `{' '.join(cmd[1:])}` failed with exit status {rc}")
    return {"wall_s": round(wall, 1), "cpu_s": round(cpu, 1), "load_avg_1min": round(load, 2)}


def _fmt(v: object, kind: str = "") -> str:
    if v is None:
        return "-"
    if kind == "int":
        return f"{v:,}"
    if kind == "pct":
        return f"{v * 100:.1f}%"
    if kind == "s":
        return f"{v:.1f}"
    return str(v)


def write_table(out: Path, rows: list[Row], preset: str, extra: list[str]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=FIELDS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow(asdict(r))
    atomic_write(out / "seed-table.csv", buf.getvalue())
    lines = [f"`python -m training --preset {preset} --seed N {' '.join(extra)}`".replace(" `", "`"),
             "",
             "| seed | env steps to target | wall-clock to target (s) | whole command (s) | "
             "CPU-s | final success (episodes) | load avg before |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        to = _fmt(r.env_steps_to_target, "int") if r.reached else f"not reached in {r.env_steps_run:,}"
        lines.append(f"| {r.seed} | {to} | {_fmt(r.wall_s_to_target, 's')} | "
                     f"{_fmt(r.wall_s_command, 's')} | {_fmt(r.cpu_s_command, 's')} | "
                     f"{_fmt(r.final_success, 'pct')} ({_fmt(r.final_episodes)}) | "
                     f"{_fmt(r.load_avg_1min)} |")
    atomic_write(out / "seed-table.md", "\n".join(lines) + "\n")


def _main(argv: list[str]) -> int:
    from training.presets import PRESETS

    extra: list[str] = []
    if "--" in argv:
        cut = argv.index("--")
        argv, extra = argv[:cut], argv[cut + 1:]
    ap = cli.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-9", help="seeds to train, e.g. 0-9 or 0,3,5-7 (default 0-9)")
    ap.add_argument("--out", type=Path, default=Path("runs/seed-table"),
                    help="folder for the table and the runs (default runs/seed-table)")
    ap.add_argument("--preset", default="train-min", choices=sorted(PRESETS))
    args = ap.parse_args(argv)
    seeds = parse_seeds(args.seeds)
    runs = args.out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    timings_path = args.out / "timings.json"
    command = {"preset": args.preset, "flags": extra}
    saved = json.loads(timings_path.read_text()) if timings_path.is_file() else {"command": command}
    if saved.get("command") != command:
        raise SeedTableError(f"{args.out}: its runs are of {saved.get('command')}, not {command}; "
                             f"choose another --out")
    timings = saved.setdefault("seeds", {})
    rows: list[Row] = []
    for seed in seeds:
        run_dir = runs / f"{args.preset}-s{seed}"
        row = finished_row(run_dir, seed, timings.get(str(seed)))
        if row is None:
            if run_dir.exists():  # an unfinished run: start it again from nothing
                from training.run_folder import clear

                clear(run_dir)  # what the training wrote, nothing else
            timings[str(seed)] = train_seed(args.preset, seed, runs, extra)
            atomic_write(timings_path, json.dumps(saved, indent=2))
            row = finished_row(run_dir, seed, timings[str(seed)])
            if row is None:
                raise SeedTableError(f"seed {seed}: the run left no finished checkpoint in {run_dir}")
        rows.append(row)
        write_table(args.out, rows, args.preset, extra)
    print((args.out / "seed-table.md").read_text(), end="")
    print(f"written: {args.out / 'seed-table.md'}, {args.out / 'seed-table.csv'}")
    return 0


def main(argv: list[str] | None = None) -> int:
    from common import cli

    return cli.run(PROG, _main, argv)


if __name__ == "__main__":
    sys.exit(main())
