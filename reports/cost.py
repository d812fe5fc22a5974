"""Cost columns of the capacity table, from the export's cost report (``export/report.py``).

One export per config (its seed-0 run, or the first finished seed): the sizes do not depend on
the weights, and the instruction counts only through the ELU branches. With ``measure=False``
(or without arm-none-eabi-gcc) only the counts and bytes are filled (``--no-cost`` export).
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd

from common.atomic import atomic_write

M4F = "cortex-m4f"
COST_FIELDS = ("params", "network_computations", "checkpoint_bytes", "actor_bytes",
               "c_weights_bytes", "m4f_flash_bytes", "m4f_instructions_mean",
               "m4f_instructions_max")


def arm_available() -> bool:
    return shutil.which("arm-none-eabi-gcc") is not None


def from_report(r: dict) -> dict:
    """The capacity table's fields from an export report.json."""
    out = {"params": r["params"], "network_computations": r["network_computations"],
           "checkpoint_bytes": r["bytes"]["checkpoint"], "actor_bytes": r["bytes"]["actor"],
           "c_weights_bytes": r["bytes"]["c_weights"]}
    t = r.get("targets", {}).get(M4F)
    if t:
        out["m4f_flash_bytes"] = t["policy_module"]["flash"]
        out["m4f_instructions_mean"] = t["instructions_per_step"]["mean"]
        out["m4f_instructions_max"] = t["instructions_per_step"]["max"]
    return out


def run_cost(run_dir: Path, out_dir: Path, measure: bool) -> dict:
    """Export ``run_dir`` into ``out_dir`` and return the cost fields; cached in cost.json."""
    from export.pipeline import export
    from export.measure.report import network_counts
    from export.sources import load_run

    run_dir, out_dir = Path(run_dir), Path(out_dir)
    cache = out_dir.with_name(out_dir.name + ".cost.json")
    stamp = (run_dir / "actor.pt").stat().st_mtime
    if cache.is_file():
        try:
            c = json.loads(cache.read_text())
        except (OSError, ValueError):
            c = {}  # a damaged cache is measured again
        if isinstance(c, dict) and c.get("actor_mtime") == stamp and c.get("measured") == measure:
            return c["cost"]
    source = load_run(run_dir)
    export(source, out_dir, cost=measure)
    if measure:
        cost = from_report(json.loads((out_dir / "report.json").read_text()))
    else:
        n = network_counts(source.network)
        cost = {"params": n["params"], "network_computations": n["network_computations"],
                "checkpoint_bytes": source.checkpoint_bytes, "actor_bytes": source.actor_bytes,
                "c_weights_bytes": 4 * n["params"]}
    atomic_write(cache, json.dumps({"actor_mtime": stamp, "measured": measure, "cost": cost}))
    return cost


def capacity_costs(results: pd.DataFrame, sweep_dir: Path, measure: bool,
                   log=print) -> tuple[dict[str, dict], str]:
    """{config: cost fields} for the capacity experiment, and a note on what was measured."""
    from export.network import ExportError

    if measure and not arm_available():
        measure = False
        note = "arm-none-eabi-gcc not found: Cortex-M4F columns not measured"
    else:
        note = ("Cortex-M4F columns measured (arm-none-eabi-gcc -O2, instructions counted under "
                "unicorn over 32 seeded states)" if measure else
                "Cortex-M4F columns not measured (--no-cost)")
    costs, failed = {}, []
    sub = results[(results["experiment"] == "capacity") & (results["status"] == "done")]
    for config, g in sub.groupby("config", sort=False):
        run_dir = Path(g.sort_values("seed")["run_dir"].iloc[0])
        if not (run_dir / "actor.pt").is_file():
            continue
        log(f"cost: {config} ({'export + ARM cost' if measure else 'export --no-cost'})")
        out = Path(sweep_dir) / "export" / run_dir.name
        try:
            costs[config] = run_cost(run_dir, out, measure)
        except ExportError as exc:  # one size's export must not cost the whole report
            log(f"cost: {config}: {exc}")
            failed.append(f"{config} ({str(exc).splitlines()[0][:200]})")
            costs[config] = run_cost(run_dir, out, False) if measure else {}
    if failed:
        note += "; the export failed for " + "; ".join(failed)
    return costs, note
