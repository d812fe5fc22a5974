"""A run killed (SIGKILL) at random moments, the first before its first checkpoint, always
continues: each restart is what a user would type (``--resume`` once config.json exists), and
the finished run holds every iteration once, a loadable actor and no temporaries."""
from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from common.actor_file import load_actor

REPO = Path(__file__).resolve().parents[2]
ITERATIONS = 8
FLAGS = ["--n-envs", "16", "--n-steps", "8", "--n-minibatches", "2", "--eval-every", "3",
         "--eval-episodes", "16", "--screen-episodes", "16", "--checkpoint-every", "2",
         "--target-success", "None", "--no-progress", "--sim-threads", "1", "--no-tensorboard",
         "--episode-seconds", "0.5", "--max-env-steps", str(ITERATIONS * 128)]
SEED = int(os.environ.get("TINYPOLICY_KILL_SEED", "0"))
"""the kill moments' seed; a failure prints it (set the variable to replay one)"""


def _start(runs: Path, name: str) -> subprocess.Popen:
    d = runs / name
    args = (["--resume"] if (d / "config.json").is_file() else FLAGS)
    return subprocess.Popen([sys.executable, "-m", "training", "--runs-dir", str(runs),
                             "--name", name, *args], cwd=REPO, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)


def _rows(d: Path) -> int:
    try:
        return max(len((d / "metrics.csv").read_text().splitlines()) - 1, 0)
    except OSError:
        return 0


def _wait_then_kill(p: subprocess.Popen, ready, jitter: float) -> None:
    """Kill ``p`` once ``ready()`` holds, ``jitter`` seconds later (unless it ends first)."""
    while p.poll() is None and not ready():
        time.sleep(0.02)
    try:
        p.wait(timeout=jitter)
    except subprocess.TimeoutExpired:
        p.send_signal(signal.SIGKILL)
        p.wait()
    else:
        assert p.returncode == 0, (SEED, p.stderr.read())


@pytest.mark.slow
def test_kill_at_random_moments_then_resume(tmp_path):
    """Kill moments: while starting up; right after config.json appears (before the first
    checkpoint); then twice after a random number of metrics rows plus a random delay (mid
    rollout, mid evaluation or mid checkpoint write). Progress, not wall-clock, places them."""
    rng = random.Random(SEED)
    d = tmp_path / "killed"
    plan = [(lambda: True, rng.uniform(0.0, 0.5)),
            (lambda: (d / "config.json").is_file(), rng.uniform(0.0, 0.05))]
    for _ in range(2):
        k = rng.randint(1, ITERATIONS - 1)
        plan.append((lambda k=k: _rows(d) >= k, rng.uniform(0.0, 0.3)))
    for ready, jitter in plan:
        _wait_then_kill(_start(tmp_path, "killed"), ready, jitter)
    p = _start(tmp_path, "killed")
    _, err = p.communicate(timeout=600)
    assert p.returncode == 0, (SEED, err)
    df = pd.read_csv(d / "metrics.csv")
    assert df["iteration"].tolist() == list(range(1, ITERATIONS + 1)), SEED
    assert df["env_steps"].tolist() == [128 * i for i in range(1, ITERATIONS + 1)]
    mlp, meta = load_actor(d / "actor.pt")
    assert meta["extra"]["env_steps"] == ITERATIONS * 128
    assert not [n.name for n in d.iterdir() if ".tmp-" in n.name], SEED
