"""python -m training [--preset train-min] [--field value ...]: train one run (see --help)."""
from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import tyro

from training.config import ConfigError, TrainConfig
from training.presets import PRESETS


def _saved_config(argv: list[str]) -> TrainConfig | None:
    """With --resume and --name, the config.json of that run (if it exists)."""
    if "--resume" not in argv or "--name" not in argv:
        return None
    i = argv.index("--name")
    runs_dir = argv[argv.index("--runs-dir") + 1] if "--runs-dir" in argv else "runs"
    path = Path(runs_dir) / argv[i + 1] / "config.json" if i + 1 < len(argv) else None
    return TrainConfig.from_json(path.read_text()) if path and path.is_file() else None


def parse(argv: list[str]) -> TrainConfig:
    """Presets are applied first, explicit command-line values win over them."""
    preset = None
    if "--preset" in argv:
        i = argv.index("--preset")
        if i + 1 >= len(argv) or argv[i + 1] not in PRESETS:
            raise ConfigError(f"--preset: choose one of {sorted(PRESETS)}")
        preset = argv[i + 1]
    default = TrainConfig(**PRESETS[preset], preset=preset) if preset else TrainConfig()
    saved = _saved_config(argv)
    if saved is not None:  # --resume: the run's own config, then whatever the command line says
        default = dataclasses.replace(saved, resume=True)
    return tyro.cli(TrainConfig, args=argv, default=default,
                    description="Train a policy with PPO on a batched MuJoCo task.")


def main(argv: list[str] | None = None) -> int:
    from training.run import RunError, Trainer

    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        cfg = parse(argv).validate()
        if cfg.name is None:  # a fresh folder per invocation; --name X --resume continues one
            cfg.name = f"{cfg.preset or 'run'}-{time.strftime('%Y%m%d-%H%M%S')}-s{cfg.seed}"
        trainer = Trainer(cfg)
        print(f"run folder: {cfg.run_dir}  ({cfg.n_envs} envs x {cfg.n_steps} steps per iteration,"
              f" actor {list(cfg.actor_hidden)}, augmentations {cfg.augmentation_group!r})", flush=True)
        result = trainer.run()
    except (ConfigError, RunError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\ninterrupted: checkpoint saved in {cfg.run_dir}; continue with "
              f"`python -m training --name {cfg.run_name} --resume`",
              file=sys.stderr)
        return 130
    if result.reached_target:
        print(f"reached {cfg.target_success * 100:.0f}% {trainer.system.success_metrics[0]} success (deterministic, "
              f"{cfg.eval_episodes} fresh episodes) after {result.steps_to_target:,} env steps "
              f"and {result.wall_to_target:.1f} s wall-clock")
    else:
        print(f"did not reach the target within {result.env_steps:,} env steps "
              f"({result.wall_s:.1f} s)")
    if result.final_eval is not None:
        print(result.final_eval.table())
    print(f"artefacts: {result.run_dir}/ (model.zip, actor.pt, config.json, metrics.csv, curve.png, tb/)")
    return 0 if result.reached_target or cfg.target_success is None else 1


if __name__ == "__main__":
    sys.exit(main())
