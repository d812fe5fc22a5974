"""SIL of a system whose actions are joint position targets tracked by motor controllers (the
quadruped), lockstep: the simulator owns time.

Every control step the tier (torch: the system's numpy controller around the torch actor, as
training runs it; c: the export's generated ``<p>_step`` in process) turns the measured state
into joint targets; the harness sends one MIT actuator command frame per motor (p_des = target,
v_des 0, kp and kd of the system, t_ff 0, quantised as ``firmware.protocols.mit_actuator``);
``sim.sil.motors.MotorBank`` decodes them and applies its float32 PD at every physics step,
saturated, as the joints' torques; after the control period each motor answers with its
quantised position, velocity and torque, and those replace q, q_dot and tau in the next measured
state. The MJCF's own PD (position actuators) is turned into plain torque motors for this loop,
so the only PD is the motor controllers'.

Nothing here names a plant. What it takes from the system: ``extras["kp"]``, ``extras["kd"]``
(the gains training's actuators use, checked against the MJCF), ``extras.get("legs")`` (one bus
each, motors split evenly, ids 1..k on a bus; one bus "bus0" without it), the actuators' joints
and force ranges (torque limits) from the MJCF, and the state entries ``q_<joint>``,
``qd_<joint>``, ``tau_<joint>``. The task's controller must offer ``reset(ids, q)``,
``observe(measured, ids)`` and ``targets(action)`` (``plants.systems.quadruped.JumpController``).

With ``--firmware`` (``make sil RUN=<run of a legged system>``), a fourth tier: the legged host
firmware over one slcan channel per leg bus, the harness playing the motors and the IMU,
estimator and operator nodes (``sim.sil.motor_firmware``); the node entries of the measured
state are quantised as their frames carry them in every tier, so all tiers see the same state.
With ``--pil-elf`` (``make pil RUN=<run of a legged system>``), the PIL tier: the legged
Cortex-M4F image under unicorn, its leg buses two per bxCAN controller (``sim.sil.motor_pil``).

choice: a motor's reply carries its state at the end of the control period (the instant the
next tick reads it); the few hundred microseconds the frames take on the wire are not simulated.

    python -m sim.sil.motor_loop RUN --episodes N
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from common import cli
from common.run_name import run_dir_arg

PROG = "python -m sim.sil.motor_loop"


def parse(argv: list[str]) -> argparse.Namespace:
    ap = cli.ArgumentParser(prog=PROG, description="Fly a joint-target system's run over "
                            "simulated MIT-protocol motor controllers (torch and C tiers).")
    ap.add_argument("run", type=run_dir_arg, help="run directory (actor.pt)")
    ap.add_argument("--episodes", type=int, default=3, help="seeded episodes per tier")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, help="control steps per episode (default: the run's own, its config.json)")
    ap.add_argument("--policy-dir", type=Path, help="the run's C export (default "
                    "build/export/<run name>)")
    ap.add_argument("--out", type=Path, help="where the PNG and summary go (default "
                    "build/motor_sil/<run name>)")
    ap.add_argument("--firmware", type=Path, help="the legged host firmware of this export "
                    "(make firmware RUN=...): adds the firmware tier over one slcan bus per leg")
    ap.add_argument("--pil-elf", type=Path, help="the legged Cortex-M4F firmware.elf of this "
                    "export (make firmware-m4 RUN=...): adds the PIL tier under unicorn")
    ap.add_argument(cli.DEBUG_FLAG, action="store_true", help=cli.DEBUG_HELP)
    a = ap.parse_args(argv)
    if a.episodes < 1:
        ap.error("--episodes must be >= 1")
    if a.steps is not None and a.steps < 1:
        ap.error("--steps must be >= 1")
    return a


if __name__ == "__main__":  # --help and a bad flag answer before the heavy imports below
    parse(sys.argv[1:])

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from common.memory import check_request  # noqa: E402
from common.outputs import check_output, staged_output  # noqa: E402
from export.cstep import CStep  # noqa: E402
from firmware import gen_legs  # noqa: E402
from firmware.protocols import mit_actuator as mit  # noqa: E402
from sim.sil.busload import BusLoad  # noqa: E402
from sim.sil.motors import MotorBank  # noqa: E402

BITRATE = 1_000_000.0


class MotorLoopError(cli.UserError, ValueError):
    """A run, export or system this loop cannot fly (one line)."""


# -- the system's motors ---------------------------------------------------------------------
@dataclass(frozen=True)
class MotorSetup:
    joints: tuple[str, ...]
    addresses: list[tuple[str, int]]
    """(bus, motor id) per actuator, in actuator order"""
    qadr: np.ndarray
    vadr: np.ndarray
    torque_limit: np.ndarray
    kp: float
    kd: float
    state_q: np.ndarray
    state_qd: np.ndarray
    state_tau: np.ndarray
    """indices of the joints' q, q_dot, tau in the measured state"""


