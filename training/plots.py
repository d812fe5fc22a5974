"""Learning-curve PNG from a run's metrics.csv."""
from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402


def plot_learning_curve(metrics_csv: Path, out_png: Path, target: float | None = 0.95) -> None:
    if not Path(metrics_csv).is_file():
        return
    df = pd.read_csv(metrics_csv)
    if df.empty:
        return
    steps = df["env_steps"] / 1e6
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    metrics = [c[len("train_"):] for c in df.columns if c.startswith("train_")]
    head = metrics[0]  # the system's headline success metric
    ax1.plot(steps, df[f"train_{head}"] * 100, label="training (stochastic)", alpha=0.6)
    ev = df.dropna(subset=[f"eval_{head}"])
    ax1.plot(ev["env_steps"] / 1e6, ev[f"eval_{head}"] * 100, "o-", label="deterministic eval")
    for m in metrics[1:]:
        ax1.plot(ev["env_steps"] / 1e6, ev[f"eval_{m}"] * 100, ".--", lw=0.8, label=f"eval {m}")
    if target:
        ax1.axhline(target * 100, color="k", lw=0.8, ls=":", label=f"target {target * 100:.0f}%")
    ax1.set(xlabel="environment steps (M)", ylabel="success (%)", ylim=(-2, 102),
            title=f"{head.replace('_', ' ')} success")
    ax1.legend(loc="lower right", fontsize=8)
    ax2.plot(steps, df["ep_return"], label="episode return")
    ax2.set(xlabel="environment steps (M)", ylabel="return", title="episode return")
    ax2b = ax2.twinx()
    ax2b.plot(steps, df["action_std"], color="tab:red", alpha=0.5, label="action std")
    ax2b.set_ylabel("action std", color="tab:red")
    fig.tight_layout()
    tmp = Path(out_png).with_name(Path(out_png).stem + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, out_png)
