"""Calibration states come from the plant's own closed loop (export/calibration.py)."""
import numpy as np
import pytest

from export import quantize as qz
from export.calibration import rollout_observations
from export.errors import ExportError
from plants.batch_env import make_task
from plants.systems import get_system

from export.int8_cost import random_network


def observation_width(system, group):
    task = make_task(system, 1, group, seed=0, nthread=1, noise=False)
    task.reset()
    return task.observe().shape[1]


def test_cartpole_rollouts_calibrate_an_int8_network_that_tracks_on_other_rollouts():
    cp = get_system("cartpole")
    net = random_network([observation_width(cp, "both"), 14, cp.n_action], input_stage=False)
    cal = rollout_observations(cp, "both", net, n_robots=8, n_ticks=128, seed=0)
    held = rollout_observations(cp, "both", net, n_robots=8, n_ticks=128, seed=1)
    assert cal.shape == (8 * 128, net.n_in) and np.isfinite(cal).all()
    assert not np.array_equal(cal, held)  # other seeds, other episodes
    # the same seed is the same rollout (the calibration of an export is reproducible)
    np.testing.assert_array_equal(cal, rollout_observations(cp, "both", net, 8, 128, seed=0))
    qnet = qz.quantize(net, qz.calibrate(net, cal))
    torch = pytest.importorskip("torch")
    spread = float(np.ptp(net.to_torch()(torch.as_tensor(cal)).detach().numpy()))
    for states, worst in ((cal, 0.05), (held, 0.05)):
        want = net.to_torch()(torch.as_tensor(states)).detach().numpy()
        err = np.abs(qnet.forward(states) - want)
        # on its own states within int8's few percent everywhere; on other episodes the states
        # beyond the calibrated range clamp, so the bound holds for 99% of them
        assert np.quantile(err, 1.0 if states is cal else 0.99) < worst * spread


def test_a_network_of_the_wrong_width_is_refused():
    cp = get_system("cartpole")
    net = random_network([observation_width(cp, "both") + 1, 4, 1], input_stage=False)
    with pytest.raises(ExportError, match="observes"):
        rollout_observations(cp, "both", net, 2, 2)
    with pytest.raises(ExportError, match="at least one robot"):
        rollout_observations(cp, "both", net, 0, 2)