def motor_setup(system, model: mujoco.MjModel) -> MotorSetup:
    """What the loop needs, from the system definition and its MJCF (errors name what lacks)."""
    ex = system.extras
    if "kp" not in ex or "kd" not in ex:
        raise MotorLoopError(f"{system.name}: its actions are not joint PD targets (no kp/kd in "
                             "System.extras)")
    kp, kd = float(ex["kp"]), float(ex["kd"])
    joint_t = int(mujoco.mjtTrn.mjTRN_JOINT)
    if model.nu == 0 or (model.actuator_trntype != joint_t).any():
        raise MotorLoopError(f"{system.name}: every actuator must drive one joint")
    # training's PD is MuJoCo's position servo: force = kp ctrl - kp q - kd q_dot
    servo = (np.allclose(model.actuator_gainprm[:, 0], kp)
             & np.allclose(model.actuator_biasprm[:, 1], -kp)
             & np.allclose(model.actuator_biasprm[:, 2], -kd))
    if not servo:
        raise MotorLoopError(f"{system.name}: the MJCF's actuators are not the kp {kp}, kd {kd} "
                             "position servos the system declares")
    jid = model.actuator_trnid[:, 0]
    joints = tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, int(j)) for j in jid)
    buses = tuple(ex.get("legs") or ("bus0",))
    per_bus, rest = divmod(model.nu, len(buses))
    if rest or per_bus > len(mit.MOTOR_IDS):
        raise MotorLoopError(f"{system.name}: {model.nu} motors do not split into "
                             f"{len(buses)} buses of at most {len(mit.MOTOR_IDS)}")
    addresses = [(buses[i // per_bus], mit.MOTOR_IDS[i % per_bus]) for i in range(model.nu)]
    limit = np.where(model.actuator_forcelimited.astype(bool), model.actuator_forcerange[:, 1],
                     np.inf)
    names = list(system.state_names)
    try:
        idx = [np.array([names.index(f"{pre}_{j}") for j in joints]) for pre in ("q", "qd", "tau")]
    except ValueError as exc:
        raise MotorLoopError(f"{system.name}: the measured state lacks a joint entry ({exc})") \
            from None
    return MotorSetup(joints, addresses, model.jnt_qposadr[jid], model.jnt_dofadr[jid], limit,
                      kp, kd, *idx)


class _Substeps:
    """The task's ``mujoco.batch`` with the motors' torques set before every physics step: the
    task's own ``step`` (pushes, contacts, Table 2.11 bookkeeping) runs unchanged around it."""

    def __init__(self, batch, before_each):
        self._batch, self._before = batch, before_each

    def step(self, ids=None, nstep: int = 1, stage: int = 0) -> None:
        for _ in range(nstep):
            self._before()
            self._batch.step(ids, 1, stage)

    def __getattr__(self, name):
        return getattr(self._batch, name)


class MotorDrive:
    """The robot's motor controllers on robot 0 of ``task``: frames in, torques at every physics
    step, replies out, each frame counted on its bus."""

    def __init__(self, task, setup: MotorSetup, ranges: mit.Ranges = mit.RANGES, link=None):
        # the MJCF's servos (fixed gain kp, affine bias -kp q - kd q_dot) become torque motors:
        # force = ctrl, still clamped to forcerange. The batch runs a copy of the model, so the
        # batch's per-simulation fields are edited, not task.model.
        gain, bias = task.batch.expand("actuator_gainprm"), task.batch.expand("actuator_biasprm")
        gain[:], bias[:] = 0.0, 0.0
        gain[:, :, 0] = 1.0
        self.task, self.setup, self.ranges, self.link = task, setup, ranges, link
        """link: the system's firmware.gen_legs.LegLink (node frames), None: node entries exact"""
        self.reply_frames: list[bytes] = []
        self.bank = MotorBank(setup.addresses, setup.torque_limit, ranges)
        self.load = BusLoad(BITRATE)
        self.tau = np.zeros(len(setup.addresses), np.float32)
        task.batch = _Substeps(task.batch, self._apply)

    def _q(self) -> tuple[np.ndarray, np.ndarray]:
        return self.task._qpos[0, self.setup.qadr], self.task._qvel[0, self.setup.vadr]

    def _apply(self) -> None:
        q, v = self._q()
        self.tau = self.bank.torque(q, v)
        self.task._ctrl[0] = self.tau

    def _send(self, i: int, data: bytes) -> None:
        bus, motor = self.setup.addresses[i]
        self.load.add(bus, motor, data)
        if self.bank.receive(bus, motor, data, self._q()[0]) != i:
            raise MotorLoopError(f"motor {bus}/{motor} did not take its frame")

    def power_on(self) -> None:
        """After the task's reset: a fresh bank (no torque, no motor in motor mode)."""
        self.bank = MotorBank(self.setup.addresses, self.setup.torque_limit, self.ranges)
        self.task._ctrl[0] = 0.0
        self.task.batch.forward()

    def start(self) -> None:
        """Switch-on after the task's reset, the harness commanding: enter motor mode."""
        self.power_on()
        for i in range(len(self.setup.addresses)):
            self._send(i, mit.ENTER_MOTOR_MODE)

    def command(self, targets: np.ndarray) -> None:
        s = self.setup
        for i, p in enumerate(np.asarray(targets, np.float64)):
            self._send(i, mit.pack_command(mit.MotorCommand(float(p), 0.0, s.kp, s.kd, 0.0),
                                           self.ranges))

    def replies(self) -> np.ndarray:
        """(n, 3) quantised position, velocity, torque as the motors answer now."""
        q, v = self._q()
        out = np.zeros((len(self.setup.addresses), 3))
        self.reply_frames = []
        for i, (bus, motor) in enumerate(self.setup.addresses):
            data = self.bank.reply(i, q, v, self.tau)
            self.reply_frames.append(data)
            self.load.add(bus, mit.REPLY_ID, data)
            rep = mit.unpack_reply(data, self.ranges)
            if rep.motor_id != motor:
                raise MotorLoopError(f"reply on {bus} names motor {rep.motor_id}, not {motor}")
            out[i] = rep.position, rep.velocity, rep.torque
        return out

    def measured(self) -> np.ndarray:
        """The task's state with the joints' entries replaced by the motors' replies, and (a
        legged system's) node entries quantised as their frames carry them."""
        s = self.task.state()[0].copy()
        if self.link is not None:
            s = self.link.quantize_body(s)
        r = self.replies()
        s[self.setup.state_q], s[self.setup.state_qd], s[self.setup.state_tau] = r.T
        return s


# -- tiers -----------------------------------------------------------------------------------
class TorchJointTier:
    """The system's numpy controller around the torch actor (deterministic mean), as training
    runs it without noise."""

    name = "torch"

    def __init__(self, task, mlp, group: str, setup: MotorSetup):
        self.controller = task.make_observer(group)
        if self.controller.n != task.n_envs or task.n_envs != 1:
            raise MotorLoopError("the motor loop flies one robot")
        self.mlp, self.setup = mlp.float().eval(), setup

    def reset(self, measured: np.ndarray) -> None:
        self.controller.reset(np.array([0]), measured[None, self.setup.state_q])

    def act(self, measured: np.ndarray) -> np.ndarray:
        import torch

        obs = self.controller.observe(measured[None].astype(np.float64), np.array([0]))
        with torch.no_grad():
            a = self.mlp(torch.as_tensor(obs)).numpy().astype(np.float64)
        return self.controller.targets(a)[0]


class CJointTier:
    """The export's ``<p>_step`` in process (``export.cstep``)."""

    name = "c"

    def __init__(self, cstep):
        self.cstep = cstep
        self.errors = 0

    def reset(self, measured: np.ndarray) -> None:
        self.cstep.reset(measured)

    def act(self, measured: np.ndarray) -> np.ndarray:
        rc, out = self.cstep.step(measured)
        self.errors += rc != 0
        return out.astype(np.float64)


STEP_BYTES = 256
"""what one tier keeps per control step (base height and 12 targets in Python lists), rounded
up: the bound ``--episodes`` x ``--steps`` is checked against before flying"""
MOTOR_MARKS = ("summary.txt",)
"""what marked a motor-loop output folder as the tool's before common.outputs.MARKER"""


# -- episodes --------------------------------------------------------------------------------
@dataclass
class Episode:
    success: dict[str, bool]
    steps: int
    terminated: bool
    z: np.ndarray
    z_cmd: float
    targets: np.ndarray
    wall_s: float
    d_target: float = float("nan")
    """max |target - torch target on the same measured state| (the C tier's shadow)"""


def fly(task, drive: MotorDrive, tier, shadow: TorchJointTier | None = None) -> Episode:
    """One episode from the task's seeded reset, in lockstep."""
    t0 = time.perf_counter()
    task.reset()
    tier.start(drive) if hasattr(tier, "start") else drive.start()
    measured = drive.measured()
    tier.reset(measured)
    if shadow is not None:
        shadow.reset(measured)
    zero = np.zeros((1, task.system.n_action))
    z, targets, d = [], [], 0.0
    terminated = truncated = False
    while not (terminated or truncated):
        m32 = measured.astype(np.float32).astype(np.float64)  # what the wire/firmware holds
        tgt = tier.act(m32)
        if shadow is not None:
            d = max(d, float(np.abs(tgt - shadow.act(m32)).max()))
        tier.command(drive, tgt) if hasattr(tier, "command") else drive.command(tgt)
        # the action only feeds the task's own (unused) reward bookkeeping: torques come from
        # the motors, set before each physics step
        _, term, trunc, state = task.step(zero)
        terminated, truncated = bool(term[0]), bool(trunc[0])
        z.append(state[0, 0])
        targets.append(tgt)
        measured = drive.measured()
    ok = task.final_success(task.state(), np.array([0]))
    return Episode({k: bool(v[0]) for k, v in ok.items()}, int(task.t[0]), terminated,
                   np.array(z), float(measured[task.system.state_names.index("z_cmd")])
                   if "z_cmd" in task.system.state_names else float("nan"),
                   np.array(targets), time.perf_counter() - t0,
                   d if shadow is not None else float("nan"))


def episode_rng(seed: int, k: int) -> np.random.Generator:
    """Episode k's own stream (start, command, friction, pushes): the same in every tier, however
    long the earlier episodes lasted."""
    return np.random.default_rng([seed, k])


def fly_training(task, mlp) -> Episode:
    """The reference: the same episode as training simulates it (the MJCF's servo PD in
    float64, the true state unquantised, the task's own controller), noise off."""
    import torch

    t0 = time.perf_counter()
    task.reset()
    z, targets = [], []
    terminated = truncated = False
    while not (terminated or truncated):
        with torch.no_grad():
            a = mlp(torch.as_tensor(task.observe())).numpy().astype(np.float64)
        _, term, trunc, state = task.step(a)
        terminated, truncated = bool(term[0]), bool(trunc[0])
        z.append(state[0, 0])
        targets.append(task._ctrl[0].copy())
    ok = task.final_success(task.state(), np.array([0]))
    names = task.system.state_names
    return Episode({k: bool(v[0]) for k, v in ok.items()}, int(task.t[0]), terminated,
                   np.array(z), float(task.state()[0, names.index("z_cmd")])
                   if "z_cmd" in names else float("nan"), np.array(targets),
                   time.perf_counter() - t0)


def fly_reference(system, mlp, group: str, episodes: int, seed: int,
                  episode_steps: int | None = None) -> "TierResult":
    """``fly_training`` over the same seeded episodes as ``fly_tier`` (no bus: no bus load)."""
    from plants.batch_env import make_task

    task = make_task(system, 1, group, episode_steps=episode_steps, seed=seed, nthread=1,
                     noise=False)
    res = TierResult("train-pd")
    for k in range(episodes):
        task.rng = episode_rng(seed, k)
        ep = fly_training(task, mlp.float().eval())
        res.episodes.append(ep)
        res.sim_s += ep.steps * system.control_dt()
        res.wall_s += ep.wall_s
    return res


@dataclass
class TierResult:
    name: str
    episodes: list[Episode] = field(default_factory=list)
    bus_load: dict[str, float] = field(default_factory=dict)
    sim_s: float = 0.0
    wall_s: float = 0.0
    tier: object = None


def fly_tier(system, make_tier, group: str, episodes: int, seed: int,
             episode_steps: int | None = None, shadow_mlp=None) -> TierResult:
    """``episodes`` seeded episodes (the same seed gives every tier the same starts, commands
    and pushes) of the tier ``make_tier(task, setup)``."""
    from plants.batch_env import make_task

    task = make_task(system, 1, group, episode_steps=episode_steps, seed=seed, nthread=1,
                     noise=False)
    setup = motor_setup(system, task.model)
    link = None
    if gen_legs.is_legged(system):
        link = gen_legs.LegLink(system)
        if link.addresses != setup.addresses:
            raise MotorLoopError(f"{system.name}: the legs link's motors {link.addresses} are not "
                                 f"the MJCF's actuators {setup.addresses}")
    drive = MotorDrive(task, setup, link=link)
    tier = make_tier(task, setup)
    if hasattr(tier, "bind"):  # a tier that speaks to the motors itself (the firmware's)
        tier.bind(drive)
    shadow = TorchJointTier(task, shadow_mlp, group, setup) if shadow_mlp is not None else None
    res = TierResult(tier.name)
    try:
        for k in range(episodes):
            task.rng = episode_rng(seed, k)
            ep = fly(task, drive, tier, shadow)
            res.episodes.append(ep)
            res.sim_s += ep.steps * system.control_dt()
            res.wall_s += ep.wall_s
    finally:
        if hasattr(tier, "close"):
            tier.close()
    res.bus_load = drive.load.load(res.sim_s)
    res.tier = tier
    return res


# -- the command line ------------------------------------------------------------------------
def load(run: Path, policy_dir: Path):
    """(system, group, mlp, cstep) of a run and its export (refusing a foreign export)."""
    from common.actor_file import load_actor
    from export.manifest import verify
    from export.sources import sha256
    from plants.systems import get_system

    actor = run / "actor.pt"
    if not actor.is_file():
        raise MotorLoopError(f"{run}: no actor.pt (is this a run directory?)")
    mlp, meta = load_actor(actor)
    system = get_system(meta["system"])
    if not (policy_dir / "export.json").is_file():
        raise MotorLoopError(f"{policy_dir}: no export (run `python -m export {run} --out "
                             f"{policy_dir}` first)")
    manifest = verify(policy_dir)  # the files are the ones export.json describes
    if manifest.get("actor_sha256") not in (None, sha256(actor)):
        raise MotorLoopError(f"{policy_dir}: exported from another actor than {actor}")
    return system, meta["augmentation_group"], mlp, CStep.build(policy_dir)


def check_binaries(a: argparse.Namespace, policy_dir: Path) -> None:
    """Before flying: the PIL ELF (and a host firmware with a stamp) was built from this export."""
    from firmware.stamp import check, policy_digest

    digest = policy_digest(policy_dir)
    rebuild = f"rebuild it from {policy_dir} (make firmware firmware-m4 RUN={a.run})"
    if a.pil_elf is not None:
        check(a.pil_elf, digest, rebuild)
    if a.firmware is not None:
        check(a.firmware, digest, rebuild, required=False)


def summary(results: list[TierResult], metrics) -> list[str]:
    lines = ["tier      episodes  steps  " + "  ".join(metrics)]
    for r in results:
        n = len(r.episodes)
        rates = [sum(e.success[m] for e in r.episodes) / n for m in metrics]
        lines.append(f"{r.name:9s} {n:8d}  {sum(e.steps for e in r.episodes):5d}  " + "  ".join(
            f"{x:{len(m)}.2f}" for x, m in zip(rates, metrics)))
    for r in results:
        buses = ", ".join(f"{b} {100 * v:.1f}%" for b, v in r.bus_load.items())
        lines.append(f"{r.name}: " + (f"bus load at 1 Mbit/s {buses}" if buses else
                                      "no bus (training's PD in MuJoCo)") + f"; loop {r.sim_s / r.wall_s:.2f}x real time ({r.sim_s:.2f} s simulated in "
            f"{r.wall_s:.2f} s)")
        lines.append(f"{r.name}: steps per episode "
                     + " ".join(f"{e.steps}{'T' if e.terminated else ''}" for e in r.episodes)
                     + " (T: terminated by a contact)")
        d = [e.d_target for e in r.episodes if np.isfinite(e.d_target)]
        if d:
            lines.append(f"{r.name}: max |target - torch target| on the same measured state "
                         f"{max(d):.3g} rad")
    return lines


def plot(results: list[TierResult], dt: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from common.atomic import atomic_path

    fig, axes = plt.subplots(len(results), 1, figsize=(8, 2.6 * len(results)), sharex=True,
                             squeeze=False)
    for ax, r in zip(axes[:, 0], results):
        for k, e in enumerate(r.episodes):
            t = np.arange(1, len(e.z) + 1) * dt
            line, = ax.plot(t, e.z, lw=1, label=f"ep {k} z")
            ax.axhline(e.z_cmd, color=line.get_color(), ls="--", lw=0.8)
        ax.set_ylabel("base height (m)")
        ax.set_title(f"{r.name} tier: base height (solid) and commanded height (dashed)")
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)


def _main(argv: list[str]) -> int:
    a = parse(argv)
    if a.firmware is not None and not a.firmware.is_file():
        raise MotorLoopError(f"{a.firmware}: no firmware binary (make firmware RUN={a.run})")
    if a.pil_elf is not None and not a.pil_elf.is_file():
        raise MotorLoopError(f"{a.pil_elf}: no firmware ELF (make firmware-m4 RUN={a.run})")
    run = a.run
    policy_dir = a.policy_dir or Path("build/export") / run.name
    out = a.out or Path("build/motor_sil") / run.name
    check_output(out, MOTOR_MARKS, "a motor-loop output")  # before any work
    system, group, mlp, cstep = load(run, policy_dir)
    check_binaries(a, policy_dir)
    if a.steps is None:
        from training.config import run_episode_steps

        a.steps = run_episode_steps(run, system)
    tiers = 3 + (a.firmware is not None) + (a.pil_elf is not None)
    check_request(f"--episodes {a.episodes} of {a.steps} steps in {tiers} tiers",
                  tiers * a.episodes * a.steps * STEP_BYTES)
    results = [
        fly_reference(system, mlp, group, a.episodes, a.seed, a.steps),
        fly_tier(system, lambda task, s: TorchJointTier(task, mlp, group, s), group, a.episodes,
                 a.seed, a.steps),
        fly_tier(system, lambda task, s: CJointTier(cstep), group, a.episodes, a.seed, a.steps,
                 shadow_mlp=mlp),
    ]
    # the firmware tiers: each with a C shadow in its own context, on the firmware's states
    if a.firmware is not None:
        from sim.sil.motor_firmware import FirmwareJointTier

        link = gen_legs.LegLink(system)
        results.append(fly_tier(system, lambda task, s: FirmwareJointTier(
            a.firmware, link, CJointTier(CStep.build(policy_dir))), group, a.episodes, a.seed,
            a.steps))
    if a.pil_elf is not None:
        from sim.sil.motor_pil import PilJointTier

        link = gen_legs.LegLink(system)
        # its shadow computes as the M4F does: every multiply-add fused (VFMA there, fmaf here),
        # as the cartpole's PIL reference (sim/sil/pil.py fma_reference)
        results.append(fly_tier(system, lambda task, s: PilJointTier(
            a.pil_elf, link, CJointTier(CStep.build(policy_dir, defines=("TP_FUSED_MADD",)))),
            group, a.episodes, a.seed, a.steps))
    lines = summary(results, system.success_metrics)
    pairs = [(t, c) for t, c in zip(results[1].episodes, results[2].episodes)
             if len(t.targets) == len(c.targets)]
    if pairs:
        d = max(float(np.abs(t.targets - c.targets).max()) for t, c in pairs)
        lines.append(f"torch vs c flown apart: {len(pairs)}/{a.episodes} episodes of equal length, "
                     f"max |d target| {d:.3g} rad")
    failed = False
    for r in results[3:]:
        st = r.tier.stats
        same = sum(np.array_equal(c.z, f.z) for c, f in zip(results[2].episodes, r.episodes))
        lines.append(f"{r.name} vs c: {st.bit_diff_steps} of {st.steps} steps with commanded "
                     f"frames differing from the C step's on the same measured state (first: "
                     f"{st.first_diff}); {same}/{a.episodes} episodes flown apart bit-identical "
                     f"(base height); {r.name} steps answered in FAULT: {st.fault_steps} (first: "
                     f"{st.first_fault})")
        if r.name == "pil":
            from sim.sil.motor_pil import report_lines

            lines += report_lines(r.tier.summary(), system.control_dt())
            # the M4F fuses its multiply-adds and the c tier's host build does not: the bit check
            # is its frames against the fused C shadow on the same states (above); flown apart,
            # a last-bit difference may cross a frame's quantum and the episodes part
            lines.append("pil: flown apart from the c tier (plain host C, no FMA): "
                         f"{same}/{a.episodes} episodes bit-identical, for the record")
            same = a.episodes
        failed = failed or st.bit_diff_steps > 0 or st.fault_steps > 0 or same != a.episodes
    print("\n".join(lines))
    with staged_output(out, MOTOR_MARKS, "a motor-loop output") as tmp:
        plot(results, system.control_dt(), tmp / "height.png")
        (tmp / "summary.txt").write_text("\n".join(lines) + "\n")
    print(f"wrote {out / 'height.png'}, {out / 'summary.txt'}")
    return 1 if failed else 0


def main(argv: list[str] | None = None) -> int:
    from common.actor_file import ActorFileError
    from export.network import ExportError

    from sim.sil.link import SilError

    return cli.run(PROG, _main, argv,
                   expected=(MotorLoopError, ActorFileError, ExportError, SilError))


if __name__ == "__main__":
    raise SystemExit(main())
