"""Model-based reference controller for the cart-pole: energy pumping with PD cart regulation
(SPEC.md eq. 2.2) away from upright, a discrete LQR near it. Evaluated with the same success
metrics as the policies: the environment's sanity check and the baseline to compare against.

    python -m sim.reference_controller [--episodes 1000]

Eq. 2.2 is the energy law u = k_e·E·θ̇·cos θ − k_p·x − k_d·ẋ for unit parameters with
E = ½θ̇² + cos θ − 1; here it is written with the plant's masses and length, as a desired cart
acceleration (dE/dt = m_p·l·θ̇·cos θ·ẍ, so ẍ ∝ −E·θ̇·cos θ pumps energy in), mapped to force
through the exact inverse dynamics and saturated at ±4 N.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass

import numpy as np

from sim.system import wrap_angle
from sim.systems import cartpole as cp


def linearised_upright(dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation of the dynamics linearised at upright rest."""
    eps = 1e-6
    f0 = cp.analytic_accelerations(np.zeros((1, 4)), np.zeros(1))[0]
    a = np.zeros((4, 4))
    a[0, 2] = a[1, 3] = 1.0
    for j in range(4):
        s = np.zeros((1, 4))
        s[0, j] = eps
        a[2:, j] = (cp.analytic_accelerations(s, np.zeros(1))[0] - f0) / eps
    b = np.zeros((4, 1))
    b[2:, 0] = (cp.analytic_accelerations(np.zeros((1, 4)), np.full(1, eps))[0] - f0) / eps
    n = 64  # (I + A dt/n)^n converges to expm(A dt); plenty at dt = 1/60
    ad = np.linalg.matrix_power(np.eye(4) + a * dt / n, n)
    bd = sum(np.linalg.matrix_power(np.eye(4) + a * dt / n, k) for k in range(n)) @ b * dt / n
    return ad, bd


def dlqr(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, iters: int = 5000) -> np.ndarray:
    """Gain K of u = −K s from the discrete Riccati equation, by fixed-point iteration."""
    p = q.copy()
    for _ in range(iters):
        k = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
        p_next = q + a.T @ p @ (a - b @ k)
        if np.max(np.abs(p_next - p)) < 1e-10:
            p = p_next
            break
        p = p_next
    return np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)


@dataclass(frozen=True)
class EnergyLqrController:
    """Vectorised: state (n, 4) -> force (n,) in N."""

    k_energy: float = 6.0
    """gain of the energy-pumping acceleration, 1/(J s)"""
    k_p: float = 0.6
    """cart position gain during pumping, 1/s^2"""
    k_d: float = 1.0
    """cart velocity gain during pumping, 1/s"""
    switch_angle: float = 0.45
    """|θ| below which the LQR takes over, rad"""
    q: tuple[float, float, float, float] = (1.0, 20.0, 1.0, 1.0)
    r: float = 0.5

    def gain(self, dt: float) -> np.ndarray:
        a, b = linearised_upright(dt)
        return dlqr(a, b, np.diag(self.q), np.array([[self.r]]))

    def __call__(self, state: np.ndarray, gain: np.ndarray) -> np.ndarray:
        x, th, xd, thd = state.T
        th = wrap_angle(th)
        m, l, g = cp.M_POLE, cp.POLE_LENGTH, cp.GRAVITY
        energy = 0.5 * m * l**2 * thd**2 + m * g * l * (np.cos(th) - 1.0)
        acc = -self.k_energy * energy * thd * np.cos(th) - self.k_p * x - self.k_d * xd
        s, c = np.sin(th), np.cos(th)
        u_pump = (cp.M_CART + m * s**2) * acc - m * g * s * c + m * l * thd**2 * s
        u_lqr = -(np.stack([x, th, xd, thd], axis=1) @ gain.T)[:, 0]
        near = (np.abs(th) < self.switch_angle) & (np.abs(thd) < 4.0)
        return np.clip(np.where(near, u_lqr, u_pump), -cp.FORCE_LIMIT, cp.FORCE_LIMIT)


def evaluate_controller(ctrl: EnergyLqrController, episodes: int = 1000, seed: int = 12345,
                        episode_seconds: float = cp.EPISODE_SECONDS):
    """Same protocol as training.evaluate: fresh initial states, success at time-out.
    The controller reads the measured state with the observation noise of SPEC.md."""
    from sim.batch_env import BatchedTask
    from training.evaluate import EvalResult

    system = cp.CARTPOLE
    sim = BatchedTask(system, episodes, "none", int(round(episode_seconds / system.control_dt())),
                      seed=seed)
    sim.reset()
    gain = ctrl.gain(system.control_dt())
    failed = np.zeros(episodes, dtype=bool)
    state = sim.state()
    for _ in range(sim.episode_steps):
        noisy = state + sim.rng.uniform(-1, 1, state.shape) * system.obs_noise[:4]
        _, terminated, _, state = sim.step(ctrl(noisy, gain)[:, None] / cp.FORCE_LIMIT)
        failed |= terminated
    ok = {k: v & ~failed for k, v in system.success(state).items()}
    return EvalResult(episodes, int(failed.sum()), {k: float(v.mean()) for k, v in ok.items()}, 0.0)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sim.reference_controller",
                                description="evaluate the energy-pumping + LQR reference controller")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seed", type=int, default=12345)
    args = p.parse_args(argv)
    ctrl = EnergyLqrController()
    res = evaluate_controller(ctrl, args.episodes, args.seed)
    print(f"reference controller {ctrl} on {args.episodes} episodes of {cp.EPISODE_SECONDS:.0f} s")
    print(res.table())
    return 0


if __name__ == "__main__":
    sys.exit(main())
