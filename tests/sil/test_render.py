"""python -m sim.render (make render RUN=...): a GIF of a run's evaluation episodes side by side,
rendered offscreen (EGL, headless); bad input is one line, rc 2, and no file."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.bad_input import assert_refused
from training.untrained_run import make_actor_run

ROOT = Path(__file__).resolve().parents[2]


def _render(*args):
    return subprocess.run([sys.executable, "-m", "sim.render", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=600,
                          env={**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": "egl"})


@pytest.fixture(scope="module")
def quad_run(tmp_path_factory):
    return make_actor_run(tmp_path_factory.mktemp("render") / "quad", "quadruped",
                          "quadruped-aug")


def test_a_gif_of_the_evaluation_episodes_side_by_side(quad_run, tmp_path):
    from PIL import Image

    out = tmp_path / "jump.gif"
    proc = _render(quad_run, "--episodes", 2, "--seconds", 0.5, "--fps", 20, "--size", 60, 80,
                   "--out", out)
    assert proc.returncode == 0, proc.stderr
    im = Image.open(out)
    assert im.size == (2 * 80, 60) and im.n_frames == 11  # 0.5 s at 20 fps, and the last state
    im.seek(0)
    first = np.asarray(im.convert("RGB")).astype(int)
    im.seek(im.n_frames - 1)
    last = np.asarray(im.convert("RGB")).astype(int)
    assert first.std() > 5  # a scene, not a blank frame
    assert np.abs(first - last).mean() > 0.5  # the robots moved


def test_bad_input_is_one_line_and_writes_nothing(quad_run, tmp_path):
    out = tmp_path / "x.gif"
    for args, words in ((["/no/such/run"], "no such run directory"),
                        ([quad_run, "--episodes", 0], "--episodes"),
                        ([quad_run, "--fps", "nan"], "--fps"),
                        ([quad_run, "--out", tmp_path / "x.mp4"], ".gif")):
        proc = _render(*args, *([] if "--out" in map(str, args) else ["--out", out]))
        assert_refused(proc.returncode, proc.stderr, words, "python -m sim.render", [out])
