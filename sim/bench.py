"""Environment throughput with the policy in the loop, as a ratio against raw ``mujoco.batch``
stepping of the same model (the system's physics steps per control step, from the same initial
states), measured in the same run.

    python -m sim.bench [--system cartpole] [--envs 1024] [--seconds 6] [--actor-hidden 14]

Exits 1 when the ratio misses its target (common/targets.py).
"""
from __future__ import annotations

import sys
import time

from common import cli


def build_parser() -> cli.ArgumentParser:
    p = cli.ArgumentParser(prog="python -m sim.bench", description=__doc__.split("\n")[0])
    p.add_argument("--envs", type=int, default=1024)
    p.add_argument("--seconds", type=float, default=6.0)
    p.add_argument("--system", default="cartpole", help="plant (a name or a dotted module path)")
    p.add_argument("--actor-hidden", type=int, nargs="+", default=[14])
    p.add_argument("--threads", type=int, default=0, help="MuJoCo batch threads (0: all cores)")
    return p


if __name__ == "__main__":  # --help and a bad flag answer before the heavy imports below
    build_parser().parse_args()

import mujoco  # noqa: E402
import mujoco.batch  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from common.actor_file import build_mlp  # noqa: E402
from common.targets import ENV_THROUGHPUT_MIN_RATIO  # noqa: E402
from plants.batch_env import make_task  # noqa: E402
from plants.systems import get_system  # noqa: E402
from plants.vec_env import BatchedVecEnv  # noqa: E402


def _rate(fn, seconds: float, per_call: int) -> float:
    fn()  # warm-up
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        fn()
        n += per_call
    return n / (time.perf_counter() - t0)


def measure(n_envs: int = 1024, seconds: float = 6.0, nthread: int = 0,
            system_name: str = "cartpole", actor_hidden: tuple[int, ...] = (14,),
            group: str = "both") -> dict[str, float]:
    torch.set_num_threads(1)
    system = get_system(system_name)
    env = BatchedVecEnv(make_task(system, n_envs, group, nthread=nthread))
    actor = build_mlp([env.observation_space.shape[0], *actor_hidden, system.n_action], "elu")
    obs = [env.reset()]
    task = env.task
    model = mujoco.MjModel.from_xml_path(str(system.mjcf_path))
    raw = mujoco.batch.Batch(model, n_envs, nthread)
    raw.bind("qpos")[:], raw.bind("qvel")[:] = task._qpos, task._qvel
    ctrl = raw.bind("ctrl")
    ctrl0 = np.array(task._ctrl)
    rng = np.random.default_rng(0)

    def raw_step():  # the commands the env would send, without the env's work
        ctrl[:] = ctrl0 + system.action_scale * rng.uniform(-1, 1, ctrl0.shape)
        raw.step(nstep=system.control_substeps)

    @torch.no_grad()
    def policy_step():
        action = actor(torch.as_tensor(obs[0])).numpy()
        obs[0] = env.step(action)[0]

    # interleave the two measurements so both see the same machine load
    raw_rates, env_rates = [], []
    for _ in range(3):
        raw_rates.append(_rate(raw_step, seconds / 3, n_envs))
        env_rates.append(_rate(policy_step, seconds / 3, n_envs))
    raw_rate, env_rate = float(np.median(raw_rates)), float(np.median(env_rates))
    return {"n_envs": n_envs, "raw_control_steps_per_s": raw_rate,
            "raw_physics_steps_per_s": raw_rate * system.control_substeps,
            "substeps": system.control_substeps, "system": system.name,
            "env_with_policy_steps_per_s": env_rate, "ratio": env_rate / raw_rate}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    r = measure(args.envs, args.seconds, args.threads, args.system, tuple(args.actor_hidden))
    size = "x".join(map(str, args.actor_hidden))
    print(f"## Environment throughput ({r['n_envs']} x {r['system']}, {size} actor in the loop)\n")
    print("| measurement | rate |\n|---|---|")
    print(f"| raw mujoco.batch, {r['substeps']} physics steps per control step | {r['raw_control_steps_per_s']:,.0f} control steps/s "
          f"({r['raw_physics_steps_per_s']:,.0f} physics steps/s) |")
    print(f"| VecEnv + observation/reward/reset + torch actor | {r['env_with_policy_steps_per_s']:,.0f} control steps/s |")
    ok = r["ratio"] >= ENV_THROUGHPUT_MIN_RATIO
    print(f"| **ratio** (target >= {ENV_THROUGHPUT_MIN_RATIO}) | **{r['ratio']:.2f}** "
          f"{'OK' if ok else 'NOT OK'} |")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
