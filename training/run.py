"""One training run: builds the batched env and AdaptivePPO from a TrainConfig, writes
``runs/<name>/`` (config.json, model.zip, actor.pt, metrics.csv, TensorBoard, curve.png), shows
progress, stops at the target success, saves on Ctrl-C and resumes with ``resume=True``."""
from __future__ import annotations

import csv
import io
import json
import os
import random
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from common.actor_file import ActorFileError, activations, check_storages, check_zip, save_actor
from common.atomic import atomic_path, atomic_write
from common.obs_normalizer import EPSILON as OBS_NORM_EPSILON
from common.obs_normalizer import NormalizerError, ObsNormalizer
from common.cli import UserError
from common.outputs import remove_named
from plants.batch_env import BatchedTask, make_task
from plants.system import TaskParams
from plants.systems import get_system, system_module
from plants.task_digest import task_digest
from plants.vec_env import BatchedVecEnv
from training.actor import actor_from_sb3
from training.checkpoint import (CHECKPOINT_ATTR, METRIC_FIELDS, checkpoint_state, other_task,
                                 metric_fields, truncate_metrics)
from training.config import TrainConfig
from training import run_folder
from training.run_folder import RUN_FILES
from training.evaluate import EvalResult, evaluate_policy, mlp_policy
from training.ppo import AdaptivePPO, annealed_kl

__all__ = ["METRIC_FIELDS", "RunError", "RunResult", "Trainer"]

# what an evaluation is for, mixed into its seed so that no two evaluations share initial states
SCREEN, DECIDE, FINAL = 0, 1, 2


class RunError(UserError, RuntimeError):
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


def _seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


