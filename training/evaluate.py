"""Deterministic evaluation: fresh random initial states, the actor's mean action, success
judged at time-out (terminated episodes fail), as SPEC.md's Table 2.3.

    python -m training.evaluate runs/<name> [--episodes 1000] [--seed 12345]

The trainer draws every evaluation's seed from its ``eval_seed`` (12345 by default) and the
iteration, never 12345 itself, so this command's default states are fresh for any run.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

from common import cli
from common.memory import check_request
from common.run_name import run_dir_arg
from plants.results import EvalResult

if TYPE_CHECKING:  # torch, MuJoCo and sympy load where used: --help answers without them
    import torch

    from plants.system import System, TaskParams

# observation batch (n, n_obs) float32 -> action batch (n, n_act) in [-1, 1]
PolicyFn = Callable[[np.ndarray], np.ndarray]


def evaluate_policy(policy: PolicyFn, system: System, augmentation_group: str, *,
                    episodes: int = 1000, seed: int = 12345, episode_steps: int | None = None,
                    task: TaskParams | None = None, noise: bool = True,
                    nthread: int = 0, per_episode: dict | None = None) -> EvalResult:
    """Run ``episodes`` episodes at once, one each per simulation, for a full episode length.
    ``per_episode``: a dict filled with one array per episode: ``terminated``, each success
    flag, each error metric and the task's ``final_episodes`` (the quadruped's command and apex)."""
    from plants.batch_env import make_task
    from plants.system import TaskParams

    task = TaskParams() if task is None else task
    sim = make_task(system, episodes, augmentation_group, episode_steps, task, seed=seed,
                      nthread=nthread, noise=noise)
    sim.reset()
    failed = np.zeros(episodes, dtype=bool)
    returns = np.zeros(episodes)
    state = sim.state()
    for _ in range(sim.episode_steps):
        action = policy(sim.observe())
        reward, terminated, _, state = sim.step(action)
        returns += np.where(failed, 0.0, reward)
        failed |= terminated
    final = sim.final_success(np.nan_to_num(state), np.arange(episodes))
    ok = {k: v & ~failed for k, v in final.items()}
    per_errors = sim.final_errors(np.arange(episodes))
    errors = {k: float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")
              for k, v in per_errors.items()}
    if per_episode is not None:
        per_episode.update(terminated=failed.copy(), **ok, **per_errors,
                           **sim.final_episodes(np.arange(episodes)))
    return EvalResult(episodes, int(failed.sum()), {k: float(v.mean()) for k, v in ok.items()},
                      float(returns.mean()), errors, sim.final_summary(np.arange(episodes)))


def mlp_policy(mlp: torch.nn.Module, bound: float = 1.0) -> PolicyFn:
    """Deterministic policy of an actor MLP (led by its observation normaliser, if any): its
    mean, clipped to [-bound, bound] (the system's ``action_bound``)."""
    import torch

    @torch.no_grad()
    def act(obs: np.ndarray) -> np.ndarray:
        return np.clip(mlp(torch.as_tensor(obs)).numpy(), -bound, bound)

    return act


@dataclass(frozen=True)
class RunPolicy:
    """A trained run's deterministic policy and the task it was trained on."""

    system: System
    group: str
    mlp: torch.nn.Module
    """the actor, led by its frozen observation normaliser when it has one"""
    episode_steps: int
    task: TaskParams


def load_run_policy(run_dir: Path) -> RunPolicy:
    """``runs/<name>/``: config.json and actor.pt, checked against each other (a ConfigError
    or ActorFileError names what is wrong)."""
    from common.actor_file import load_actor
    from plants.system import TaskParams
    from plants.systems import get_system
    from training.config import ConfigError, TrainConfig

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ConfigError(f"{run_dir}: no such run directory")
    cfg = TrainConfig.load(run_dir / "config.json")
    mlp, meta = load_actor(run_dir / "actor.pt")
    for key in ("system", "augmentation_group", "scale_reading"):
        if meta[key] != getattr(cfg, key):
            raise ConfigError(f"{run_dir}: config.json says {key}={getattr(cfg, key)!r} but "
                              f"actor.pt says {meta[key]!r}")
    system = get_system(meta["system"], meta["scale_reading"])
    return RunPolicy(system, meta["augmentation_group"], mlp, cfg.episode_steps(system),
                     TaskParams(cfg.coupled_reward, cfg.sigma_switch))


def _main(argv: list[str]) -> int:
    from training.config import MAX_BATCH

    p = cli.ArgumentParser(prog="python -m training.evaluate", name="training.evaluate",
                           description=__doc__.split("\n")[0])
    p.add_argument("run", type=run_dir_arg, nargs="?", help="run directory (holds actor.pt)")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seed", type=int, default=12345)
    p.add_argument(cli.DEBUG_FLAG, action="store_true", help=cli.DEBUG_HELP)
    args = p.parse_args(argv)
    if args.run is None:
        p.error("no run given and no runs/train-min-* found: train one with `make train-min`")
    if not 1 <= args.episodes <= MAX_BATCH:
        p.error(f"--episodes must be from 1 to {MAX_BATCH} (one simulation each, all at once)")
    from plants.batch_env import ENV_BYTES

    check_request(f"--episodes {args.episodes}", args.episodes * ENV_BYTES)
    run = load_run_policy(args.run)
    res = evaluate_policy(mlp_policy(run.mlp, run.system.action_bound), run.system, run.group,
                          episodes=args.episodes, seed=args.seed, episode_steps=run.episode_steps,
                          task=run.task)
    print(f"deterministic evaluation of {args.run} on {res.episodes} fresh episodes (seed {args.seed})")
    print(res.table())
    return 0


def main(argv: list[str] | None = None) -> int:
    return cli.run("training.evaluate", _main, argv)


if __name__ == "__main__":
    sys.exit(main())
