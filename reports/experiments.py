"""The cartpole experiments of the thesis (SPEC.md), as configs x seeds, and the budgets that size them.

Every trial is ``PRESETS["thesis-cartpole"]`` (plain PPO, frozen apart from train-min's tuning) with
the experiment's changes (observation set, actor size, reward) and the budget's changes (env-step
budget, and for ``quick`` a toy rollout), so the experiments differ from the flagship recipe only
where the thesis's experiment differs.

Choices the thesis leaves open are made here, listed in ``CHOICES`` and printed in the report.
"""
from __future__ import annotations

import importlib
import math
from dataclasses import dataclass, field

from training.config import TrainConfig
from training.presets import PRESETS

PRESET = "thesis-cartpole"
THESIS_ITERATION_STEPS = 16_384 * 12
"""environment steps in one thesis iteration (16,384 agents x 12 steps)"""
FULL_ACTOR = (128, 128, 128)
GROUPS = ("both", "dynamics", "controls", "none")
NAIVE_SIZES = [(128,) * 3, (32,) * 3, (16,) * 3, (8,) * 3, (64,) * 2, (32,) * 2, (16,) * 2]
AUG_SIZES = [(128,) * 3, (32,) * 2, (32,), (16,), (8,), (12,), (14,)]
SCALE_READINGS = ("spec", "swapped")
"""the two readings of Table 3.1's theta_dot^2 / theta_dot^3 scales (plants/systems/cartpole.py)"""
SCALE_GROUPS = ("both", "dynamics", "controls")
"""the knockout groups the reading changes (dynamics holds theta_dot^2, controls theta_dot^3)"""
CHOICES = [
    "the \"full-sized\" actor of the learning-speed, knockout and coupled-reward experiments is "
    "3x128, the largest size of Table 3.3 (the thesis does not state it; its naive 3x128 row, 1142 "
    "iterations, is the closest to its naive learning-speed figure, ~1350)",
    "the coupled-reward experiments use naive observations, as the thesis's figure 4-2 compares "
    "against the naively trained cart-pole, and every run trains to the end of its budget",
    "the knockouts' \"both\" and \"none\" rows are the learning-speed runs, with all of their "
    "seeds when the learning-speed experiment is in the sweep",
    "learning-speed and knockout runs stop at 99% (so the thesis's 99% spread is measurable), "
    "capacity runs at 95% (the thesis's Table 3.3 criterion)",
    "success is the *deterministic* policy's pole-stable rate on fresh episodes, measured every "
    "`eval_every` iterations (the thesis's figures plot training success); env steps to 95% are "
    "those of the first evaluation at or above 95%",
    "the architecture control compares both arms at 3x32, the fastest naive size of the capacity "
    "grid (2.95M env steps against 8.85M for naive 2x64 in the committed sweep), stopping at 95%; "
    "the thesis's comparable pair is its 3x128 row (120 vs 1142 iterations, ratio 0.11)",
    "the scale-reading ablation trains each knockout group with the swapped reading, beside the "
    "knockout runs (spec reading) of the same group and seeds, and train-min's 1x14 actor (both "
    "groups, stop at 95%) with each reading",
    "physically intuitive sigma_switch values: (0.2 rad)^2 (the +-4 N catch region), (0.2 pi)^2 "
    "(the success threshold on the pole angle) and pi (the width of r_theta)",
]
SIGMA_INTUITIVE = {
    "0.04 (catch region, (0.2 rad)^2)": 0.04,
    "0.395 (success threshold, (0.2 pi)^2)": (0.2 * math.pi) ** 2,
    "pi (width of r_theta)": math.pi,
}
SIGMA_BEST = {"4 pi (thesis's best)": 4 * math.pi}
SIGMA_WIDE = {"2 pi": 2 * math.pi, "8 pi": 8 * math.pi}


def arch(hidden: tuple[int, ...]) -> str:
    """(32, 32) -> '2x32'; mixed widths -> '32-16'."""
    if len(set(hidden)) == 1:
        return f"{len(hidden)}x{hidden[0]}"
    return "-".join(map(str, hidden))


def base_config(preset: str = PRESET) -> TrainConfig:
    """The preset as the trainer would apply it (values read now, not copied)."""
    return TrainConfig(**PRESETS[preset], preset=preset)


