"""Summaries of a SIL run: one row per tier, the targets of ``make bench``, and a PNG of one
episode's trajectories side by side."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.targets import PARITY_ATOL, SIL_MIN_X_REAL_TIME, SIL_SUCCESS_SPREAD
from sim.sil import loop


@dataclass
class TierSummary:
    name: str
    episodes: int
    steps: int
    success: dict[str, float]
    terminated: int
    steps_per_s: float
    x_real_time: float
    latency_us: dict[str, float]
    action_diff_to_torch: float
    c_bit_mismatches: int | None
    divergence: dict[str, float] | None
    frames: dict | None


def summarize(runs: dict[str, loop.TierRun], system, torch_policy, cpolicy) -> list[TierSummary]:
    scale = float(system.action_scale[0])
    out = []
    for name, run in runs.items():
        rate = loop.loop_rate(run, system.control_dt())
        out.append(TierSummary(
            name=name, episodes=len(run.episodes), steps=run.steps,
            success=loop.success_rates(run), terminated=sum(e.terminated for e in run.episodes),
            steps_per_s=rate["steps_per_s"], x_real_time=rate["x_real_time"],
            latency_us=loop.latency_us(run),
            action_diff_to_torch=loop.torch_action_diff(run, torch_policy, scale),
            c_bit_mismatches=(loop.c_mismatches(run, cpolicy)
                              if cpolicy is not None and name == "firmware" else None),
            divergence=loop.divergence(run, runs["torch"]) if "torch" in runs and name != "torch"
            else None,
            frames=run.extra.get("frames")))
    return out


def check_targets(rows: list[TierSummary], *, rates: bool = True) -> list[str]:
    """The issue's targets; returns the failures (empty when all hold)."""
    fails = []
    by = {r.name: r for r in rows}
    for r in rows:
        if r.name != "torch" and r.action_diff_to_torch > PARITY_ATOL:
            fails.append(f"{r.name}: action differs from torch by {r.action_diff_to_torch:.3g} "
                         f"> {PARITY_ATOL:g} on its own observations")
    if "firmware" in by and by["firmware"].c_bit_mismatches:
        fails.append(f"firmware: {by['firmware'].c_bit_mismatches} steps differ from the "
                     "in-process C fed the same decoded values")
    names = list(by)
    for metric in rows[0].success:
        values = [by[n].success[metric] for n in names]
        if max(values) - min(values) > SIL_SUCCESS_SPREAD + 1e-12:
            fails.append(f"{metric}: success rates {dict(zip(names, values))} spread more than "
                         f"{SIL_SUCCESS_SPREAD:.0%}")
    if rates:
        for name, need in SIL_MIN_X_REAL_TIME.items():
            if name in by and by[name].x_real_time < need:
                fails.append(f"{name}: {by[name].x_real_time:.1f}x real time < {need:g}x")
    return fails


def table(rows: list[TierSummary]) -> str:
    head = ("tier", "episodes", "stable", "vertical", "slow", "centered", "term.", "steps/s",
            "x real", "lat p50 us", "p99 us", "max|da| vs torch", "C bit diffs", "max|ds| vs torch")
    lines = [head]
    for r in rows:
        s = r.success
        lines.append((r.name, str(r.episodes), f"{s['pole_stable']:.1%}", f"{s['pole_vertical']:.1%}",
                      f"{s['pole_slow']:.1%}", f"{s['cart_centered']:.1%}", str(r.terminated),
                      f"{r.steps_per_s:,.0f}", f"{r.x_real_time:,.1f}",
                      f"{r.latency_us['p50']:.1f}", f"{r.latency_us['p99']:.1f}",
                      f"{r.action_diff_to_torch:.2e}",
                      "-" if r.c_bit_mismatches is None else str(r.c_bit_mismatches),
                      "-" if r.divergence is None else f"{r.divergence['max_state_diff']:.2e}"))
    widths = [max(len(row[i]) for row in lines) for i in range(len(head))]
    fmt = lambda row: "  ".join(c.rjust(w) if i else c.ljust(w)  # noqa: E731
                                for i, (c, w) in enumerate(zip(row, widths)))
    return "\n".join([fmt(lines[0]), "  ".join("-" * w for w in widths)] +
                     [fmt(r) for r in lines[1:]])


def plot_episode(runs: dict[str, loop.TierRun], system, episode: int, path) -> None:
    """Cart position, pole angle (wrapped) and force of one episode, one column per tier."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dt = system.control_dt()
    fig, axes = plt.subplots(3, len(runs), figsize=(4.2 * len(runs), 7), sharex=True,
                             sharey="row", squeeze=False)
    for col, (name, run) in enumerate(runs.items()):
        e = run.episodes[episode]
        t = np.arange(len(e.states)) * dt
        axes[0, col].plot(t, e.states[:, 0])
        axes[1, col].plot(t, (e.states[:, 1] + np.pi) % (2 * np.pi) - np.pi)
        axes[2, col].step(t[:-1], e.commands, where="post")
        axes[0, col].set_title(f"{name}{' (terminated)' if e.terminated else ''}")
        axes[2, col].set_xlabel("time [s]")
    for row, label in enumerate(("x [m]", "theta [rad]", "force [N]")):
        axes[row, 0].set_ylabel(label)
    fig.suptitle(f"SIL episode {episode}: the same initial state in each tier")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
