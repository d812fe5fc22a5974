"""The scale-reading ablation: env steps to 95% per seed for each reading, and the exact rank
test between the readings, from a folder of finished train-min runs.

    python -m reports.scale_ablation runs/ablation
    python -m reports.scale_ablation runs/arch-control --by augmentation_group

``--by KEY`` groups the runs by another config.json key (default ``scale_reading``), so the
same table and test serve any two-arm comparison of steps to target, e.g. the architecture
control of REPORT.md (augmented vs naive at one actor size).

Each run folder's config.json says its reading and seed; checkpoint.json its steps to target
(none after the whole budget: not reached, ranked as the slowest; runs still training are left
out). Wall-clock is printed for
reference only: it depends on what else the machine was doing.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from common import cli
from reports.ranktest import mann_whitney_exact


def collect(folder: Path, by: str = "scale_reading",
            ) -> dict[str, dict[int, tuple[float, float | None, int]]]:
    """{arm (config[by]): {seed: (steps to target or inf, wall-clock to target, env steps run)}}."""
    out: dict[str, dict[int, tuple[float, float | None, int]]] = {}
    for cfg_path in sorted(Path(folder).glob("*/config.json")):
        ckpt = cfg_path.with_name("checkpoint.json")
        if not ckpt.is_file():
            continue
        cfg, state = json.loads(cfg_path.read_text()), json.loads(ckpt.read_text())
        steps = state.get("steps_to_target")
        if "env_steps" not in state or (steps is None and state["env_steps"] < cfg["max_env_steps"]):
            continue  # still training (a periodic checkpoint), or not a run
        arm = cfg.get(by, "spec" if by == "scale_reading" else None)
        out.setdefault(str(arm), {})[int(cfg["seed"])] = (
            math.inf if steps is None else float(steps), state.get("wall_to_target"),
            int(state["env_steps"]))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = cli.ArgumentParser(prog="python -m reports.scale_ablation", description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument("--by", default="scale_reading", help="config.json key naming the arms")
    args = ap.parse_args(argv)
    data = collect(args.folder, args.by)
    if not data:
        print(f"error: no finished runs under {args.folder}", file=sys.stderr)
        return 2
    seeds = sorted({s for d in data.values() for s in d})
    readings = sorted(data)
    print("| seed | " + " | ".join(f"{args.by} {r}: env steps to 95% (wall-clock, machine shared)"
                                    for r in readings) + " |")
    print("|---|" + "---|" * len(readings))
    for s in seeds:
        cells = []
        for r in readings:
            if s not in data[r]:
                cells.append("-")
                continue
            steps, wall, ran = data[r][s]
            cells.append(f"not reached in {ran:,}" if math.isinf(steps)
                         else f"{steps:,.0f} ({wall:.0f} s)")
        print(f"| {s} | " + " | ".join(cells) + " |")
    for r in readings:
        v = sorted(x[0] for x in data[r].values())
        med = v[len(v) // 2] if len(v) % 2 else (v[len(v) // 2 - 1] + v[len(v) // 2]) / 2
        print(f"{r}: {len(v)} seeds, median {med:,.0f} env steps")
    if len(readings) == 2:
        a, b = ([x[0] for x in data[r].values()] for r in readings)
        print(f"exact Mann-Whitney p ({readings[0]} vs {readings[1]}, {len(a)} vs {len(b)} seeds): "
              f"{mann_whitney_exact(a, b):.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
