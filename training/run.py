"""One training run: builds the batched env and AdaptivePPO from a TrainConfig, writes
``runs/<name>/`` (config.json, model.zip, actor.pt, metrics.csv, TensorBoard, curve.png), shows
progress, stops at the target success, saves on Ctrl-C and resumes with ``resume=True``."""
from __future__ import annotations

import csv
import json
import os
import random
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure

from plants.batch_env import BatchedTask, make_task
from plants.system import TaskParams
from plants.systems import get_system
from plants.vec_env import BatchedVecEnv
from common.actor_file import ACTIVATIONS, save_actor
from training.actor import actor_from_sb3
from training.config import TrainConfig
from training.evaluate import EvalResult, evaluate_policy, mlp_policy
from training.ppo import AdaptivePPO

def metric_fields(success_metrics: Sequence[str]) -> list[str]:
    """metrics.csv's columns for a system with these success metrics (headline first)."""
    return (["iteration", "env_steps", "wall_s", "ep_return", "ep_length", "terminated"]
            + [f"train_{m}" for m in success_metrics] + [f"eval_{m}" for m in success_metrics]
            + ["eval_terminated", "eval_episodes", "learning_rate", "kl", "action_std"])


METRIC_FIELDS = metric_fields(get_system(TrainConfig.system).success_metrics)
"""the columns for the default system"""


class RunError(RuntimeError):
    """A run that cannot start or resume; the message says why and what to do."""


