"""Learning-curve PNG from a run's metrics.csv: success (with a wall-clock axis on top, since the
README reports wall-clock to the target), episode return and action std, and the adaptive
learning rate with the KL it follows. Legends sit below the axes, never over the data."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from common.atomic import atomic_path


def _wall_axis(ax, steps_m: np.ndarray, wall_s: np.ndarray) -> None:
    """A top x axis in wall-clock minutes, mapped from env steps through the run's own rows."""
    if len(steps_m) < 2 or not (np.all(np.diff(steps_m) > 0) and np.all(np.diff(wall_s) > 0)):
        return
    minutes = wall_s / 60.0
    top = ax.secondary_xaxis("top", functions=(lambda s: np.interp(s, steps_m, minutes),
                                               lambda m: np.interp(m, minutes, steps_m)))
    from matplotlib.ticker import MaxNLocator

    top.xaxis.set_major_locator(MaxNLocator(5))
    top.set_xlabel("wall-clock (min)")


SUMMARY_SUFFIXES = ("_slope",)
"""eval_ columns that are statistics of an evaluation, not errors in metres (kept off that axis)"""


def plot_learning_curve(metrics_csv: Path, out_png: Path, target: float | None = 0.95) -> None:
    if not Path(metrics_csv).is_file():
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    df = pd.read_csv(metrics_csv)
    if df.empty:
        return
    steps = (df["env_steps"] / 1e6).to_numpy()
    fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(15, 4.6))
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
    _wall_axis(ax1, steps, df["wall_s"].to_numpy(dtype=float))
    # a system's error metrics (eval_ columns that are not success rates), on a metre axis
    bookkeeping = {"eval_terminated", "eval_episodes", "eval_seed"} | {
        c for c in df.columns if c.endswith(SUMMARY_SUFFIXES)}
    errors = [c for c in df.columns if c.startswith("eval_") and c not in bookkeeping
              and c[len("eval_"):] not in metrics]
    ax1b = None
    if errors:
        ax1b = ax1.twinx()
        for c in errors:
            ax1b.plot(ev["env_steps"] / 1e6, ev[c], "s-", color="tab:brown", ms=3,
                      label=c[len("eval_"):].replace("_", " "))
        ax1b.set_ylim(bottom=0)
        ax1b.set_ylabel(", ".join(c[len("eval_"):].replace("_", " ") for c in errors),
                        color="tab:brown")

    ax2.plot(steps, df["ep_return"], label="episode return")
    ax2.set(xlabel="environment steps (M)", ylabel="return", title="return and exploration")
    ax2b = ax2.twinx()
    ax2b.plot(steps, df["action_std"], color="tab:red", alpha=0.6, label="action std")
    ax2b.set_ylabel("action std", color="tab:red")

    ax3.plot(steps, df["learning_rate"], color="tab:green", label="learning rate")
    ax3.set(xlabel="environment steps (M)", ylabel="learning rate", yscale="log",
            title="adaptive learning rate and KL")
    ax3b = ax3.twinx()
    kl = df["kl"].where(df["kl"] > 0)
    if kl.notna().any():
        ax3b.plot(steps, kl, color="tab:purple", alpha=0.6, label="KL (last minibatch)")
        ax3b.set_yscale("log")
    ax3b.set_ylabel("KL", color="tab:purple")

    for ax, twin in ((ax1, ax1b), (ax2, ax2b), (ax3, ax3b)):
        handles, labels = ax.get_legend_handles_labels()
        if twin is not None:
            h2, l2 = twin.get_legend_handles_labels()
            handles, labels = handles + h2, labels + l2
        ax.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, -0.17), ncol=2,
                  fontsize=8, frameon=False)
    fig.tight_layout()
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
