"""Model-based reference controller for the cart-pole: energy pumping with cart regulation
(SPEC.md eq. 2.2) away from upright, a discrete LQR near it. Evaluated with the same success
metrics and observation noise as the policies: the environment's sanity check and the
baseline to compare against.

    python -m plants.reference_controller [--episodes 1000] [--seed 12345] [--search]

It reads only the noisy measured state [x, θ, ẋ, θ̇] and is vectorised over environments.

Swing-up: eq. 2.2 in the centre-of-mass frame
---------------------------------------------
Eq. 2.2 is u = (k_e/2)·θ̇³·cos θ + k_e·θ̇·cos²θ − k_e·θ̇·cos θ − k_p·x − k_d·ẋ, that is
u = k_e·E·θ̇·cos θ − k_p·x − k_d·ẋ with the unit-parameter energy E = ½θ̇² + cos θ − 1. Here:

* **E is the energy in the centre-of-mass frame**, normalised by m_p·g·l (−2 hanging, 0 upright):

      Ẽ = (l / 2g)·(1 − (m_p/M)·cos²θ)·θ̇² + cos θ − 1,   M = m_c + m_p.

  It is the total energy minus the kinetic energy p²/2M of the horizontal momentum
  p = M·ẋ − m_p·l·cos θ·θ̇. Because ṗ = u, its rate is exactly
  dẼ/dt = u·θ̇·cos θ / (M·g): the *force itself* (not the cart acceleration) times
  θ̇·cos θ, whatever the pole's reaction on the cart. The pole-frame energy
  ½·m_p·l²·θ̇² + m_p·g·l·(cos θ − 1) of the earlier version has rate m_p·l·θ̇·cos θ·ẍ instead, and
  with ±4 N the pole's reaction (m_p·l·θ̇², tens of N at the 6–11 rad/s of a large swing)
  dominates ẍ: pumping it stalled around Ẽ ≈ −0.85 (3–6% success). Near upright the level
  set Ẽ = 0 is, to first order, the pair of lines θ̇ = ±ω·θ (ω² = g·M/(m_c·l)), the pole's
  stable and unstable manifolds: a pole rising with Ẽ = 0 arrives on the stable one,
  z = θ̇ + ω·θ = 0, the middle of the LQR's catch band.
* **Pumping law**: u_pump = sat(k_e·(Ẽ* − Ẽ)·θ̇·cos θ) with Ẽ* = target_energy = 0. Expanded,
  with Ẽ* = 0, it is −k_e·[(l/2g)·θ̇³·cos θ − (l·m_p/2gM)·θ̇³·cos³θ + θ̇·cos²θ − θ̇·cos θ]:
  eq. 2.2's three terms with l/g in place of the unit parameters, the opposite sign (our
  θ = 0 upright convention with the mass at x − l·sin θ, where a force along θ̇·cos θ pumps
  energy in) and one more term from the centre-of-mass frame. The gain is high (50 N·s/rad),
  so far from the target it is bang-bang ±4 N along sign(θ̇·cos θ), the fastest pumping there
  is; within a few hundredths of the target it is a gentle proportional law.
* **Cart regulation** is PD on the centre of mass x_cm = x − (m_p/M)·l·sin θ (with
  ẋ_cm = p/M), a pure double integrator M·ẍ_cm = u that the pole's swinging does not
  disturb. It is added *after* the pump has been saturated: u = sat(sat(u_pump) − k_p·x_cm −
  k_d·ẋ_cm). Where it agrees with a saturated pump it has no effect and where it opposes it
  trims that half-swing's push, so it biases the mean force towards the centre without
  stopping the pumping (without the inner saturation: 88% success instead of 99%).

Catch and hold: the LQR of the dynamics linearised at upright (zero-order hold, 60 Hz, weights
q on [x, θ, ẋ, θ̇] and r), saturated at ±4 N, takes over where |θ| < switch_angle and the
unstable mode z = θ̇ + ω·θ is within |z| < catch_rate (outside that band it outruns ±4 N);
its x weight centres the cart once the pole is held.

Gain search (200 episodes per point, search seeds 777–779, not the reporting seed 12345; the
grid is ``--search``): k_e ∈ {10, 25, 50, 100} × k_p ∈ {0.3, 0.6, 1.0} × k_d ∈ {0.5, 1, 2},
with the PD on the centre of mass (the default) or, for comparison, on the cart itself.
Every centre-of-mass point reached ≥ 94.5% pole-stable and 14 of its 36 reached 99.5% (one
failure in 200, a rail termination), all with cart centred 99.5%. With the PD on the cart
itself, 8 points reached 99.5% pole-stable but cart centred only 95–99%, and k_d = 2 (or
k_e = 10 with k_d ≥ 1) stalled the pumping (4–29%). k_e = 50, k_p = k_d = 1 is inside the
plateau (k_d = 0.5 and 2 and k_e = 25 around it also at 99.5%; k_e = 100: 98.5%). Then, one
at a time on 400 episodes: catch_rate ∈ {0.6, 0.9, 1.2, 1.6, 2.0} (0.6 leaves the cart
off-centre: 94% centred), switch_angle ∈ {0.3, 0.45, 0.6}, target energy ±0.02, q and r: all
within one episode in 400 of the defaults, except a heavier cart weight q = (5, 20, 2, 1) or
r = 0.2 (98.5–98.8%, more rail terminations). The remaining failures are rail terminations of
episodes that start nearly upright close to a rail, leaning outward: catching them drives the
cart past 3 m.
"""
from __future__ import annotations

