"""What a plant is, as data plus a few vectorised functions.

The batched environment, the trainer, the exporter and the SIL harness read only this, so a
second plant (the quadruped) is one new module under ``plants/systems/`` and its MJCF model.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping

import numpy as np
import sympy

from plants.augment import Augmentation

# (state (n, n_state), action (n, n_act), params) -> reward (n,)
RewardFn = Callable[[np.ndarray, np.ndarray, "TaskParams"], np.ndarray]
# state (n, n_state) -> {metric name: bool (n,)}
SuccessFn = Callable[[np.ndarray], dict[str, np.ndarray]]


@dataclass(frozen=True)
class TaskParams:
    """Task options that a run may change without touching the plant."""

    coupled_reward: bool = False
    """use the coupled reward of the thesis's Table 4.1"""
    sigma_switch: float = 4 * np.pi
    """width of the coupling term exp(-theta^2 / sigma_switch), rad^2"""


@dataclass(frozen=True)
class System:
    """One plant and its task, exactly as SPEC.md gives them."""

    name: str
    mjcf_path: Path
    """MuJoCo model; its timestep is the physics step"""
    state_names: tuple[str, ...]
    """the measured state, the quantities the firmware receives (physical units)"""
    state_symbols: tuple[sympy.Symbol, ...]
    """sympy symbols of the state, for the augmentation expressions"""
    qpos_index: tuple[int, ...]
    """for each position-like state entry, its qpos column (velocities follow in qvel order)"""
    angle_state: tuple[bool, ...]
    """which state entries are angles, wrapped to [-pi, pi) in observations"""
    obs_scales: np.ndarray
    """per observation entry: state entries then the previous actions"""
    obs_noise: np.ndarray
    """uniform noise amplitude per observation entry, in physical units, added before scaling"""
    init_low: np.ndarray
    init_high: np.ndarray
    """uniform initial state ranges"""
    action_scale: np.ndarray
    """actuator command = clip(action, -action_bound, action_bound) * action_scale"""
    control_substeps: int
    """physics steps per control step"""
    reward: RewardFn
    success: SuccessFn
    success_metrics: tuple[str, ...]
    """names returned by ``success``, the first one is the headline metric"""
    terminated: Callable[[np.ndarray], np.ndarray]
    """state -> bool (n,): episode ends as a failure"""
    augmentations: Mapping[str, Augmentation]
    augmentation_groups: Mapping[str, tuple[str, ...]]
    default_episode_seconds: float
    extras: Mapping[str, object] = field(default_factory=dict)
    """plant constants that model-based controllers and tests need"""
    task_class: type | None = None
    """the batched task (a ``plants.batch_env.BatchedTask`` subclass) for a plant whose task
    needs more than state -> observation, reward and success: filters, a state machine,
    commands, per-episode randomisation (the quadruped). None: ``BatchedTask`` itself"""
    controller_c: Callable[[str, str], tuple[str, str]] | None = None
    """(augmentation group, C prefix p) -> (header, source) in C99 of the task's controller: the
    pre- and post-processing that the export wraps around the network, for a task with a
    ``task_class``. The header defines ``p_ctx_t``, ``P_STATE_DIM``, ``P_OBS_DIM`` (the network's
    input), ``P_ACT_DIM`` (its output), ``P_OUT_DIM`` and declares ``p_reset(ctx, state)``,
    ``p_observe(ctx, state, obs)`` and ``p_output(ctx, action, out)``. The source may use the
    export runtime's math (``tinypolicy_runtime.h``, which every export carries beside it;
    ``plants.augment.runtime_math`` puts rendered augmentations on it) instead of libm"""
    metric_help: Mapping[str, str] = field(default_factory=dict)
    """one line per success (and error) metric, for plots and reports"""
    action_bound: float = 1.0
    """the policy's actions are clipped to [-action_bound, action_bound] (training's action
    space, the evaluations, the deployable policy and its C)"""
    summary_metrics: tuple[str, ...] = ()
    """names of statistics over a whole evaluation (``final_summary``; e.g. the quadruped's
    slope of apex height against command), recorded beside the rates"""
    error_metrics: tuple[str, ...] = ()
    """names of the task's continuous per-episode errors (``final_errors``, lower is better),
    averaged over the episodes where they are defined and drawn beside the success curves"""
    action_names: tuple[str, ...] = ()
    """what each action commands, for plots and tables; () : "action 0", "action 1", ..."""
    units: Mapping[str, str] = field(default_factory=dict)
    """unit of a state entry or an action, by name, for plots and tables; an angle with none
    given is in rad"""
    link: object | None = None
    """the plant's I/O boundary with the controller, a ``plants.link.Link`` (signals, frames,
    actuator protocol, watchdog; not imported here, the link module reads systems); None:
    derived from the state and actions (``plants.link.default_link``)"""

    def state_label(self, i: int) -> str:
        """``state_names[i]`` with its unit.

        >>> import dataclasses; from plants.systems import get_system
        >>> cp = get_system("cartpole")
        >>> cp.state_label(0), cp.state_label(1), cp.action_label(0)
        ('x [m]', 'theta [rad]', 'force [N]')
        >>> dataclasses.replace(cp, units={}, action_names=()).action_label(0)
        'action 0'
        """
        name = self.state_names[i]
        return _with_unit(name, self.units.get(name, "rad" if self.angle_state[i] else ""))

    def action_label(self, i: int) -> str:
        """The name of action ``i`` with its unit."""
        name = self.action_names[i] if i < len(self.action_names) else f"action {i}"
        return _with_unit(name, self.units.get(name, ""))

    @property
    def n_state(self) -> int:
        return len(self.state_names)

    @property
    def n_action(self) -> int:
        return len(self.action_scale)

    @property
    def n_obs(self) -> int:
        return self.n_state + self.n_action

    def physics_dt(self) -> float:
        path = Path(self.mjcf_path)
        return _mjcf_timestep(str(path), path.stat().st_mtime_ns)

    def control_dt(self) -> float:
        return self.physics_dt() * self.control_substeps


def _with_unit(name: str, unit: str) -> str:
    return f"{name} [{unit}]" if unit else name


@functools.lru_cache(maxsize=64)
def _mjcf_timestep(path: str, mtime_ns: int) -> float:
    """The MJCF's physics timestep, parsed once per file version (callers ask every step of a
    SIL loop; compiling the model each time cost milliseconds)."""
    import mujoco

    del mtime_ns  # part of the cache key only: an edited file is parsed again
    return float(mujoco.MjModel.from_xml_path(path).opt.timestep)


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap to [-pi, pi)."""
    return (a + np.pi) % (2 * np.pi) - np.pi
