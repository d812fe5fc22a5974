"""Synthetic trial folders: a metrics.csv with a chosen success curve and a result.json marker,
as the sweep runner leaves them, without training anything."""
import json
from pathlib import Path

import numpy as np
import pandas as pd

from training.run import METRIC_FIELDS


def fake_metrics(success: list[float], steps_per_it: int = 1000, eval_every: int = 1,
                 terminated: float = 0.0, slow: float | None = None, wall_per_it: float = 2.0
                 ) -> pd.DataFrame:
    rows = []
    for i, s in enumerate(success, start=1):
        r = {k: np.nan for k in METRIC_FIELDS}
        r.update(iteration=i, env_steps=i * steps_per_it, wall_s=i * wall_per_it,
                 ep_return=100 * s, terminated=terminated, train_pole_stable=s,
                 learning_rate=5e-4, kl=0.01, action_std=1.0)
        if i % eval_every == 0:
            r.update(eval_pole_stable=s, eval_pole_vertical=s, eval_cart_centered=s,
                     eval_pole_slow=s if slow is None else slow, eval_terminated=terminated)
        rows.append(r)
    return pd.DataFrame(rows, columns=METRIC_FIELDS)


def write_trial(run_dir: Path, success: list[float], **kw) -> Path:
    run_dir.mkdir(parents=True, exist_ok=True)
    df = fake_metrics(success, **kw)
    df.to_csv(run_dir / "metrics.csv", index=False)
    last = df.iloc[-1]
    hit = df[df["eval_pole_stable"] >= 0.95]
    final = float(success[-1])
    (run_dir / "result.json").write_text(json.dumps({
        "trial": run_dir.name, "status": "done", "env_steps": int(last["env_steps"]),
        "wall_s": float(last["wall_s"]), "reached_target": not hit.empty,
        "steps_to_target": int(hit.iloc[0]["env_steps"]) if not hit.empty else None,
        "wall_to_target": float(hit.iloc[0]["wall_s"]) if not hit.empty else None,
        "final": {"episodes": 100, "terminated": int(kw.get("terminated", 0) * 100),
                  "rates": {"pole_stable": final, "pole_vertical": final, "pole_slow": final,
                            "cart_centered": final}, "mean_return": 0.0}}))
    return run_dir
