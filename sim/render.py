"""An animation of a run's deterministic evaluation episodes, side by side, with MuJoCo's
offscreen renderer (headless: EGL, Mesa's software driver where there is no GPU):

    python -m sim.render runs/<name> [--episodes 3] [--seconds S] [--fps 20] [--out FILE.gif]

The episodes are the evaluation's (fresh initial states of ``--seed``, the actor's mean action,
observation noise on), so what the animation shows is what the success rates count. Written
atomically as a GIF (Pillow), default ``build/render/<run>.gif``.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # read when mujoco is first imported: set it first

import numpy as np  # noqa: E402

from common import cli  # noqa: E402
from common.atomic import atomic_path  # noqa: E402

PROG = "python -m sim.render"
MAX_EPISODES = 8
MAX_FRAMES = 2000


class RenderError(cli.UserError, RuntimeError):
    """A request that cannot be rendered (no offscreen GL, nothing to draw)."""


def frames(run_dir: Path, episodes: int, seconds: float | None, fps: float, seed: int,
           size: tuple[int, int]) -> tuple[list[np.ndarray], float]:
    """(RGB frames (height, episodes x width, 3), seconds of simulated time between them):
    every episode stepped by the run's policy, a frame every whole number of control steps
    nearest 1 / fps s, a camera following each robot's base."""
    import mujoco

    from plants.batch_env import make_task
    from training.evaluate import load_run_policy, mlp_policy

    run = load_run_policy(run_dir)
    dt = run.system.control_dt()
    steps = run.episode_steps if seconds is None else max(1, int(round(seconds / dt)))
    every = max(1, int(round(1.0 / (fps * dt))))
    if steps // every > MAX_FRAMES:
        raise RenderError(f"{steps // every} frames over the limit of {MAX_FRAMES}: "
                          f"fewer --seconds or a lower --fps")
    task = make_task(run.system, episodes, run.group, steps, run.task, seed=seed, nthread=1)
    task.reset()
    policy = mlp_policy(run.mlp, run.system.action_bound)
    model, data = task.model, mujoco.MjData(task.model)
    height, width = size
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as exc:  # no EGL/OSMesa: mujoco raises several types
        raise RenderError(f"no offscreen OpenGL (MUJOCO_GL={os.environ.get('MUJOCO_GL')}: "
                          f"{cli.one_line(exc)}); install the EGL packages of "
                          f".ci/apt-packages.txt") from None
    camera = mujoco.MjvCamera()  # follows the base across the floor at the height it started
    camera.distance, camera.elevation, camera.azimuth = 3.0 * model.stat.extent, -10.0, 90.0
    out: list[np.ndarray] = []  # from, not up and down: the floor stays put, a jump's height shows
    heights: list[float] = []
    try:
        for t in range(steps):  # a terminated episode is drawn on, as the evaluation steps it
            if t % every == 0:
                out.append(_frame(renderer, camera, model, data, task, heights))
            task.step(policy(task.observe()))
        out.append(_frame(renderer, camera, model, data, task, heights))
    finally:
        renderer.close()
    return out, every * dt


def _frame(renderer, camera, model, data, task, heights: list[float]) -> np.ndarray:
    """One frame of every episode; ``heights`` keeps each base's first height (the camera's)."""
    import mujoco

    tiles = []
    for i in range(task.n_envs):
        data.qpos[:], data.qvel[:] = task._qpos[i], task._qvel[i]
        mujoco.mj_forward(model, data)
        if len(heights) <= i:
            heights.append(float(data.xpos[1, 2]))  # body 1: the base (cartpole: the cart)
        camera.lookat[:] = data.xpos[1, 0], data.xpos[1, 1], heights[i]
        renderer.update_scene(data, camera)
        tiles.append(renderer.render().copy())
    return np.concatenate(tiles, axis=1)


def write_gif(path: Path, images: list[np.ndarray], interval_s: float) -> None:
    """Frames shown ``interval_s`` apart: the animation runs in real time."""
    from PIL import Image

    if not images:
        raise RenderError("no frames to write")
    pics = [Image.fromarray(im) for im in images]
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        pics[0].save(tmp, format="GIF", save_all=True, append_images=pics[1:],
                     duration=int(round(1000 * interval_s)), loop=0)


def _main(argv: list[str]) -> int:
    from common.run_name import run_dir_arg

    p = cli.ArgumentParser(prog=PROG, description=__doc__.split("\n")[0])
    p.add_argument("run", type=run_dir_arg, help="run directory (config.json, actor.pt)")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--seconds", type=float, default=None,
                   help="simulated seconds per episode (default: the run's episode length)")
    p.add_argument("--fps", type=float, default=20.0)
    p.add_argument("--seed", type=int, default=12345, help="the evaluation's initial states")
    p.add_argument("--size", type=int, nargs=2, default=(240, 320), metavar=("H", "W"))
    p.add_argument("--out", type=Path, default=None, help="GIF (default build/render/<run>.gif)")
    p.add_argument(cli.DEBUG_FLAG, action="store_true", help=cli.DEBUG_HELP)
    a = p.parse_args(argv)
    if not 1 <= a.episodes <= MAX_EPISODES:
        raise RenderError(f"--episodes must be from 1 to {MAX_EPISODES}, got {a.episodes}")
    if not (np.isfinite(a.fps) and 0 < a.fps <= 100):
        raise RenderError(f"--fps must be in (0, 100], got {a.fps}")
    if a.seconds is not None and not (np.isfinite(a.seconds) and a.seconds > 0):
        raise RenderError(f"--seconds must be a positive number, got {a.seconds}")
    if not all(16 <= s <= 1080 for s in a.size):
        raise RenderError(f"--size: each of H and W must be from 16 to 1080 pixels, got {a.size}")
    out = a.out or Path("build/render") / f"{a.run.resolve().name}.gif"
    if out.suffix.lower() != ".gif":
        raise RenderError(f"--out: {out} is not a .gif file")
    images, interval = frames(a.run, a.episodes, a.seconds, a.fps, a.seed, tuple(a.size))
    write_gif(out, images, interval)
    print(f"{out}: {len(images)} frames of {a.episodes} episodes, {1 / interval:.3g} fps, "
          f"real time")
    return 0


def main(argv: list[str] | None = None) -> int:
    return cli.run(PROG, _main, argv)


if __name__ == "__main__":
    sys.exit(main())