class Trainer:
    def __init__(self, cfg: TrainConfig):
        self.cfg = cfg.validate()
        self.run_dir = cfg.run_dir
        self.system = get_system(cfg.system, cfg.scale_reading)
        self.task_digest = task_digest(self.system)
        self.task_params = TaskParams(cfg.coupled_reward, cfg.sigma_switch)
        self.episode_steps = cfg.episode_steps(self.system)
        self.wall_before = 0.0  # wall-clock of earlier sessions of a resumed run
        self.steps_to_target: int | None = None
        self.wall_to_target: float | None = None
        self.last_eval: EvalResult | None = None
        self.normalizer: VecNormalize | None = None

    # -- set-up ------------------------------------------------------------------------------
    def _make_env(self) -> tuple[BatchedTask, VecEnv]:
        """The task and what the learner steps: the VecEnv, behind a running observation
        normaliser when the config asks for one (``self.normalizer``, else None)."""
        cfg = self.cfg
        task = make_task(self.system, cfg.n_envs, cfg.augmentation_group, self.episode_steps,
                           self.task_params, seed=cfg.seed, nthread=cfg.sim_threads)
        env: VecEnv = BatchedVecEnv(task, cfg.reward_scale)
        self.normalizer = None
        if cfg.obs_normalization:
            env = self.normalizer = VecNormalize(env, norm_obs=True, norm_reward=False,
                                                 clip_obs=cfg.obs_norm_clip,
                                                 epsilon=OBS_NORM_EPSILON)
        return task, env

    def obs_normalizer(self) -> ObsNormalizer | None:
        """The running statistics as they stand (frozen for the actor file and evaluations)."""
        if self.normalizer is None:
            return None
        return ObsNormalizer.from_running(self.normalizer.obs_rms, OBS_NORM_EPSILON,
                                          self.cfg.obs_norm_clip)

    def actor(self, model: AdaptivePPO):
        """The deterministic actor as deployed: the frozen normaliser (if any), then the MLP."""
        mlp = actor_from_sb3(model.policy)
        norm = self.obs_normalizer()
        return mlp if norm is None else torch.nn.Sequential(norm.module(), *mlp)

    def _new_model(self, env: VecEnv) -> AdaptivePPO:
        cfg = self.cfg
        rollout = cfg.n_envs * cfg.n_steps
        return AdaptivePPO(
            "MlpPolicy", env, learning_rate=cfg.learning_rate, n_steps=cfg.n_steps,
            batch_size=rollout // cfg.n_minibatches, n_epochs=cfg.n_epochs, gamma=cfg.gamma,
            gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range, ent_coef=cfg.ent_coef,
            vf_coef=cfg.vf_coef, max_grad_norm=cfg.max_grad_norm,
            desired_kl=cfg.desired_kl if cfg.schedule == "adaptive" else None,
            lr_max=cfg.learning_rate_max,
            seed=cfg.seed, device="cpu", verbose=0,
            policy_kwargs=dict(net_arch=dict(pi=list(cfg.actor_hidden), vf=list(cfg.critic_hidden)),
                               activation_fn=activations()[cfg.activation],
                               log_std_init=float(np.log(cfg.init_std))))

    def _load_model(self, env: VecEnv) -> AdaptivePPO:
        path = self.run_dir / "model.zip"
        try:
            check_zip(path, "checkpoint")
            with zipfile.ZipFile(path) as z:
                data = json.loads(z.read("data"))
                pth = z.read("policy.pth")
            if not isinstance(data, dict):
                raise ValueError("data is not a mapping")
            # the weights as torch will read them are the CRC-checked members (issue 20)
            check_zip(io.BytesIO(pth), "policy.pth", f"{path}:policy.pth")
            state = torch.load(io.BytesIO(pth), map_location="cpu", weights_only=True)
            check_storages(io.BytesIO(pth), [t for t in state.values()
                                             if isinstance(t, torch.Tensor)], f"{path}:policy.pth")
            model = AdaptivePPO.load(path, env=env, device="cpu",
                                     custom_objects=self._unpickled_objects(data, env))
        except RunError:
            raise
        except ActorFileError as exc:  # it names the file: keep what follows the name
            raise RunError(f"{path}: corrupt checkpoint ({str(exc).replace(f'{path}:', '', 1).strip()}"
                           f"); delete the run folder or start a new --name") from None
        except Exception as exc:  # SB3 and torch raise many types for a damaged file
            raise RunError(f"{path}: corrupt checkpoint ({type(exc).__name__}: "
                           f"{str(exc).splitlines()[0] if str(exc) else 'unreadable'}); "
                           f"delete the run folder or start a new --name") from None
        state = checkpoint_state(self.run_dir)
        if state is None or state["env_steps"] != int(model.num_timesteps):
            raise RunError(f"{path}: corrupt checkpoint (no step count); delete the run folder "
                           f"or start a new --name")
        self._restore_normalizer(state, path)
        self.wall_before = state["wall_s"]
        self.steps_to_target = state["steps_to_target"]
        self.wall_to_target = state["wall_to_target"]
        truncate_metrics(self.run_dir / "metrics.csv", state["env_steps"],
                         metric_fields(self.system.success_metrics, self.system.error_metrics,
                                       self.system.summary_metrics))
        return model

    def _restore_normalizer(self, state: dict, path: Path) -> None:
        """The statistics saved with the checkpoint (inside model.zip, so they cannot disagree
        with the weights), or a refusal when the run should have them and does not."""
        if self.normalizer is None:
            return
        saved = state.get("obs_normalizer")
        if saved is None:
            raise RunError(f"{path}: the run normalises observations but its checkpoint holds no "
                           f"statistics; delete the run folder or start a new --name")
        try:
            norm = ObsNormalizer.from_dict(saved, self.normalizer.observation_space.shape[0],
                                           str(path))
        except NormalizerError as exc:
            raise RunError(f"{exc}; delete the run folder or start a new --name") from None
        norm.restore(self.normalizer.obs_rms)

    def _unpickled_objects(self, data: dict, env: VecEnv) -> dict:
        """SB3 keeps some attributes (spaces, schedules, the policy class) cloudpickled in
        model.zip and would unpickle them on load, running whatever code the file holds. They
        all follow from the config, so a fresh model supplies them and nothing is unpickled."""
        keys = [k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v]
        fresh = self._new_model(env)
        foreign = [k for k in keys if not hasattr(fresh, k)]
        if foreign:
            raise RunError(f"{self.run_dir / 'model.zip'}: holds pickled objects {foreign} this "
                           f"trainer does not write; refusing to unpickle them")
        return {k: getattr(fresh, k) for k in keys}

    def _prepare_dir(self) -> bool:
        """Check the folder against the config before anything is written; True: resume its
        checkpoint. A run killed before its first checkpoint holds nothing worth keeping: with
        or without --resume it starts afresh (``_start_afresh``)."""
        cfg = self.cfg
        config_path = self.run_dir / "config.json"
        has_checkpoint = (self.run_dir / "model.zip").exists()
        if cfg.resume:
            if not config_path.is_file():
                raise RunError(f"{self.run_dir}: nothing to resume (no config.json); start it "
                               f"without --resume")
            saved = TrainConfig.load(config_path)
            for fld in ("system", "augmentation_group", "scale_reading", "actor_hidden", "critic_hidden",
                        "activation", "n_envs", "n_steps", "obs_normalization", "obs_norm_clip"):
                if getattr(saved, fld) != getattr(cfg, fld):
                    raise RunError(f"--resume: {fld} is {getattr(cfg, fld)} but the run was "
                                   f"trained with {getattr(saved, fld)}")
            self._check_task()
        elif has_checkpoint:
            raise RunError(f"{self.run_dir} already exists: pass --resume to continue it, "
                           f"or choose another --name")
        return has_checkpoint

    def _check_task(self) -> None:
        """Refuse to resume a checkpoint of another task: the system's constants or MJCF have
        changed since (plants.task_digest). A checkpoint from before the digest was kept
        carries none and is taken as it is."""
        other = other_task(self.run_dir, self.cfg.system)
        if other is not None:
            raise RunError(f"--resume: {self.run_dir} was trained on another {self.cfg.system} task "
                           f"(task digest {other[0]}, now {other[1]}: a constant of "
                           f"{system_module(self.cfg.system)} or its MJCF changed since); train "
                           f"it under another --name")

    def _start_afresh(self) -> None:
        """Remove what a run without a checkpoint left (metrics of unsaved iterations)."""
        if not (self.run_dir / "config.json").is_file():
            return  # not a run folder: touch nothing in it
        remove_named(self.run_dir, RUN_FILES)

    # -- saving ------------------------------------------------------------------------------
    def save_checkpoint(self, model: AdaptivePPO, wall_s: float) -> None:
        """model.zip first (it is the checkpoint, with the bookkeeping inside), then the actor
        and checkpoint.json; each file atomically, so a kill at any moment leaves a usable run."""
        state = {"wall_s": wall_s, "steps_to_target": self.steps_to_target,
                 "wall_to_target": self.wall_to_target, "task_digest": self.task_digest}
        norm = self.obs_normalizer()
        if norm is not None:
            state["obs_normalizer"] = norm.as_json()
        setattr(model, CHECKPOINT_ATTR, state)
        with atomic_path(self.run_dir / "model.zip") as tmp:
            model.save(tmp)
        save_actor(self.run_dir / "actor.pt", actor_from_sb3(model.policy), system=self.cfg.system,
                   augmentation_group=self.cfg.augmentation_group,
                   scale_reading=self.cfg.scale_reading, activation=self.cfg.activation,
                   log_std=model.policy.log_std,
                   extra={"env_steps": int(model.num_timesteps), "episode_steps": self.episode_steps,
                          "task_digest": self.task_digest},
                   obs_normalizer=norm)
        readable = {k: v for k, v in state.items() if k != "obs_normalizer"}
        atomic_write(self.run_dir / "checkpoint.json",
                     json.dumps({"env_steps": int(model.num_timesteps), **readable}, indent=2))

    def eval_seed(self, iteration: int, purpose: int) -> int:
        """A different seed for every evaluation (from ``eval_seed``, the run's seed, the
        iteration and the purpose), so each one sees initial states no other has seen and a
        pass at 95% is a pass on fresh episodes, not on a replayed set the policy was tuned on."""
        seq = np.random.SeedSequence([self.cfg.eval_seed, self.cfg.seed, iteration, purpose])
        return int(seq.generate_state(1)[0])

    def evaluate(self, model: AdaptivePPO, seed: int, episodes: int | None = None) -> EvalResult:
        """Deterministic evaluation on the initial states of ``seed``."""
        return evaluate_policy(mlp_policy(self.actor(model), self.system.action_bound), self.system,
                               self.cfg.augmentation_group, episodes=episodes or self.cfg.eval_episodes,
                               seed=seed, episode_steps=self.episode_steps,
                               task=self.task_params, nthread=self.cfg.sim_threads)

    # -- the loop ----------------------------------------------------------------------------
    def run(self) -> RunResult:
        """Train in the run folder, holding its lock (``training.run_folder``) throughout."""
        created = not self.run_dir.exists()
        fd = run_folder.lock(self.run_dir)
        try:
            try:
                resume = self._prepare_dir()
            except BaseException:
                if created:  # a refusal leaves no folder behind
                    run_folder.remove_lock(self.run_dir)
                raise
            return self._run(resume)
        finally:
            os.close(fd)

    def _run(self, resume: bool) -> RunResult:
        cfg = self.cfg
        torch.set_num_threads(cfg.torch_threads)
        _seed_everything(cfg.seed)
        task, env = self._make_env()
        model = self._load_model(env) if resume else self._new_model(env)
        if not resume:
            self._start_afresh()
        self.run_dir.mkdir(parents=True, exist_ok=True)
        atomic_write(self.run_dir / "config.json", cfg.to_json())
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
                model.learn(remaining, callback=callback, reset_num_timesteps=not resume)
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
        final = (self.last_eval if callback.done and self.last_eval
                 else self.evaluate(model, self.eval_seed(callback.iteration, FINAL)))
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
        fields = metric_fields(trainer.system.success_metrics, trainer.system.error_metrics,
                               trainer.system.summary_metrics)
        if not new:  # a resumed run appends in its file's own column order
            with open(path, newline="") as f:
                fields = next(csv.reader(f), None) or fields
        self.csv_file = open(path, "a", newline="")
        self.headline = trainer.system.success_metrics[0]
        self.writer = csv.DictWriter(self.csv_file, fieldnames=fields, extrasaction="ignore")
        if new:
            self.writer.writeheader()
        self.bar = None
        if self.cfg.progress:
            self.bar = _progress_bar(self.cfg, int(model.num_timesteps))

    def wall_s(self) -> float:
        return self.trainer.wall_before + time.time() - self.t0

    def _on_step(self) -> bool:
        return not self.done

    def _on_rollout_end(self) -> None:
        self.iteration += 1
        cfg = self.cfg
        if self.model.desired_kl is not None:  # the target of the update that follows
            self.model.desired_kl = annealed_kl(cfg.desired_kl, cfg.desired_kl_final, cfg.kl_anneal_start,
                                                int(self.model.num_timesteps) / cfg.max_env_steps)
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
            seed = self.trainer.eval_seed(self.iteration, SCREEN)
            res = self.trainer.evaluate(self.model, seed, self.cfg.screen_episodes)
            target = self.cfg.target_success
            if target is not None and res.success >= target:  # the full evaluation decides
                seed = self.trainer.eval_seed(self.iteration, DECIDE)
                res = self.trainer.evaluate(self.model, seed)
            self.trainer.last_eval = res
            row.update({f"eval_{k}": v for k, v in res.rates.items()})
            row.update({f"eval_{k}": v for k, v in res.errors.items()})
            row.update({f"eval_{k}": v for k, v in res.summary.items()})
            for k, v in res.errors.items():
                self.logger.record(f"eval/{k}", v)
            row["eval_terminated"] = res.terminated / res.episodes
            row["eval_episodes"] = res.episodes
            row["eval_seed"] = seed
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
            _show_progress(self.bar, self.cfg, self.iteration, int(self.model.num_timesteps),
                           rates.get(self.headline, 0), self.trainer.last_eval)
        if self.iteration % self.cfg.checkpoint_every == 0:
            self.trainer.save_checkpoint(self.model, self.wall_s())

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        self.csv_file.close()


