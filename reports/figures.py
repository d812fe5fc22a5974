"""PNG figures from the long curves table: median over seeds with a min/max band (as the
thesis's figures 3-1, 3-3, 4-1, 4-2), and the capacity scatter.

A run that stopped at its target is held at its last evaluation up to the longest run of its
config, so the band does not narrow only because finished runs drop out.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from common.atomic import atomic_path  # noqa: E402

EVAL_METRICS = {"eval_pole_stable", "eval_pole_vertical", "eval_pole_slow", "eval_cart_centered",
                "eval_terminated"}


def band(curves: pd.DataFrame, metric: str, x: str = "env_steps", grid: int = 200
         ) -> pd.DataFrame | None:
    """Columns x, median, min, max, n over the seeds of ``curves`` (one config)."""
    if curves.empty or metric not in curves:
        return None
    d = curves.dropna(subset=[metric])
    if d.empty:
        return None
    per_seed = [g.sort_values(x) for _, g in d.groupby("seed")]
    if x == "env_steps":
        xs = np.unique(np.concatenate([g[x].to_numpy(float) for g in per_seed]))
    else:
        xs = np.linspace(0, max(g[x].max() for g in per_seed), grid)
    ys = []
    for g in per_seed:
        gx, gy = g[x].to_numpy(float), g[metric].to_numpy(float)
        y = np.interp(xs, gx, gy, left=np.nan, right=gy[-1]) if x != "env_steps" else \
            pd.Series(gy, index=gx).reindex(xs).ffill().to_numpy()
        ys.append(y)
    y = np.vstack(ys)
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return pd.DataFrame({x: xs, "median": np.nanmedian(y, 0), "min": np.nanmin(y, 0),
                                 "max": np.nanmax(y, 0), "n": np.isfinite(y).sum(0)})


def save_figure(fig, path: Path) -> Path:
    """Lay out, write atomically (the folder made if need be) and close ``fig``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path


def _panel(ax, curves: pd.DataFrame, experiment: str, metric: str, x: str = "env_steps",
           configs: list[str] | None = None, pct: bool = True, target: float | None = 0.95,
           title: str = "", ylabel: str = "") -> None:
    sub = curves[curves["experiment"] == experiment] if "experiment" in curves else curves
    configs = configs or list(dict.fromkeys(sub["config"]))
    scale = 100 if pct else 1
    xs = 1e6 if x == "env_steps" else 1
    for i, c in enumerate(configs):
        b = band(sub[sub["config"] == c], metric, x)
        if b is None:
            continue
        n = int(b["n"].max())
        line, = ax.plot(b[x] / xs, b["median"] * scale, label=f"{c} (n={n})", color=f"C{i}")
        ax.fill_between(b[x] / xs, b["min"] * scale, b["max"] * scale, alpha=0.2,
                        color=line.get_color(), lw=0)
    if not ax.lines:
        ax.text(0.5, 0.5, "no data in this sweep", ha="center", va="center", transform=ax.transAxes,
                color="0.5")
    if target is not None and pct:
        ax.axhline(target * 100, color="k", lw=0.8, ls=":")
    ax.set(xlabel="environment steps (M)" if x == "env_steps" else "wall-clock (s)",
           ylabel=ylabel or ("deterministic pole-stable success (%)" if pct else metric),
           title=title)
    if pct:
        ax.set_ylim(-2, 102)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="best")


def fig_speed(curves: pd.DataFrame, out: Path) -> Path:
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    _panel(axes[0], curves, "speed", "eval_pole_stable", title="augmented vs naive (cf. thesis fig. 3-1)")
    _panel(axes[1], curves, "speed", "eval_pole_stable", x="wall_s", title="the same against wall-clock")
    return save_figure(fig, out)


def fig_knockouts(curves: pd.DataFrame, out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(6.5, 4))
    _panel(ax, curves, "knockouts", "eval_pole_stable", title="augmentation knockouts (cf. thesis fig. 3-3)")
    return save_figure(fig, out)


def fig_scale(curves: pd.DataFrame, out: Path) -> Path:
    """One panel per knockout group (and actor): its spec- and swapped-reading runs. Config names
    end in ", <reading> reading" (reports.experiments)."""
    sub = curves[curves["experiment"] == "scale"] if "experiment" in curves else curves
    names = list(dict.fromkeys(sub["config"])) if "config" in sub else []
    panels = list(dict.fromkeys(c.rsplit(", ", 1)[0] for c in names)) or ["scale readings"]
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 4), squeeze=False)
    for ax, g in zip(axes[0], panels):
        _panel(ax, sub, "scale", "eval_pole_stable",
               configs=[c for c in names if c.rsplit(", ", 1)[0] == g] or ["-"],
               title=f"{g}: scale readings of Table 3.1")
    return save_figure(fig, out)


def fig_architecture(curves: pd.DataFrame, out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(6.5, 4))
    _panel(ax, curves, "architecture", "eval_pole_stable",
           title="architecture control: both arms at one size")
    return save_figure(fig, out)


def fig_coupled_sweep(curves: pd.DataFrame, out: Path) -> Path:
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    _panel(axes[0], curves, "coupled", "eval_pole_stable", target=None,
           title="sigma_switch sweep (cf. thesis fig. 4-1)")
    _panel(axes[1], curves, "coupled", "eval_terminated", target=None,
           title="rail terminations (deterministic)", ylabel="terminated episodes (%)")
    return save_figure(fig, out)


def fig_coupled_best(curves: pd.DataFrame, out: Path, configs: list[str]) -> Path:
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    _panel(axes[0], curves, "coupled", "eval_pole_stable", configs=configs, target=None,
           title="pole-stable success (cf. thesis fig. 4-2)")
    _panel(axes[1], curves, "coupled", "ep_return", configs=configs, pct=False, target=None,
           title="training episode return (the plateau shows here)", ylabel="episode return")
    _panel(axes[2], curves, "coupled", "terminated", configs=configs, target=None,
           title="training episodes ended on the rail", ylabel="terminated (%)")
    return save_figure(fig, out)


def fig_capacity(cap: pd.DataFrame, budget_steps: float, out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for i, obs in enumerate(("naive", "augmented")):
        sub = cap[cap["obs"] == obs]
        if sub.empty:
            continue
        ok = sub[sub["reached_median"]]
        fail = sub[~sub["reached_median"]]
        ax.scatter(ok["network_computations"], ok["median_steps_to_95"] / 1e6, color=f"C{i}",
                   label=f"{obs}: reached 95% (median)")
        ax.scatter(fail["network_computations"], [budget_steps / 1e6] * len(fail), color=f"C{i}",
                   marker="x", label=f"{obs}: not within budget")
        for _, r in sub.iterrows():
            y = r["median_steps_to_95"] if r["reached_median"] else budget_steps
            ax.annotate(r["actor"], (r["network_computations"], y / 1e6), fontsize=7,
                        xytext=(3, 3), textcoords="offset points")
    ax.axhline(budget_steps / 1e6, color="k", lw=0.8, ls=":")
    ax.set_xscale("log")
    ax.set(xlabel="network computations (eq. 3.5)", ylabel="env steps to 95% (M)",
           title="minimal capacity (cf. thesis table 3.3)")
    ax.legend(fontsize=7)
    return save_figure(fig, out)