@dataclass(frozen=True)
class Budget:
    """How big a sweep is. ``max_env_steps`` None: 5000 of our iterations (the thesis's Table 3.3
    budget counted in iterations, with our rollout of n_envs x n_steps)."""

    name: str
    description: str
    seeds: dict[str, int]
    """seeds per experiment key"""
    max_env_steps: int | None
    sigmas: dict[str, float]
    naive_sizes: list[tuple[int, ...]]
    aug_sizes: list[tuple[int, ...]]
    knockout_groups: tuple[str, ...] = GROUPS
    full_actor: tuple[int, ...] = FULL_ACTOR
    control_actor: tuple[int, ...] = (32, 32, 32)
    """both arms of the architecture control (the fastest naive size of the capacity grid)"""
    scale_actor: tuple[int, ...] | None = (14,)
    """train-min's actor, trained with both groups and each scale reading too (stop at 95%, as
    the capacity runs: the spec seed 0 is the capacity trial); None: the full-sized actor only"""
    trainer: dict = field(default_factory=dict)
    """extra TrainConfig values (the quick budget's toy rollout)"""
    cost: bool = True
    """measure the Cortex-M4F cost columns (ARM builds + emulation) in the report"""
    experiment_steps: dict[str, int] = field(default_factory=dict)
    """env-step budgets of single experiments, where they differ from ``max_env_steps``"""
    system: str = "cartpole"
    """the system whose experiments this budget sizes (``experiments`` dispatches on it)"""
    preset: str = PRESET
    """the preset every trial starts from (its experiment's overrides on top)"""
    eval_episodes: int = 256
    """fresh episodes per trial in the report's own evaluation of the saved actor (quadruped)"""

    def env_steps(self, experiment: str | None = None) -> int:
        """The env-step budget of a trial of ``experiment`` (default: of the budget)."""
        if experiment in self.experiment_steps:
            return self.experiment_steps[experiment]
        if self.max_env_steps is not None:
            return self.max_env_steps
        cfg = base_config(self.preset)
        n_envs = self.trainer.get("n_envs", cfg.n_envs)
        n_steps = self.trainer.get("n_steps", cfg.n_steps)
        return 5000 * n_envs * n_steps


BUDGETS: dict[str, Budget] = {
    "quick": Budget(
        "quick", "smoke test: toy rollout (16 envs x 8 steps), 3 iterations, 1 seed, 2 configs per "
                 "experiment; proves the pipeline, not the thesis",
        seeds={"speed": 1, "knockouts": 1, "scale": 1, "architecture": 1, "capacity": 1,
               "coupled": 1},
        max_env_steps=3 * 16 * 8, sigmas=dict(SIGMA_BEST),
        naive_sizes=[(14,)], aug_sizes=[(14,)], knockout_groups=("both", "none"),
        full_actor=(14,), control_actor=(8,),
        trainer=dict(n_envs=16, n_steps=8, n_minibatches=2, eval_every=1, eval_episodes=16,
                     episode_seconds=1.0, checkpoint_every=1)),
    "local": Budget(
        "local", "this 2-core machine, 2 trials at a time (79 trials, about 8.4 h of trial "
                 "wall-clock, so about 4 h from scratch; resumable): 10M env steps per "
                 "trial for learning speed, knockouts and coupled rewards, 6M for capacity "
                 "(610 and 366 of our iterations; 1% and 0.6% of the thesis's 5000 x 196,608 "
                 "steps), a 2x64 actor instead of 3x128 (1.4x faster per step here), 5 seeds for "
                 "augmented vs naive, the knockouts, the scale readings, the architecture control "
                 "and per reward setting, 1 per size for capacity (Table 3.3 without its 3x128 "
                 "rows and naive 2x64)",
        seeds={"speed": 5, "knockouts": 5, "scale": 5, "architecture": 5, "capacity": 1,
               "coupled": 5},
        max_env_steps=10_000_000, experiment_steps={"capacity": 6_000_000},
        # the thesis's best first: the sweep runs in plan order, so its seeds finish first
        sigmas={**SIGMA_BEST, "0.395 (success threshold, (0.2 pi)^2)": (0.2 * math.pi) ** 2},
        naive_sizes=[(32,) * 3, (16,) * 3, (8,) * 3, (32,) * 2, (16,) * 2],
        aug_sizes=[(32,) * 2, (32,), (16,), (14,), (12,), (8,)],
        full_actor=(64, 64)),
    "full": Budget(
        "full", "thesis-like, for a cluster: 5000 of our iterations per trial, 5 seeds for every "
                "config",
        seeds={"speed": 5, "knockouts": 5, "scale": 5, "architecture": 5, "capacity": 5,
               "coupled": 5},
        max_env_steps=None, sigmas={**SIGMA_INTUITIVE, **SIGMA_WIDE, **SIGMA_BEST},
        naive_sizes=NAIVE_SIZES, aug_sizes=AUG_SIZES),
}


