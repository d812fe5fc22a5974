"""The static force estimate is bounded (issue 23): its scaled inputs stay below
GRF_MAX^2 x 1e-3 for every joint angle and torque (stretched legs, det J = 0, included) and over
closed-loop rollouts, where the unbounded estimate (divided by det(J)^2 + 1e-8) exceeds that
bound many times over. numpy, torch and C render the one sympy expression (their agreement:
test_quadruped_augment.py, test_quadruped_controller_c.py)."""
import numpy as np
import torch

from plants.augment import Augmentation, numpy_function, select, torch_function
from plants.batch_env import make_task
from plants.legged import jacobian, site_position, static_force_sq
from plants.systems.quadruped import (ACTION_BOUND, AUG_INPUT_NAMES, AUG_SYMBOLS, GRF_MAX, JOINTS,
                                      LEGS, MJCF, Q0, Q_DEFAULT, QP0, QUADRUPED, TAU0)

BOTH = select(QUADRUPED.augmentations, QUADRUPED.augmentation_groups, "both")
GRF = [k for k, a in enumerate(BOTH) if a.name.startswith("grf_sq")]
BOUND = GRF_MAX ** 2 * 1e-3
SCALED = numpy_function(AUG_SYMBOLS, BOTH)


def _unbounded():
    """The estimate as it was before the bound, for the same legs (to show the bound bites)."""
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(MJCF))
    q, tau = AUG_SYMBOLS[Q0:Q0 + 12], AUG_SYMBOLS[TAU0:TAU0 + 12]
    augs = []
    for i, leg in enumerate(LEGS):
        pos = site_position(model, f"{leg}_foot", "base", dict(zip(JOINTS[3 * i:3 * i + 3],
                                                                    q[3 * i:3 * i + 3])))
        augs.append(Augmentation(f"grf_raw_{leg}", static_force_sq(
            jacobian(pos, q[3 * i:3 * i + 3]), tau[3 * i:3 * i + 3]), 1e-3))
    return numpy_function(AUG_SYMBOLS, augs)


def _random_inputs(rng, n):
    """Joint angles over +-pi around the default pose, a quarter of the knees stretched (0 rad:
    det J = 0), torques up to 3x the motors' 28 N m (a garbled reply), q_prev nearby."""
    x = np.zeros((n, len(AUG_INPUT_NAMES)))
    x[:, Q0:Q0 + 12] = Q_DEFAULT + rng.uniform(-np.pi, np.pi, (n, 12))
    knees = rng.random((n, 4)) < 0.25
    x[:, Q0 + 2:Q0 + 12:3][knees] = 0.0
    x[:, QP0:QP0 + 12] = x[:, Q0:Q0 + 12] + rng.normal(0, 0.05, (n, 12))
    x[:, TAU0:TAU0 + 12] = rng.uniform(-84, 84, (n, 12))
    return x


def test_force_inputs_are_bounded_over_random_states_where_the_unbounded_ones_blow_up():
    x = _random_inputs(np.random.default_rng(5), 20000)
    got = SCALED(x)[:, GRF]
    assert np.isfinite(got).all() and (got >= 0).all() and got.max() < BOUND
    assert _unbounded()(x).max() > 100 * BOUND  # the plain estimate: what the bound removes
    t = torch_function(AUG_SYMBOLS, BOTH)(torch.as_tensor(x))[:, GRF].numpy()
    assert t.max() < BOUND and np.allclose(t, got, rtol=1e-9, atol=1e-9)


def test_force_inputs_are_bounded_over_closed_loop_rollouts_with_actions_up_to_the_clip():
    task = make_task(QUADRUPED, 64, "both", seed=2, nthread=1, noise=True)
    task.reset()
    rng = np.random.default_rng(0)
    grf = []
    for _ in range(150):
        grf.append(task.observe()[:, 85:][:, GRF])
        _, term, trunc, _ = task.step(rng.uniform(-ACTION_BOUND, ACTION_BOUND, (64, 12)))
        done = np.flatnonzero(term | trunc)
        if len(done):
            task.reset(done)
    grf = np.concatenate(grf)
    assert np.isfinite(grf).all() and grf.max() < BOUND
    assert grf.max() > 0.05 * BOUND  # the rollouts do load the legs
