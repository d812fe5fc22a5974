"""A plant added from the test tree alone (tests/plants/pendulum.py and its MJCF) goes through the
batched env, a few training iterations and the export without any edit elsewhere: the
toolchain's stages take everything plant-specific from the system definition."""
from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from common.actor_file import load_actor
from export.measure.cpolicy import CPolicy
from export.deployable import DeployablePolicy
from plants.batch_env import make_task
from plants.systems import get_system
from plants.vec_env import BatchedVecEnv
from training.config import TrainConfig
from training.run import Trainer

NAME = "tests.plants.pendulum"
REPO = Path(__file__).resolve().parents[2]


def test_the_registry_finds_it_and_the_env_runs_it():
    system = get_system(NAME)
    env = BatchedVecEnv(make_task(system, 4, "both", episode_steps=5, nthread=1))
    obs = env.reset()
    assert obs.shape == (4, 2 + 1 + 2)
    for _ in range(5):
        obs, reward, done, infos = env.step(np.zeros((4, 1)))
    assert done.all() and set(env.task.pop_stats().successes) == {"upright", "still"}


def test_it_trains_a_few_iterations_and_exports_to_c_matching_torch(tmp_path):
    cfg = TrainConfig(system=NAME, name="pend", runs_dir=tmp_path, n_envs=32, n_steps=8,
                      n_minibatches=2, actor_hidden=(8,), critic_hidden=(16,),
                      max_env_steps=32 * 8 * 4, eval_every=2, eval_episodes=16,
                      screen_episodes=16, target_success=None, progress=False,
                      tensorboard=False, sim_threads=1)
    result = Trainer(cfg).run()
    run = result.run_dir
    with open(run / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4 and "eval_upright" in rows[0] and "train_still" in rows[0]
    assert rows[1]["eval_upright"] != "" and (run / "curve.png").is_file()

    out = tmp_path / "export"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run([sys.executable, "-m", "export", str(run), "--out", str(out),
                           "--no-cost", "--quiet"], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert json.loads((out / "export.json").read_text())["system"] == NAME
    mlp, meta = load_actor(run / "actor.pt")
    torch_policy = DeployablePolicy(get_system(NAME), meta["augmentation_group"], mlp)
    c = CPolicy.build(out)
    rng = np.random.default_rng(0)
    state = rng.uniform([-np.pi, -5], [np.pi, 5], (500, 2)).astype(np.float32)
    prev = rng.uniform(-1, 1, (500, 1)).astype(np.float32)
    rc, c_action = c.act(state, prev)
    t_action, _, _ = torch_policy.rollout_step(state, prev)
    assert (rc == 0).all()
    assert np.abs(c_action - t_action).max() <= 1e-5


def test_a_system_is_named_by_its_registration_not_its_own_name_field():
    """A plant whose SYSTEM says name="pendulum" is still named by the dotted path it was found
    by, so what a stage records (export.json's "system") finds the plant again downstream."""
    system = get_system("tests.plants.misnamed_pendulum")
    assert system.name == "tests.plants.misnamed_pendulum"
    assert get_system(system.name).name == system.name
    assert get_system("plants.systems.cartpole").name == "cartpole"
    assert get_system("cartpole") is get_system("cartpole")  # built-ins: the module's own SYSTEM