import itertools
import sys
from dataclasses import dataclass, replace

from common import cli

PROG = "plants.reference_controller"


def build_parser() -> cli.ArgumentParser:
    p = cli.ArgumentParser(prog="python -m plants.reference_controller", name=PROG,
                           description="evaluate the energy-pumping + LQR reference controller")
    p.add_argument("--episodes", type=int, default=None,
                   help="episodes to evaluate (default 1000; 200 per grid point with --search)")
    p.add_argument("--seed", type=int, default=None, help="default 12345 (777 with --search)")
    p.add_argument("--search", action="store_true", help="run the docstring's gain grid")
    return p


if __name__ == "__main__":  # --help and a bad flag answer before the heavy imports below
    build_parser().parse_args()

import numpy as np  # noqa: E402

from common.memory import check_request  # noqa: E402
from plants.system import wrap_angle  # noqa: E402
from plants.systems import cartpole as cp  # noqa: E402

TOTAL_MASS = cp.M_CART + cp.M_POLE
OMEGA = float(np.sqrt(cp.GRAVITY * TOTAL_MASS / (cp.M_CART * cp.POLE_LENGTH)))
"""rate of the pole's unstable mode at upright, rad/s (also the slope of the Ẽ = 0 manifold)"""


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


def com_frame_energy(th: np.ndarray, thd: np.ndarray) -> np.ndarray:
    """Ẽ: energy in the centre-of-mass frame over m_p·g·l; −2 hanging at rest, 0 upright at rest.
    dẼ/dt = u·θ̇·cos θ / (M·g) exactly, for any motion of the cart."""
    m, l, g = cp.M_POLE, cp.POLE_LENGTH, cp.GRAVITY
    c = np.cos(th)
    return l / (2 * g) * (1.0 - m / TOTAL_MASS * c**2) * thd**2 + c - 1.0


@dataclass(frozen=True)
class EnergyLqrController:
    """Vectorised: measured state (n, 4) -> force (n,) in N, |force| ≤ 4 N."""

    k_energy: float = 50.0
    """gain of eq. 2.2's pumping term, N·s/rad (Ẽ is dimensionless); high: bang-bang far
    from the target energy, proportional within |Ẽ − Ẽ*| ≲ 4 N / (k_e·|θ̇ cos θ|)"""
    target_energy: float = 0.0
    """Ẽ*, the target of the pumping (0: upright at rest in the centre-of-mass frame)"""
    k_p: float = 1.0
    """centre-of-mass position gain during pumping, N/m"""
    k_d: float = 1.0
    """centre-of-mass velocity gain during pumping, N·s/m"""
    switch_angle: float = 0.45
    """|θ| below which the LQR may take over, rad"""
    catch_rate: float = 1.2
    """the LQR takes over only where |z| = |θ̇ + ω θ| < catch_rate (rad/s),
    ω² = g (m_c + m_p) / (m_c l): in the linearisation ż = ω z + u / (m_c l), so beyond |z| = 4 N / (m_c l ω) ≈ 1.28 rad/s the
    unstable mode outruns ±4 N and switching there only wastes the swing"""
    q: tuple[float, float, float, float] = (1.0, 20.0, 1.0, 1.0)
    r: float = 0.5

    def gain(self, dt: float) -> np.ndarray:
        a, b = linearised_upright(dt)
        return dlqr(a, b, np.diag(self.q), np.array([[self.r]]))

    def pump(self, state: np.ndarray) -> np.ndarray:
        """Swing-up force: saturated eq. 2.2 energy pump plus centre-of-mass PD, (n,) in N."""
        x, th, xd, thd = state.T
        th = wrap_angle(th)
        lim = cp.FORCE_LIMIT
        energy = com_frame_energy(th, thd)
        u_pump = self.k_energy * (self.target_energy - energy) * thd * np.cos(th)
        u_pump = np.clip(u_pump, -lim, lim)
        lever = cp.M_POLE / TOTAL_MASS * cp.POLE_LENGTH
        x_cm = x - lever * np.sin(th)
        xd_cm = xd - lever * np.cos(th) * thd
        return np.clip(u_pump - self.k_p * x_cm - self.k_d * xd_cm, -lim, lim)

    def in_catch_band(self, state: np.ndarray) -> np.ndarray:
        th, thd = wrap_angle(state[:, 1]), state[:, 3]
        return (np.abs(th) < self.switch_angle) & (np.abs(thd + OMEGA * th) < self.catch_rate)

    def __call__(self, state: np.ndarray, gain: np.ndarray) -> np.ndarray:
        s = np.array(state, dtype=np.float64)
        s[:, 1] = wrap_angle(s[:, 1])
        u_lqr = -(s @ gain.T)[:, 0]
        u = np.where(self.in_catch_band(s), u_lqr, self.pump(s))
        return np.clip(u, -cp.FORCE_LIMIT, cp.FORCE_LIMIT)


