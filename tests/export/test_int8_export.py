"""The pieces an int8 export adds (export/int8_export.py)."""
import numpy as np
import pytest
import torch

from export import int8_export
from export.errors import ExportError
from export.deployable import DeployablePolicy
from plants.systems import get_system

from tests.export.test_calibration import observation_width
from export.int8_cost import random_network


@pytest.fixture(scope="module")
def cartpole_int8():
    cp = get_system("cartpole")
    net = random_network([observation_width(cp, "both"), 14, cp.n_action], input_stage=False)
    q, record = int8_export.quantize_for(cp, "both", net, episodes=4)
    return cp, net, q, record


def test_calibration_is_recorded(cartpole_int8):
    _, _, q, record = cartpole_int8
    assert record["calibration"] == {"episodes": 4, "ticks": int8_export.CALIBRATION_TICKS,
                                     "samples": 4 * int8_export.CALIBRATION_TICKS, "seed": 0}
    assert len(record["lut_max_error"]) == 1 and record["lut_max_error"][0] <= \
        q.layers[0].out.scale / 2 + 1e-6


def test_the_reference_module_is_the_integer_network_inside_the_deployable_policy(cartpole_int8):
    cp, net, q, _ = cartpole_int8
    pol = DeployablePolicy(cp, "both", int8_export.Int8Reference(q))
    state = torch.tensor(np.random.default_rng(0).uniform(-1, 1, (32, cp.n_state)), dtype=torch.float32)
    prev = torch.zeros(32, cp.n_action)
    action, _ = pol(state, prev)
    obs = pol.observation(state, prev).numpy()
    np.testing.assert_array_equal(action.numpy(), np.clip(q.forward(obs), -1, 1))


def test_step_vectors_keep_clear_of_rounding_ties(cartpole_int8):
    _, _, q, _ = cartpole_int8
    s = q.input.scale
    rows = np.zeros((6, q.source.n_in), np.float32)
    rows[1, 0] = rows[3, 2] = 3.5 * s  # at a tie
    picked = int8_export.far_from_ties(q, rows, 3)
    assert list(picked) == [0, 2, 4]
    with pytest.raises(ExportError, match="clear of an int8 rounding tie"):
        int8_export.far_from_ties(q, rows, 5)


def test_a_network_without_a_plant_cannot_be_calibrated():
    net = random_network([10, 4, 1], input_stage=False)
    with pytest.raises(ExportError, match="give the system"):
        int8_export.quantize_for(None, None, net, 4)
    with pytest.raises(ExportError, match="at least 1"):
        int8_export.quantize_for(get_system("cartpole"), "both", net, 0)