@dataclass
class RunResult:
    run_dir: Path
    env_steps: int
    wall_s: float
    reached_target: bool
    steps_to_target: int | None
    wall_to_target: float | None
    final_eval: EvalResult | None


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def _drop_rows_after(metrics_csv: Path, env_steps: int) -> None:
    """Forget the iterations trained after the last checkpoint (they are trained again)."""
    if not metrics_csv.is_file():
        return
    with open(metrics_csv, newline="") as f:
        reader = csv.DictReader(f)
        rows, fields = list(reader), reader.fieldnames or METRIC_FIELDS
    kept = [r for r in rows if int(r["env_steps"]) <= env_steps]
    if len(kept) == len(rows):
        return
    tmp = metrics_csv.with_name(metrics_csv.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(kept)
    os.replace(tmp, metrics_csv)


class Trainer:
    def __init__(self, cfg: TrainConfig):
        self.cfg = cfg.validate()
        self.run_dir = cfg.run_dir
        self.system = get_system(cfg.system)
        self.task_params = TaskParams(cfg.coupled_reward, cfg.sigma_switch)
        self.episode_steps = int(round(cfg.episode_seconds / self.system.control_dt()))
        self.wall_before = 0.0  # wall-clock of earlier sessions of a resumed run
        self.steps_to_target: int | None = None
        self.wall_to_target: float | None = None
        self.last_eval: EvalResult | None = None

    # -- set-up ------------------------------------------------------------------------------
    def _make_env(self) -> tuple[BatchedTask, BatchedVecEnv]:
        cfg = self.cfg
        task = make_task(self.system, cfg.n_envs, cfg.augmentation_group, self.episode_steps,
                           self.task_params, seed=cfg.seed, nthread=cfg.sim_threads)
        return task, BatchedVecEnv(task, cfg.reward_scale)

    def _new_model(self, env: BatchedVecEnv) -> AdaptivePPO:
        cfg = self.cfg
        rollout = cfg.n_envs * cfg.n_steps
        return AdaptivePPO(
            "MlpPolicy", env, learning_rate=cfg.learning_rate, n_steps=cfg.n_steps,
            batch_size=rollout // cfg.n_minibatches, n_epochs=cfg.n_epochs, gamma=cfg.gamma,
            gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range, ent_coef=cfg.ent_coef,
            vf_coef=cfg.vf_coef, max_grad_norm=cfg.max_grad_norm,
            desired_kl=cfg.desired_kl if cfg.schedule == "adaptive" else None,
            seed=cfg.seed, device="cpu", verbose=0,
            policy_kwargs=dict(net_arch=dict(pi=list(cfg.actor_hidden), vf=list(cfg.critic_hidden)),
                               activation_fn=ACTIVATIONS[cfg.activation],
                               log_std_init=float(np.log(cfg.init_std))))

    def _load_model(self, env: BatchedVecEnv) -> AdaptivePPO:
        path = self.run_dir / "model.zip"
        if not path.is_file():
            raise RunError(f"{self.run_dir}: no checkpoint model.zip to resume from")
        try:
            with zipfile.ZipFile(path) as z:
                bad = z.testzip()
            if bad is not None:
                raise zipfile.BadZipFile(f"member {bad} is damaged")
            model = AdaptivePPO.load(path, env=env, device="cpu")
        except (zipfile.BadZipFile, KeyError, ValueError, RuntimeError, EOFError, OSError) as exc:
            raise RunError(f"{path}: corrupt checkpoint ({type(exc).__name__}: "
                           f"{str(exc).splitlines()[0] if str(exc) else 'unreadable'}); "
                           f"delete the run folder or start a new --name") from None
        state = json.loads((self.run_dir / "checkpoint.json").read_text())
        self.wall_before = float(state["wall_s"])
        _drop_rows_after(self.run_dir / "metrics.csv", int(state["env_steps"]))
        self.steps_to_target = state.get("steps_to_target")
        self.wall_to_target = state.get("wall_to_target")
        return model

    def _prepare_dir(self) -> None:
        cfg = self.cfg
        config_path = self.run_dir / "config.json"
        if cfg.resume:
            if not config_path.is_file():
                raise RunError(f"{self.run_dir}: nothing to resume (no config.json)")
            saved = TrainConfig.from_json(config_path.read_text())
            for fld in ("system", "augmentation_group", "actor_hidden", "critic_hidden",
                        "activation", "n_envs", "n_steps"):
                if getattr(saved, fld) != getattr(cfg, fld):
                    raise RunError(f"--resume: {fld} is {getattr(cfg, fld)} but the run was "
                                   f"trained with {getattr(saved, fld)}")
        elif config_path.exists():
            raise RunError(f"{self.run_dir} already exists: pass --resume to continue it, "
                           f"or choose another --name")
        self.run_dir.mkdir(parents=True, exist_ok=True)
        _atomic_write(config_path, self.cfg.to_json())

    # -- saving ------------------------------------------------------------------------------
    def save_checkpoint(self, model: AdaptivePPO, wall_s: float) -> None:
        tmp = self.run_dir / "model.tmp.zip"
        model.save(tmp)
        os.replace(tmp, self.run_dir / "model.zip")
        save_actor(self.run_dir / "actor.pt", actor_from_sb3(model.policy), system=self.cfg.system,
                   augmentation_group=self.cfg.augmentation_group, activation=self.cfg.activation,
                   log_std=model.policy.log_std,
                   extra={"env_steps": int(model.num_timesteps), "episode_steps": self.episode_steps})
        _atomic_write(self.run_dir / "checkpoint.json", json.dumps({
            "env_steps": int(model.num_timesteps), "wall_s": wall_s,
            "steps_to_target": self.steps_to_target, "wall_to_target": self.wall_to_target,
        }, indent=2))

    def evaluate(self, model: AdaptivePPO, episodes: int | None = None) -> EvalResult:
        """Deterministic evaluation on fresh initial states (seeded apart from training)."""
        return evaluate_policy(mlp_policy(actor_from_sb3(model.policy)), self.system,
                               self.cfg.augmentation_group, episodes=episodes or self.cfg.eval_episodes,
                               seed=self.cfg.eval_seed, episode_steps=self.episode_steps,
                               task=self.task_params, nthread=self.cfg.sim_threads)

    # -- the loop ----------------------------------------------------------------------------
    def run(self) -> RunResult:
        cfg = self.cfg
        torch.set_num_threads(cfg.torch_threads)
        self._prepare_dir()
        _seed_everything(cfg.seed)
        task, env = self._make_env()
        model = self._load_model(env) if cfg.resume else self._new_model(env)
        if cfg.tensorboard:
            model.set_logger(configure(str(self.run_dir / "tb"), ["tensorboard"]))
        else:
            model.set_logger(configure(None, []))
        callback = _MetricsCallback(self, task, model)
        # a resumed run that had already reached its target does not train on
        callback.done = cfg.target_success is not None and self.steps_to_target is not None
        remaining = max(cfg.max_env_steps - int(model.num_timesteps), 0)
        interrupted = False
        try:
            if remaining and not callback.done:
                model.learn(remaining, callback=callback, reset_num_timesteps=not cfg.resume)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            callback.close()
            self.save_checkpoint(model, callback.wall_s())
            from training.plots import plot_learning_curve
            plot_learning_curve(self.run_dir / "metrics.csv", self.run_dir / "curve.png",
                                target=cfg.target_success)
        if interrupted:
            raise KeyboardInterrupt
        final = self.last_eval if callback.done and self.last_eval else self.evaluate(model)
        return RunResult(self.run_dir, int(model.num_timesteps), callback.wall_s(),
                         self.steps_to_target is not None, self.steps_to_target,
                         self.wall_to_target, final)


class _MetricsCallback(BaseCallback):
    """Per iteration: episode stats, a CSV row, TensorBoard scalars, progress; every
    ``eval_every`` iterations a deterministic evaluation that may stop training."""

    def __init__(self, trainer: Trainer, task: BatchedTask, model: AdaptivePPO):
        super().__init__()
        self.trainer, self.task = trainer, task
        self.cfg = trainer.cfg
        self.t0 = time.time()
        self.iteration = int(model.num_timesteps) // (self.cfg.n_envs * self.cfg.n_steps)
        self.done = False
        path = trainer.run_dir / "metrics.csv"
        new = not path.exists()
        self.csv_file = open(path, "a", newline="")
        self.headline = trainer.system.success_metrics[0]
        self.writer = csv.DictWriter(self.csv_file,
                                     fieldnames=metric_fields(trainer.system.success_metrics))
        if new:
            self.writer.writeheader()
        self.bar = None
        if self.cfg.progress:
            from tqdm import tqdm
            self.bar = tqdm(total=self.cfg.max_env_steps, initial=int(model.num_timesteps),
                            unit="step", unit_scale=True, dynamic_ncols=True, desc=trainer.cfg.run_name)

    def wall_s(self) -> float:
        return self.trainer.wall_before + time.time() - self.t0

    def _on_step(self) -> bool:
        return not self.done

    def _on_rollout_end(self) -> None:
        self.iteration += 1
        stats = self.task.pop_stats()
        rates = stats.rates()
        row = {
            "iteration": self.iteration, "env_steps": int(self.model.num_timesteps),
            "wall_s": round(self.wall_s(), 3),
            "ep_return": stats.return_sum / stats.episodes if stats.episodes else "",
            "ep_length": stats.length_sum / stats.episodes if stats.episodes else "",
            "terminated": stats.terminated / stats.episodes if stats.episodes else "",
            "learning_rate": self.model.current_lr, "kl": self.model.last_kl,
            "action_std": float(torch.exp(self.model.policy.log_std.detach()).mean()),
        }
        if stats.episodes:
            row.update({f"train_{k}": v for k, v in rates.items()})
        if self.iteration % self.cfg.eval_every == 0:
            res = self.trainer.evaluate(self.model, self.cfg.screen_episodes)
            target = self.cfg.target_success
            if target is not None and res.success >= target:
                res = self.trainer.evaluate(self.model)  # the full evaluation decides
            self.trainer.last_eval = res
            row.update({f"eval_{k}": v for k, v in res.rates.items()})
            row["eval_terminated"] = res.terminated / res.episodes
            row["eval_episodes"] = res.episodes
            self.logger.record(f"eval/{self.headline}", res.success)
            if target is not None and res.success >= target:
                if self.trainer.steps_to_target is None:
                    self.trainer.steps_to_target = int(self.model.num_timesteps)
                    self.trainer.wall_to_target = self.wall_s()
                self.done = True
        for k in ("ep_return", "terminated"):
            if row[k] != "":
                self.logger.record(f"rollout/{k}", row[k])
        if stats.episodes:
            self.logger.record(f"rollout/{self.headline}", rates[self.headline])
        self.writer.writerow(row)
        self.csv_file.flush()
        if self.bar is not None:
            self.bar.update(int(self.model.num_timesteps) - self.bar.n)
            ev = self.trainer.last_eval
            self.bar.set_postfix_str(
                f"it {self.iteration} train {rates.get(self.headline, 0) * 100:.0f}%"
                + (f" eval {ev.success * 100:.1f}%" if ev else ""))
        if self.iteration % self.cfg.checkpoint_every == 0:
            self.trainer.save_checkpoint(self.model, self.wall_s())

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        self.csv_file.close()
