"""The actuator stage of the SIL (sim/sil/actuated.py): how training's PD (MuJoCo position servos, implicit
damping, float64) and the simulated actuators' PD (float32, explicit, on MIT-quantised
commands) agree; that quantising a command moves the torque by at most the protocol's
quantisation bound; and the torch and C tiers flown over the motor controllers.

Measured (seed 3, the robot dropped from its reset height onto the floor, the same sinusoidal
targets, 50 control steps = 0.5 s): max |q_servo - q_motor| 0.041 rad with quantised commands,
of which the PD's form alone (exact kp 20 / kd 0.5 in float32, applied as a torque computed at
the start of each physics step, where MuJoCo's implicitfast integrates the servo's kv
implicitly) gives 0.040 rad; quantisation adds the rest (the motors' kp arrives as 19.90, 12
bits over 0-500; v_des 0 as -0.016 rad/s; t_ff 0 as -0.0044 N m).
"""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from firmware.protocols import mit_actuator as mit
from plants.batch_env import make_task
from plants.systems.quadruped import QUADRUPED, Q_DEFAULT
from sim.sil.actuated import ActuatorStageError as MotorLoopError
from sim.sil.actuated import CJointTier, MotorDrive, TorchJointTier, fly_tier, motor_setup
from sim.sil.motors import MotorBank
from tests.firmware.conftest import quadruped_export  # noqa: F401  (a fixture)

REPO = Path(__file__).resolve().parents[2]
STEPS = 50


def _targets(t: int) -> np.ndarray:
    return Q_DEFAULT + 0.3 * np.sin(2 * np.pi * t / 40 + np.arange(12))


def _trajectory(mode: str) -> np.ndarray:
    """Joint angles after each control step: 'servo' (training), 'exact' (the motors' float32 PD
    on unquantised commands), 'wire' (the motors on the frames)."""
    task = make_task(QUADRUPED, 1, "both", seed=3, nthread=1, noise=False)
    setup = motor_setup(QUADRUPED, task.model)
    task.reset()
    if mode != "servo":
        drive = MotorDrive(task, setup)
        drive.start()
    qs = []
    for t in range(STEPS):
        tgt = _targets(t)
        if mode == "servo":
            task._ctrl[0] = tgt
        elif mode == "exact":
            drive.bank.command[:] = np.stack([tgt, 0 * tgt, 0 * tgt + setup.kp,
                                              0 * tgt + setup.kd, 0 * tgt], 1)
        else:
            drive.command(tgt)
        task.batch.step(nstep=QUADRUPED.control_substeps)
        qs.append(task._qpos[0, setup.qadr].copy())
    return np.array(qs)


def test_training_pd_and_the_motor_controllers_pd_agree():
    servo, exact, wire = (_trajectory(m) for m in ("servo", "exact", "wire"))
    form, total = np.abs(servo - exact).max(), np.abs(servo - wire).max()
    print(f"max |dq| over {STEPS} steps: PD form {form:.4f} rad, with quantisation {total:.4f}")
    assert np.isfinite(servo).all() and np.abs(servo - servo[0]).max() > 0.1  # the legs moved
    assert 0 < form < 0.05 and 0 < total < 0.06


def test_quantised_command_changes_torque_by_at_most_the_quantisation_bound():
    rng = np.random.default_rng(0)
    r = mit.RANGES
    step = {k: (g.hi - g.lo) / ((1 << g.bits) - 1) for k, g in
            (("p", r.position), ("v", r.velocity), ("kp", r.kp), ("kd", r.kd), ("t", r.torque))}
    kp, kd = QUADRUPED.extras["kp"], QUADRUPED.extras["kd"]
    n = 400
    p_des = rng.uniform(-3, 3, n)
    p, v = p_des + rng.uniform(-0.5, 0.5, n), rng.uniform(-20, 20, n)
    bank = MotorBank([("b", 1)], np.array([1e9]))
    bank.enabled[:] = True
    worst = 0.0
    for i in range(n):
        bank.receive("b", 1, mit.pack_command(mit.MotorCommand(p_des[i], 0.0, kp, kd, 0.0)),
                     p[i:i + 1])
        got = float(bank.torque(p[i:i + 1], v[i:i + 1])[0])
        # the bank saturates at the wire's 18 N m; a clip moves no difference up
        exact = np.clip(kp * (p_des[i] - p[i]) - kd * v[i], r.torque.lo, r.torque.hi)
        bound = (step["kp"] * abs(p_des[i] - p[i]) + kp * step["p"] + step["kd"] * abs(v[i])
                 + kd * step["v"] + step["t"])
        f32 = 4 * np.finfo(np.float32).eps * (abs(kp * (p_des[i] - p[i])) + abs(kd * v[i]) + 1)
        assert abs(got - exact) <= bound + f32, (i, got, exact, bound)
        worst = max(worst, abs(got - exact) / bound)
    assert worst > 0.1  # the bound is not vacuous: quantisation does move the torque


@pytest.fixture(scope="module")
def run_and_export(quadruped_export):
    return quadruped_export


def test_torch_and_c_tiers_over_the_motor_controllers(run_and_export):
    from common.actor_file import load_actor
    from export.measure.cpolicy import CStep

    run, out = run_and_export
    mlp, meta = load_actor(run / "actor.pt")
    group, steps = meta["augmentation_group"], 40
    torch_r = fly_tier(QUADRUPED, lambda task, s: TorchJointTier(task, mlp, group, s), group, 1,
                       seed=5, episode_steps=steps)
    c_tier = CJointTier(CStep.build(out))
    c_r = fly_tier(QUADRUPED, lambda task, s: c_tier, group, 1, seed=5, episode_steps=steps,
                   shadow_mlp=mlp)
    ep_t, ep_c = torch_r.episodes[0], c_r.episodes[0]
    assert ep_t.steps == ep_c.steps == steps and c_tier.errors == 0
    assert set(ep_c.success) == set(QUADRUPED.success_metrics)
    assert ep_c.d_target <= 1e-5  # the C and torch controllers on the same measured state
    # the tiers fly the same episode: targets agree to float rounding amplified by 40 steps
    assert np.abs(ep_t.targets - ep_c.targets).max() < 1e-2
    # bus load from the frames sent: 3 enter + 3 commands and 3 replies a step on each leg bus
    assert sorted(c_r.bus_load) == sorted(QUADRUPED.extras["legs"])
    for load in c_r.bus_load.values():
        assert 0.05 < load < 0.08


def test_cli_one_line_errors(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "sim.sil", str(tmp_path / "nope")],
                          cwd=REPO, capture_output=True, text=True, timeout=300,
                          env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "no actor.pt" in proc.stderr


def test_a_system_without_joint_pd_is_refused():
    from plants.systems import get_system

    cartpole = get_system("cartpole")
    task = make_task(cartpole, 1, nthread=1)
    with pytest.raises(MotorLoopError, match="not joint PD targets"):
        motor_setup(cartpole, task.model)
