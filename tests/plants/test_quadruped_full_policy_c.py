"""The whole quadruped policy in C, composed by hand from the two generated halves that exist
today: the system's controller (``controller_c``: state machine, observation assembly,
augmentations, filter, targets) and the exporter's bare network (``python -m export
--torch-module``). Over a simulated rollout with the torch actor in the loop, the C gives the
same joint targets to 1e-5 rad. (What remains for ``python -m export RUN`` is to emit this glue
itself: docs/quadruped.md, "Left to do".)"""
import subprocess

import numpy as np
import torch

from common.actor_file import build_mlp
from export.pipeline import export
from export.sources import load_torch_module
from plants.batch_env import make_task
from plants.systems.quadruped import QUADRUPED, controller_c

N_ROBOTS, N_TICKS = 4, 120
FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Werror"]

GLUE = r"""#include <stdio.h>
#include "jump.c"
#include "policy.h"
/* one tick: controller observes, the network acts, the controller turns actions into targets */
static int tick(jump_ctx_t *c, const float state[JUMP_STATE_DIM], float targets[12])
{
    float obs[JUMP_OBS_DIM], action[12];
    int rc;
    jump_observe(c, state, obs);
    rc = policy_infer(obs, action); /* 0 on error: the filter then decays to the nominal pose */
    jump_output(c, action, targets);
    return rc;
}
int main(void)
{
    jump_ctx_t c;
    float state0[JUMP_STATE_DIM], state[JUMP_STATE_DIM], targets[12];
    int n, t;
    while (fread(&n, sizeof n, 1, stdin) == 1 && fread(state0, sizeof state0, 1, stdin) == 1) {
        jump_reset(&c, state0);
        for (t = 0; t < n; ++t) {
            if (fread(state, sizeof state, 1, stdin) != 1 || tick(&c, state, targets) != 0)
                return 1;
            fwrite(targets, sizeof targets, 1, stdout);
        }
    }
    return 0;
}
"""


def test_controller_c_plus_exported_network_equals_numpy_plus_torch(tmp_path):
    torch.manual_seed(0)
    # seed 1: a robot is on the ground at the last tick (the sketch scaled by the command and
    # the wider action clip of issue 23 leave the others in the air or fallen by then)
    task = make_task(QUADRUPED, N_ROBOTS, "both", seed=1, nthread=1, noise=False)
    mlp = build_mlp([task.observer.dim, 64, 64, 12], "elu")  # the presets' actor size
    with torch.no_grad():
        mlp[-1].weight.mul_(0.1)  # actions of std ~1: some clipped, most not
    torch.save(mlp, tmp_path / "actor.pt")
    export(load_torch_module(tmp_path / "actor.pt"), tmp_path / "net", cost=False)
    h, c = controller_c("both")
    (tmp_path / "net" / "jump.h").write_text(h)
    (tmp_path / "net" / "jump.c").write_text(c)
    (tmp_path / "net" / "main.c").write_text(GLUE)
    exe = tmp_path / "policy"
    subprocess.run(["gcc", *FLAGS, "-I", str(tmp_path / "net"), str(tmp_path / "net" / "main.c"),
                    str(tmp_path / "net" / "policy.c"), "-o", str(exe)], check=True)

    task.reset()
    states, targets = [], []
    with torch.no_grad():
        for _ in range(N_TICKS):
            states.append(task.state().astype(np.float32))
            obs = task.observe()
            action = mlp(torch.as_tensor(obs)).numpy().astype(np.float64)
            task.step(action)
            targets.append(task._ctrl.copy())
    assert task.controller.on_ground.any()
    blob = b"".join(np.int32(N_TICKS).tobytes() + states[0][i].tobytes()
                    + b"".join(states[t][i].tobytes() for t in range(N_TICKS))
                    for i in range(N_ROBOTS))
    out = subprocess.run([str(exe)], input=blob, capture_output=True, check=True).stdout
    got = np.frombuffer(out, np.float32).reshape(N_ROBOTS, N_TICKS, 12)
    want = np.stack(targets, 1)
    assert np.abs(got - want).max() <= 1e-5