@dataclass(frozen=True)
class Config:
    """One training configuration of an experiment (seeds are added by the plan)."""

    name: str
    """the label in tables and figures"""
    label: str
    """folder-safe identity of the config; configs with equal labels are one trial"""
    overrides: tuple[tuple[str, object], ...]

    @property
    def values(self) -> dict:
        return dict(self.overrides)


def make_config(name: str, group: str, hidden: tuple[int, ...], target: float | None,
                coupled: float | None = None, scale_reading: str = "spec") -> Config:
    """A config; the preset's (spec) scale reading adds nothing to its label or overrides, so the
    trials of every sweep before the reading was selectable keep their names."""
    label = f"{group}-{arch(hidden)}"
    if scale_reading != "spec":
        label += f"-{scale_reading}"
    if coupled is not None:
        label += f"-coupled{coupled:.4g}"
    label += f"-t{round(target * 100)}" if target is not None else "-tbudget"
    ov = dict(augmentation_group=group, actor_hidden=tuple(hidden), target_success=target,
              coupled_reward=coupled is not None)
    if coupled is not None:
        ov["sigma_switch"] = float(coupled)
    if scale_reading != "spec":
        ov["scale_reading"] = scale_reading
    return Config(name, label, tuple(ov.items()))


@dataclass(frozen=True)
class Experiment:
    key: str
    title: str
    thesis: str
    configs: tuple[Config, ...]
    seeds: int


EXPERIMENT_KEYS = ("speed", "knockouts", "scale", "architecture", "capacity", "coupled")
GROUP_NAMES = {"both": "both groups", "dynamics": "dynamics only", "controls": "controls only",
               "none": "none (naive)"}


def experiments(budget: Budget) -> dict[str, Experiment]:
    """The experiments of the budget's system's study (``STUDIES``)."""
    return STUDIES[budget.system].experiments(budget)


def cartpole_experiments(budget: Budget) -> dict[str, Experiment]:
    """The cartpole's: learning speed, knockouts, scale readings, architecture, capacity, the
    coupled reward (SPEC.md)."""
    fa = budget.full_actor
    # learning speed and knockouts stop at 99% so that the thesis's 99% spread is measurable
    speed = (make_config("augmented (both)", "both", fa, 0.99),
             make_config("naive", "none", fa, 0.99))
    knock = tuple(make_config(GROUP_NAMES[g], g, fa, 0.99) for g in budget.knockout_groups)
    scale = tuple(make_config(f"{GROUP_NAMES[g]} {arch(fa)}, {r} reading", g, fa, 0.99,
                              scale_reading=r)
                  for g in budget.knockout_groups if g in SCALE_GROUPS for r in SCALE_READINGS)
    if budget.scale_actor not in (None, fa):  # (the quick budget's full-sized actor is 1x14)
        sa = budget.scale_actor
        scale += tuple(make_config(f"{GROUP_NAMES['both']} {arch(sa)}, {r} reading", "both", sa,
                                   0.95, scale_reading=r) for r in SCALE_READINGS)
    ca = budget.control_actor
    control = (make_config(f"augmented (both) {arch(ca)}", "both", ca, 0.95),
               make_config(f"naive {arch(ca)}", "none", ca, 0.95))
    cap = tuple([make_config(f"naive {arch(h)}", "none", h, 0.95) for h in budget.naive_sizes]
                + [make_config(f"augmented {arch(h)}", "both", h, 0.95) for h in budget.aug_sizes])
    coupled = (make_config("baseline reward", "none", fa, None),) + tuple(
        make_config(f"coupled, sigma_switch = {name}", "none", fa, None, coupled=s)
        for name, s in budget.sigmas.items())
    return {
        "speed": Experiment("speed", "Learning speed: augmented (both groups) vs naive",
                            "figure 3-1", speed, budget.seeds["speed"]),
        "knockouts": Experiment("knockouts", "Augmentation knockouts", "figure 3-3", knock,
                                budget.seeds["knockouts"]),
        "scale": Experiment("scale", "Scale readings of Table 3.1 on each knockout group",
                            "table 3.1", scale, budget.seeds["scale"]),
        "architecture": Experiment("architecture", "Architecture control: augmented vs naive at "
                                   f"{arch(ca)}", "table 3.3's comparable sizes", control,
                                   budget.seeds["architecture"]),
        "capacity": Experiment("capacity", "Minimal capacity", "table 3.3", cap,
                               budget.seeds["capacity"]),
        "coupled": Experiment("coupled", "Coupled rewards: sigma_switch sweep",
                              "figures 4-1 and 4-2", coupled, budget.seeds["coupled"]),
    }


