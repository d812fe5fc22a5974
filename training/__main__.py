"""python -m training [--preset train-min] [--field value ...]: train one run (see --help)."""
from __future__ import annotations

import contextlib
import dataclasses
import io
import sys
import time
from pathlib import Path

from common import cli

PROG = "python -m training"
DESCRIPTION = ("Train a policy with PPO on a batched MuJoCo task. --preset NAME applies a recipe "
               "of training/presets.py first, the other flags override it; --name RUN --resume "
               f"continues a run with its saved config. {cli.DEBUG_FLAG}: {cli.DEBUG_HELP}.")


def parse(argv: list[str]):
    """tyro parses the command line twice: the first pass reads --preset, --resume, --name and
    --runs-dir (and checks every flag); the second starts from the preset's config, or with
    --resume from the run's saved config.json, so that explicit values win over both."""
    import tyro

    from training.config import TrainConfig
    from training.presets import PRESETS

    def cli_parse(default: TrainConfig) -> TrainConfig:
        """tyro's parse; its error box (on stderr) becomes the boundary's one line."""
        box = io.StringIO()
        try:
            with contextlib.redirect_stderr(box):
                return tyro.cli(TrainConfig, args=argv, default=default, prog=PROG,
                                description=DESCRIPTION)
        except SystemExit as exc:
            if exc.code in (0, None):  # --help
                raise
            raise cli.UserError(f"{cli.fold_box(box.getvalue())} {cli.SEE_HELP}") from None

    first = cli_parse(TrainConfig())
    if first.resume and first.name is not None:
        path = Path(first.runs_dir) / first.name / "config.json"
        if path.is_file():  # else Trainer says there is nothing to resume
            return cli_parse(dataclasses.replace(TrainConfig.load(path), resume=True))
    if first.preset is not None:
        return cli_parse(TrainConfig(**PRESETS[first.preset], preset=first.preset))
    return first


def _main(argv: list[str]) -> int:
    cfg = parse(argv).validate()
    if cfg.name is None:  # a fresh folder per invocation; --name X --resume continues one
        cfg.name = f"{cfg.preset or 'run'}-{time.strftime('%Y%m%d-%H%M%S')}-s{cfg.seed}"
    # the first line before torch and MuJoCo load (seconds): the user sees at once where it goes
    print(f"run folder: {cfg.run_dir}  ({cfg.n_envs} envs x {cfg.n_steps} steps per iteration,"
          f" actor {list(cfg.actor_hidden)}, augmentations {cfg.augmentation_group!r})", flush=True)
    from training.run import Trainer

    trainer = Trainer(cfg)
    for note in cfg.budget_notes(trainer.system):
        print(f"note: {note}", flush=True)
    try:
        result = trainer.run()
    except KeyboardInterrupt:
        print(f"\ninterrupted: checkpoint saved in {cfg.run_dir}; continue with "
              f"`{PROG} --runs-dir {cfg.runs_dir} --name {cfg.run_name} --resume`",
              file=sys.stderr)
        return 130
    if result.reached_target:
        print(f"reached {cfg.target_success * 100:.0f}% {trainer.system.success_metrics[0]} success (deterministic, "
              f"{cfg.eval_episodes} fresh episodes) after {result.steps_to_target:,} env steps "
              f"and {result.wall_to_target:.1f} s wall-clock")
    else:
        print(f"did not reach the target within {result.env_steps:,} env steps "
              f"({result.wall_s:.1f} s)")
    if result.env_steps > cfg.max_env_steps:  # SB3 trains whole rollouts: never silently
        print(f"note: the last iteration ended {result.env_steps - cfg.max_env_steps:,} env steps "
              f"past --max-env-steps {cfg.max_env_steps:,} (an iteration is {cfg.n_envs} envs x "
              f"{cfg.n_steps} steps)")
    if result.final_eval is not None:
        print(result.final_eval.table())
    print(f"artefacts: {result.run_dir}/ (model.zip, actor.pt, config.json, metrics.csv, curve.png, tb/)")
    return 0 if result.reached_target or cfg.target_success is None else 1


def main(argv: list[str] | None = None) -> int:
    return cli.run("training", _main, argv)


if __name__ == "__main__":
    sys.exit(main())
