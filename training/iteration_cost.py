"""Where one training iteration's time goes: CPU-seconds and wall-clock of the rollout, the PPO
update and a screening evaluation, averaged over a few iterations of a config.

    python -m training.iteration_cost --preset train-min [--critic-hidden 64 64 ...] [--iterations 6]

Takes the flags of ``python -m training``; nothing is written. CPU-seconds are this process's
(all its threads), so they compare across configs on a shared machine better than wall-clock,
though contention inflates them too: compare configs measured in the same minute.
"""
from __future__ import annotations

import sys
import time

PROG = "python -m training.iteration_cost"


class _Clock:
    """Accumulates CPU and wall seconds of the calls it wraps."""

    def __init__(self):
        self.cpu = self.wall = 0.0

    def wrap(self, fn):
        def timed(*args, **kwargs):
            c, w = time.process_time(), time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.cpu += time.process_time() - c
                self.wall += time.perf_counter() - w
        return timed


def _main(argv: list[str]) -> int:
    from training.__main__ import parse
    from training.config import ConfigError

    iterations = 6
    if "--iterations" in argv:
        i = argv.index("--iterations")
        try:
            iterations = int(argv[i + 1])
        except (IndexError, ValueError):
            raise ConfigError("--iterations: needs a whole number") from None
        if iterations < 1:
            raise ConfigError("--iterations: must be >= 1")
        argv = argv[:i] + argv[i + 2:]
    cfg = parse(argv).validate()
    import torch  # after the parse: --help and a bad flag answer without torch
    from stable_baselines3.common.logger import configure

    from training.run import Trainer, _seed_everything

    torch.set_num_threads(cfg.torch_threads)
    trainer = Trainer(cfg)
    _seed_everything(cfg.seed)
    _, env = trainer._make_env()
    model = trainer._new_model(env)
    model.set_logger(configure(None, []))
    rollout = cfg.n_envs * cfg.n_steps
    model.learn(2 * rollout)  # warm-up: first-call allocations are not an iteration's cost
    update, collect = _Clock(), _Clock()
    model.train, model.collect_rollouts = update.wrap(model.train), collect.wrap(model.collect_rollouts)
    model.learn(iterations * rollout, reset_num_timesteps=False)
    screen = _Clock()
    screen.wrap(trainer.evaluate)(model, trainer.eval_seed(0, 0), cfg.screen_episodes)
    per_it = screen.cpu / cfg.eval_every
    print(f"{cfg.n_envs} envs x {cfg.n_steps} steps, {cfg.n_epochs} epochs x {cfg.n_minibatches} "
          f"minibatches, actor {list(cfg.actor_hidden)}, critic {list(cfg.critic_hidden)}, "
          f"torch threads {cfg.torch_threads}; mean of {iterations} iterations:")
    print(f"  rollout     CPU {collect.cpu / iterations:.3f} s  wall {collect.wall / iterations:.3f} s")
    print(f"  PPO update  CPU {update.cpu / iterations:.3f} s  wall {update.wall / iterations:.3f} s")
    print(f"  screen of {cfg.screen_episodes} episodes  CPU {screen.cpu:.3f} s  wall {screen.wall:.3f} s"
          f"  (every {cfg.eval_every} iterations: {per_it:.3f} CPU-s per iteration)")
    total = (collect.cpu + update.cpu) / iterations + per_it
    print(f"  per iteration CPU {total:.3f} s")
    return 0


def main(argv: list[str] | None = None) -> int:
    from common import cli

    return cli.run(PROG, _main, argv)


if __name__ == "__main__":
    sys.exit(main())