@dataclass(frozen=True)
class Trial:
    """One training run: a config and a seed. Shared by every experiment that plans it."""

    config: Config
    seed: int
    budget: str
    max_env_steps: int
    """its env-step budget (a trial planned by several experiments gets the largest)"""

    @property
    def name(self) -> str:
        return f"{self.config.label}-s{self.seed}"

    def train_values(self, budget: Budget) -> dict:
        """Everything the trial changes from the preset (not the run folder or threads)."""
        return {**budget.trainer, "max_env_steps": self.max_env_steps, **self.config.values,
                "seed": self.seed}


@dataclass(frozen=True)
class PlanRow:
    experiment: str
    config: str
    trial: Trial


def plan(budget: Budget, keys: tuple[str, ...] | None = None) -> list[PlanRow]:
    """(experiment, config, trial) rows; a trial may appear under several experiments (in the
    knockouts the "both" and "none" seeds are the learning-speed runs, for example). ``keys``
    default: all of the budget's system's experiments."""
    study = STUDIES[budget.system]
    keys = study.keys if keys is None else keys
    exps = experiments(budget)
    lead = study.lead
    speed_labels = {c.label for c in exps[lead].configs} if lead in keys else set()
    rows = []
    for key in keys:
        exp = exps[key]
        for cfg in exp.configs:
            # the knockouts' "both" and "none" are learning-speed trials: use all of their seeds
            seeds = max(exp.seeds, exps[lead].seeds) if cfg.label in speed_labels else exp.seeds
            for seed in range(seeds):
                rows.append(PlanRow(key, cfg.name,
                                    Trial(cfg, seed, budget.name, budget.env_steps(key))))
    return rows


def unique_trials(rows: list[PlanRow]) -> list[Trial]:
    seen: dict[str, Trial] = {}
    for r in rows:
        old = seen.get(r.trial.name)
        if old is None or r.trial.max_env_steps > old.max_env_steps:
            seen[r.trial.name] = r.trial
    return list(seen.values())


# -- the Mini Cheetah jump (issue 23, item 4; docs/quadruped.md) -------------------------------
QUADRUPED_KEYS = ("jump", "knockouts")
QUADRUPED_GROUPS = ("both", "kinematics", "contact", "none")
"""plants/systems/quadruped.py's AUGMENTATION_GROUPS: kinematics = eq. 3.3, contact (forces) =
eq. 3.4, both = Table 3.2"""
QUADRUPED_GROUP_NAMES = {"both": "augmented (both)", "kinematics": "kinematics only",
                         "contact": "forces only", "none": "naive"}