def evaluate_controller(ctrl: EnergyLqrController, episodes: int = 1000, seed: int = 12345,
                        episode_seconds: float = cp.EPISODE_SECONDS, noise: bool = True,
                        initial_state: np.ndarray | None = None, trace: bool = False):
    """Same protocol as training.evaluate: fresh initial states (or ``initial_state``), success
    at time-out, terminated episodes fail. The controller reads the measured state with the
    observation noise of SPEC.md (``noise=False``: the true state). With ``trace`` also returns
    the forces applied, (steps, episodes)."""
    from plants.batch_env import BatchedTask
    from plants.results import EvalResult

    system = cp.CARTPOLE
    sim = BatchedTask(system, episodes, "none", int(round(episode_seconds / system.control_dt())),
                      seed=seed)
    sim.reset(initial_state=initial_state)
    gain = ctrl.gain(system.control_dt())
    failed = np.zeros(episodes, dtype=bool)
    forces = []
    state = sim.state()
    for _ in range(sim.episode_steps):
        noisy = state
        if noise:
            noisy = state + sim.rng.uniform(-1, 1, state.shape) * system.obs_noise[:4]
        u = ctrl(noisy, gain)
        if trace:
            forces.append(u)
        _, terminated, _, state = sim.step(u[:, None] / cp.FORCE_LIMIT)
        failed |= terminated
    ok = {k: v & ~failed for k, v in system.success(np.nan_to_num(state)).items()}
    res = EvalResult(episodes, int(failed.sum()), {k: float(v.mean()) for k, v in ok.items()}, 0.0)
    return (res, np.array(forces)) if trace else res


SEARCH_GRID = {"k_energy": (10.0, 25.0, 50.0, 100.0), "k_p": (0.3, 0.6, 1.0),
               "k_d": (0.5, 1.0, 2.0)}


def search(episodes: int = 200, seed: int = 777) -> list[tuple[EnergyLqrController, object]]:
    """The docstring's gain grid, best first (pole stable, then cart centred)."""
    out = []
    for values in itertools.product(*SEARCH_GRID.values()):
        ctrl = replace(EnergyLqrController(), **dict(zip(SEARCH_GRID, values)))
        res = evaluate_controller(ctrl, episodes, seed)
        print(f"{dict(zip(SEARCH_GRID, values))} pole_stable {res.rates['pole_stable']:.3f} "
              f"cart_centered {res.rates['cart_centered']:.3f}", flush=True)
        out.append((ctrl, res))
    return sorted(out, key=lambda cr: (-cr[1].rates["pole_stable"], -cr[1].rates["cart_centered"]))


def main(argv: list[str] | None = None) -> int:
    return cli.run(PROG, _main, argv)


def _main(argv: list[str]) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    if args.episodes is not None and args.episodes < 1:
        p.error(f"--episodes {args.episodes}: must be at least 1")
    if args.episodes is not None:  # one simulation each, all at once
        from plants.batch_env import ENV_BYTES

        check_request(f"--episodes {args.episodes}", args.episodes * ENV_BYTES)
    if args.search:
        episodes = args.episodes or 200
        best = search(episodes, 777 if args.seed is None else args.seed)
        ctrl, res = best[0]
        ties = sum(r.rates == res.rates for _, r in best)
        print(f"best of the grid on {episodes} episodes ({ties} points tie; the defaults were "
              f"chosen inside the plateau, see the module docstring): {ctrl}")
        print(res.table())
        return 0
    episodes = args.episodes or 1000
    ctrl = EnergyLqrController()
    res = evaluate_controller(ctrl, episodes, 12345 if args.seed is None else args.seed)
    print(f"reference controller {ctrl} on {episodes} episodes of {cp.EPISODE_SECONDS:.0f} s")
    print(res.table())
    return 0


if __name__ == "__main__":
    sys.exit(main())
