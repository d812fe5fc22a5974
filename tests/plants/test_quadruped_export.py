"""`python -m export RUN` on a quadruped run: the bare network, the system's controller and the
generated step that chains them compile warning-free for the host (gcc, clang) and the
Cortex-M4F, and the step's joint targets equal the numpy controller with the torch actor over a
simulated rollout to 1e-5 rad."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

from common.actor_file import load_actor
from plants.batch_env import make_task
from plants.systems import get_system

from tests.tiny_runs import tiny_quadruped_run

REPO = Path(__file__).resolve().parents[2]
FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Werror"]
M4F = ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16", "-Wdouble-promotion"]
N_ROBOTS, N_TICKS = 4, 100
MAIN = r"""#include <stdio.h>
#include "policy_step.h"
int main(void)
{
    policy_ctl_ctx_t c;
    float state0[POLICY_CTL_STATE_DIM], state[POLICY_CTL_STATE_DIM], out[POLICY_CTL_OUT_DIM];
    int n, t;
    while (fread(&n, sizeof n, 1, stdin) == 1 && fread(state0, sizeof state0, 1, stdin) == 1) {
        policy_step_reset(&c, state0);
        for (t = 0; t < n; ++t) {
            if (fread(state, sizeof state, 1, stdin) != 1 || policy_step(&c, state, out) != 0)
                return 1;
            fwrite(out, sizeof out, 1, stdout);
        }
    }
    return 0;
}
"""


def test_export_of_a_quadruped_run_matches_the_controller_and_torch(tmp_path):
    run = tiny_quadruped_run(tmp_path)
    out = tmp_path / "export"
    proc = subprocess.run([sys.executable, "-m", "export", str(run), "--out", str(out),
                           "--no-cost", "--quiet"], cwd=REPO, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=600)
    assert proc.returncode == 0, proc.stderr
    manifest = json.loads((out / "export.json").read_text())
    assert manifest["controller"] and manifest["system"] == "quadruped"
    # the preset normalises observations: its statistics are folded into the C's input stage
    assert "running observation normalisation" in manifest["input_stage"]
    srcs = [str(out / f) for f in ("policy.c", "policy_ctl.c", "policy_step.c")]
    for cc, extra in (("clang", []), ("arm-none-eabi-gcc", M4F)):
        for src in srcs:
            subprocess.run([cc, *FLAGS, *extra, "-I", str(out), "-c", src, "-o",
                            str(tmp_path / "x.o")], check=True)
    (out / "main.c").write_text(MAIN)
    exe = tmp_path / "step"
    subprocess.run(["gcc", *FLAGS, "-I", str(out), str(out / "main.c"), *srcs, "-o", str(exe)],
                   check=True)  # no libm: the runtime's math only

    mlp, meta = load_actor(run / "actor.pt")
    task = make_task(get_system("quadruped"), N_ROBOTS, meta["augmentation_group"], seed=3,
                     nthread=1, noise=False)
    task.reset()
    states, targets = [], []
    with torch.no_grad():
        for _ in range(N_TICKS):
            states.append(task.state().astype(np.float32))
            action = mlp(torch.as_tensor(task.observe())).numpy().astype(np.float64)
            task.step(action)
            targets.append(task._ctrl.copy())
    blob = b"".join(np.int32(N_TICKS).tobytes() + states[0][i].tobytes()
                    + b"".join(states[t][i].tobytes() for t in range(N_TICKS))
                    for i in range(N_ROBOTS))
    res = subprocess.run([str(exe)], input=blob, capture_output=True, check=True).stdout
    got = np.frombuffer(res, np.float32).reshape(N_ROBOTS, N_TICKS, 12)
    assert np.abs(got - np.stack(targets, 1)).max() <= 1e-5