def quadruped_experiments(budget: Budget) -> dict[str, Experiment]:
    """Augmented vs naive (figure 3-2) and the knockouts (figure 3-4): the preset
    (``quadruped-aug``; ``quadruped-naive`` differs only in ``augmentation_group``) with the group
    as the only change, each run to the end of its budget (no target: the presets run theirs)."""
    from training.presets import PRESETS as P

    hidden = tuple(P[budget.preset]["actor_hidden"])
    cfg = {g: make_config(QUADRUPED_GROUP_NAMES[g], g, hidden, None) for g in QUADRUPED_GROUPS}
    return {
        "jump": Experiment("jump", "Accurate jump: augmented (both groups) vs naive",
                           "figure 3-2", (cfg["both"], cfg["none"]), budget.seeds["jump"]),
        "knockouts": Experiment("knockouts", "Augmentation knockouts", "figure 3-4",
                                tuple(cfg[g] for g in QUADRUPED_GROUPS),
                                budget.seeds["knockouts"]),
    }


def _quadruped_budgets() -> dict[str, Budget]:
    from training.presets import QUADRUPED_CLUSTER_STEPS, QUADRUPED_LOCAL_STEPS

    common = dict(sigmas={}, naive_sizes=[], aug_sizes=[], system="quadruped",
                  preset="quadruped-aug", cost=False, scale_actor=None)
    return {
        "quick": Budget(
            "quadruped-quick", "smoke test: toy rollout (16 envs x 8 steps, 1 s episodes), 3 "
            "iterations, 1 seed per group, 16 fresh episodes per trial; proves the pipeline, "
            "not the thesis", seeds={"jump": 1, "knockouts": 1}, max_env_steps=3 * 16 * 8,
            trainer=dict(n_envs=16, n_steps=8, n_minibatches=2, eval_every=1, eval_episodes=16,
                         screen_episodes=8, episode_seconds=1.0, checkpoint_every=1),
            eval_episodes=16, **common),
        "local": Budget(
            "quadruped-local", f"this 2-core machine, 2 trials at a time: the presets' "
            f"{QUADRUPED_LOCAL_STEPS / 1e6:.0f}M env steps per trial (issue 23's budget; about "
            "25 min each here, two at a time), 5 seeds for augmented vs naive and per knockout "
            "(the verdict rules judge 5 vs 5; 20 trials, about 4.5 h from scratch; resumable)",
            seeds={"jump": 5, "knockouts": 5}, max_env_steps=QUADRUPED_LOCAL_STEPS, **common),
        "full": Budget(
            "quadruped-full", f"thesis-like, for a cluster: {QUADRUPED_CLUSTER_STEPS / 1e9:.1f}G "
            "env steps per trial (about 3,800 thesis iterations), 5 seeds for every group",
            seeds={"jump": 5, "knockouts": 5}, max_env_steps=QUADRUPED_CLUSTER_STEPS, **common),
    }


QUADRUPED_BUDGETS: dict[str, Budget] = _quadruped_budgets()


# -- the studies: which system's thesis experiments `python -m reports --system NAME` runs -------
@dataclass(frozen=True)
class Study:
    """One system's reproduction of the thesis: its experiments, budgets and report. The
    differences between studies are these fields; nothing else in reports/ asks a system's name."""
    keys: tuple[str, ...]
    """its experiments, in report order"""
    lead: str
    """the experiment whose trials the knockouts share, with all of its seeds"""
    budgets: dict[str, Budget]
    experiments: object
    """Budget -> {key: Experiment}"""
    out: str
    """the report folder (reports/<system>)"""
    tables: bool
    """the sweep writes results.csv / curves.csv, which the report can be rebuilt from
    (--from-tables) or carry trials over from (--carry-over); otherwise hand-trained runs are
    adopted (--adopt) and the report evaluates each trial's saved policy"""
    report: str
    """``module:function`` of its report writer"""

    def writer(self):
        """Its report writer: (sweep_dir, out, budget, keys, **options) -> REPORT.md's path."""
        module, function = self.report.split(":")
        return getattr(importlib.import_module(module), function)


STUDIES: dict[str, Study] = {
    "cartpole": Study(EXPERIMENT_KEYS, "speed", BUDGETS, cartpole_experiments,
                      "reports/cartpole", True, "reports.report:write_report"),
    "quadruped": Study(QUADRUPED_KEYS, "jump", QUADRUPED_BUDGETS, quadruped_experiments,
                       "reports/quadruped", False,
                       "reports.quadruped_report:write_quadruped_report"),
}
