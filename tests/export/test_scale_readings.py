"""Both readings of Table 3.1's scales, rendered in numpy (training), torch (the deployable
policy) and the generated C, and carried from the run's actor file into the export."""
import json

import numpy as np
import pytest
import torch

from common.actor_file import build_mlp, load_actor, save_actor
from export.deployable import DeployablePolicy
from plants.observation import Observer
from plants.systems import get_system, scale_readings
from training.config import ConfigError, TrainConfig

# (theta_dot^2 scale, theta_dot^3 scale) of each reading, as the thesis's table prints them
WANT = {"spec": (0.0002, 0.0045), "swapped": (0.0045, 0.0002)}
SQ, CUBE = 7, 9  # their columns in the "both" observation: 5 observed, cos, sin, sq, cos^2, cube


def test_cartpole_has_both_readings():
    assert set(scale_readings("cartpole")) == set(WANT)


@pytest.mark.parametrize("reading", WANT)
def test_numpy_and_torch_observations_use_the_reading(reading):
    """theta_dot = 9 rad/s: spec 0.0002*81 = 0.0162 and 0.0045*729 = 3.2805;
    swapped 0.0045*81 = 0.3645 and 0.0002*729 = 0.1458."""
    sq, cube = WANT[reading]
    system = get_system("cartpole", reading)
    state, prev = np.array([[0.0, 0.0, 0.0, 9.0]]), np.zeros((1, 1))
    obs = Observer(system, "both")(state, prev)[0]
    assert obs[[SQ, CUBE]] == pytest.approx([sq * 81, cube * 729], rel=1e-6)
    pol = DeployablePolicy(system, "both", build_mlp([10, 1], "elu")).double()
    t_obs = pol.observation(torch.tensor(state), torch.tensor(prev))[0].numpy()
    assert t_obs[[SQ, CUBE]] == pytest.approx([sq * 81, cube * 729], rel=1e-6)


def _probe_run(run_dir, reading):
    """An actor whose action is exactly the sum of the two scaled speed terms (ELU is the
    identity for the positive values used): its output reads the scales back."""
    mlp = build_mlp([10, 2, 1], "elu")
    with torch.no_grad():
        for p in mlp.parameters():
            p.zero_()
        mlp[0].weight[0, SQ] = 1.0
        mlp[0].weight[1, CUBE] = 1.0
        mlp[2].weight[0, :] = 1.0
    run_dir.mkdir()
    save_actor(run_dir / "actor.pt", mlp, system="cartpole", augmentation_group="both",
               scale_reading=reading, activation="elu", log_std=torch.zeros(1))
    (run_dir / "config.json").write_text(json.dumps(
        {"system": "cartpole", "augmentation_group": "both", "scale_reading": reading}))
    return run_dir


@pytest.mark.parametrize("reading", WANT)
def test_exported_c_uses_the_runs_reading(tmp_path, reading):
    """theta_dot = 1 and 2 rad/s: action = s2 + s3 and 4 s2 + 8 s3, solved for the scales."""
    from export.measure.cpolicy import CPolicy
    from export.pipeline import export
    from export.sources import load_run

    run = _probe_run(tmp_path / f"probe-{reading}", reading)
    assert load_actor(run / "actor.pt")[1]["scale_reading"] == reading
    out = export(load_run(run), tmp_path / "export", cost=False)
    assert json.loads((out.out_dir / "export.json").read_text())["scale_reading"] == reading
    c = CPolicy.build(out.out_dir)
    state = np.array([[0, 0, 0, 1.0], [0, 0, 0, 2.0]], dtype=np.float32)
    rc, action = c.act(state, np.zeros((2, 1), np.float32))
    assert (rc == 0).all()
    s2, s3 = np.linalg.solve([[1, 1], [4, 8]], action[:, 0].astype(np.float64))
    assert (s2, s3) == pytest.approx(WANT[reading], rel=1e-4)
    # the SIL harness's torch tier rebuilds the same observation from the actor file
    from sim.sil.tiers import load_torch_policy

    scales = {a.name: a.scale for a in load_torch_policy(run).augmentations}
    assert (scales["theta_dot_sq"], scales["theta_dot_cubed"]) == WANT[reading]


def test_actor_files_without_a_reading_load_as_spec(tmp_path):
    """Files written before the reading was recorded were all trained with the spec scales."""
    path = tmp_path / "actor.pt"
    save_actor(path, build_mlp([10, 1], "elu"), system="cartpole", augmentation_group="both",
               activation="elu", log_std=torch.zeros(1))
    payload = torch.load(path, weights_only=True)
    del payload["scale_reading"]
    torch.save(payload, path)
    assert load_actor(path)[1]["scale_reading"] == "spec"


def test_config_records_and_checks_the_reading():
    cfg = TrainConfig(scale_reading="swapped").validate()
    assert json.loads(cfg.to_json())["scale_reading"] == "swapped"
    assert TrainConfig.from_json(cfg.to_json()).scale_reading == "swapped"
    with pytest.raises(ConfigError, match="scale_reading: unknown 'mirror'"):
        TrainConfig(scale_reading="mirror").validate()