def _progress_bar(cfg: TrainConfig, steps: int):
    """Toward the step budget, with tqdm's rate and ETA; the latest evaluation's success toward
    the target (which ends the run first when it is reached) goes beside it."""
    from tqdm import tqdm

    return tqdm(total=cfg.max_env_steps, initial=min(steps, cfg.max_env_steps), unit="step",
                unit_scale=True, dynamic_ncols=True, desc=cfg.run_name)


def _show_progress(bar, cfg: TrainConfig, iteration: int, steps: int, train_success: float,
                   ev: EvalResult | None) -> None:
    """The bar at ``steps``. An iteration is a whole rollout (n_envs x n_steps), so the last one
    may end past the budget: the bar then grows to it and says by how much."""
    if steps > bar.total:
        bar.total = steps
    bar.update(steps - bar.n)
    parts = [f"it {iteration}", f"train {train_success * 100:.0f}%"]
    if ev is not None:  # it may fall as well as rise
        target = f" of {cfg.target_success * 100:g}% target" if cfg.target_success else ""
        parts.append(f"eval {ev.success * 100:.1f}%{target}")
    if steps > cfg.max_env_steps:
        parts.append(f"{steps - cfg.max_env_steps:,} steps past the budget (whole iterations)")
    bar.set_postfix_str(" ".join(parts))
