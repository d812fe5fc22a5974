"""rsl_rl checkpoints and TorchScript policies, and plain nn.Sequential, against the library's
own deterministic action to 1e-5, observation normalisers included.

4.x/5.x: built by the real library (rsl-rl-lib 5.5.2, the `test` extra): MLPModel with its
EmpiricalNormalization, saved by rsl_rl's PPO.save as OnPolicyRunner.save does, and exported
to TorchScript with as_jit() + torch.jit.script as export_policy_to_jit does. 1.x-3.x cannot
be installed beside it (they pull torchvision, a second torch): their checkpoints are rebuilt
here in their exact key layout (actor.<i> of an nn.Sequential, std, actor_obs_normalizer.* in
3.x, obs_norm_state_dict in 2.x) around the same EmpiricalNormalization class (its buffers and
eps are the same in every release).
"""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from export.network import ExportError
from export.sources import load_rsl_rl, load_torch_module, load_torchscript

rsl_rl = pytest.importorskip("rsl_rl", reason="rsl-rl-lib: pip install -e '.[test]'")
from rsl_rl.modules import EmpiricalNormalization  # noqa: E402

TOL = 1e-5
N_OBS, N_ACT = 11, 3


def _normalizer(seed: int) -> EmpiricalNormalization:
    """Statistics learnt by the library's own update() from data far from (0, 1)."""
    norm = EmpiricalNormalization(N_OBS)
    rng = np.random.default_rng(seed)
    data = rng.normal(rng.uniform(-3, 3, N_OBS), rng.uniform(0.05, 5, N_OBS), (4096, N_OBS))
    norm.train()
    norm.update(torch.tensor(data, dtype=torch.float32))
    return norm.eval()


def _observations(norm: EmpiricalNormalization | None, n=2000, seed=3) -> torch.Tensor:
    x = torch.randn(n, N_OBS, generator=torch.Generator().manual_seed(seed)) * 2
    return x if norm is None else x * norm.std + norm.mean


def _mlp(seed: int) -> nn.Sequential:
    """rsl_rl's actor shape (ELU between Linear layers), weights large enough to reach both
    ELU branches."""
    torch.manual_seed(seed)
    mlp = nn.Sequential(nn.Linear(N_OBS, 32), nn.ELU(), nn.Linear(32, 16), nn.ELU(),
                        nn.Linear(16, N_ACT))
    with torch.no_grad():
        for p in mlp.parameters():
            p.mul_(2.0)
    return mlp


def _check(build_c, source, reference, x: torch.Tensor):
    c = build_c(source)
    rc, got = c.infer(x.numpy())
    with torch.no_grad():
        want = reference(x).numpy()
    assert (rc == 0).all() and np.abs(got - want).max() <= TOL, np.abs(got - want).max()
    assert c.self_test() < TOL


# -- 4.x / 5.x: the real library -------------------------------------------------------------
def _model(normalized: bool):
    from rsl_rl.algorithms import PPO
    from rsl_rl.models import MLPModel
    from tensordict import TensorDict

    obs = TensorDict({"policy": torch.zeros(2, N_OBS)}, batch_size=[2])
    groups = {"actor": ["policy"], "critic": ["policy"]}
    dist = {"class_name": "rsl_rl.modules.distribution:GaussianDistribution"}
    actor = MLPModel(obs, groups, "actor", N_ACT, [32, 16], "elu", normalized, dist)
    critic = MLPModel(obs, groups, "critic", 1, [8], "elu", False)
    with torch.no_grad():
        actor.mlp.load_state_dict(_mlp(1).state_dict())
        if normalized:
            actor.obs_normalizer.load_state_dict(_normalizer(2).state_dict())
    return actor, PPO(actor, critic, storage=None)


@pytest.mark.parametrize("normalized", [False, True], ids=["plain", "obs_normalizer"])
def test_v5_checkpoint(tmp_path, build_c, normalized):
    """PPO.save()'s actor_state_dict layout (mlp.<i>, obs_normalizer.*): C == the actor's
    deterministic forward."""
    actor, ppo = _model(normalized)
    saved = ppo.save()
    saved.update(iter=7, infos=None)  # as OnPolicyRunner.save adds them
    torch.save(saved, tmp_path / "model_7.pt")
    source = load_rsl_rl(tmp_path / "model_7.pt")
    assert (source.network.input_stage is not None) == normalized
    x = _observations(actor.obs_normalizer if normalized else None)
    actor.eval()
    _check(build_c, source, lambda t: actor.as_jit()(t), x)


@pytest.mark.parametrize("normalized", [False, True], ids=["plain", "obs_normalizer"])
def test_v5_torchscript(tmp_path, build_c, normalized):
    """export_policy_to_jit's policy.pt (as_jit + torch.jit.script), given as --rsl-rl or
    --torchscript: C == the scripted module."""
    actor, _ = _model(normalized)
    actor.eval()
    torch.jit.script(actor.as_jit()).save(str(tmp_path / "policy.pt"))
    scripted = torch.jit.load(str(tmp_path / "policy.pt"))
    x = _observations(actor.obs_normalizer if normalized else None)
    _check(build_c, load_rsl_rl(tmp_path / "policy.pt"), scripted, x)
    assert load_torchscript(tmp_path / "policy.pt").network.sizes == [N_OBS, 32, 16, N_ACT]
    from export.__main__ import main

    out = tmp_path / "cli"
    assert main(["--torchscript", str(tmp_path / "policy.pt"), "--out", str(out), "--no-cost",
                 "--quiet"]) == 0
    assert (out / "policy.c").is_file()


# -- 1.x-3.x: their exact layouts ------------------------------------------------------------
def _classic(version: str, normalized: bool) -> tuple[dict, nn.Module]:
    mlp = _mlp(4)
    sd = {f"actor.{k}": v for k, v in mlp.state_dict().items()}
    sd.update({f"critic.{k}": v for k, v in nn.Sequential(nn.Linear(N_OBS, 8), nn.ELU(),
                                                          nn.Linear(8, 1)).state_dict().items()})
    sd["std"] = torch.ones(N_ACT)
    payload = {"model_state_dict": sd, "optimizer_state_dict": {}, "iter": 100, "infos": None}
    norm = _normalizer(5) if normalized else None
    if norm is not None and version == "3.x":
        sd.update({f"actor_obs_normalizer.{k}": v for k, v in norm.state_dict().items()})
    elif norm is not None:  # 2.x: the runner's empirical_normalization, saved beside the model
        payload["obs_norm_state_dict"] = norm.state_dict()
        payload["privileged_obs_norm_state_dict"] = _normalizer(6).state_dict()
    reference = mlp if norm is None else nn.Sequential(norm, mlp)
    return payload, reference.eval()


@pytest.mark.parametrize("version,normalized", [("1.x", False), ("2.x", True), ("3.x", False),
                                                ("3.x", True)])
def test_classic_checkpoint(tmp_path, build_c, version, normalized):
    payload, reference = _classic(version, normalized)
    torch.save(payload, tmp_path / "model_100.pt")
    source = load_rsl_rl(tmp_path / "model_100.pt")
    assert (source.network.input_stage is not None) == normalized
    x = _observations(reference[0] if normalized else None)
    _check(build_c, source, reference, x)


class _V2Exporter(nn.Module):
    """rsl_rl 2.x/3.x's _TorchPolicyExporter: the actor after the normaliser."""

    def __init__(self, actor: nn.Module, normalizer: nn.Module):
        super().__init__()
        self.actor, self.normalizer = actor, normalizer

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.actor(self.normalizer(x))


class _Doubled(_V2Exporter):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.actor(self.normalizer(x)) * 2.0


def test_classic_torchscript_and_legged_gym(tmp_path, build_c):
    """2.x/3.x's exporter (normalizer + actor) and legged_gym's scripted bare Sequential."""
    payload, reference = _classic("3.x", True)
    norm, mlp = reference[0], reference[1]
    torch.jit.script(_V2Exporter(mlp, norm)).save(str(tmp_path / "v2.pt"))
    _check(build_c, load_torchscript(tmp_path / "v2.pt"), reference, _observations(norm))
    torch.jit.script(mlp).save(str(tmp_path / "legged.pt"))
    _check(build_c, load_torch_module(tmp_path / "legged.pt"), mlp, _observations(None))


def test_torchscript_refused_clearly(tmp_path):
    """A forward that does more than its modules say, or a module we cannot run, is refused
    with one line naming it."""
    _, reference = _classic("3.x", True)
    torch.jit.script(_Doubled(reference[1], reference[0])).save(str(tmp_path / "doubled.pt"))
    with pytest.raises(ExportError, match="not the plain MLP its parameters describe"):
        load_torchscript(tmp_path / "doubled.pt")
    torch.jit.script(nn.Sequential(nn.Linear(4, 4), nn.LayerNorm(4), nn.Linear(4, 1))).save(
        str(tmp_path / "ln.pt"))
    with pytest.raises(ExportError, match=r"unsupported module 1 \(LayerNorm\)"):
        load_torchscript(tmp_path / "ln.pt")


def test_unsupported_rsl_rl_outputs_refused(tmp_path):
    """A 5.x actor without a state-independent Gaussian std (heteroscedastic / Beta), or a
    3.x one with a state-dependent std, is refused rather than exported as a wrong mean."""
    actor, ppo = _model(False)
    saved = ppo.save()
    del saved["actor_state_dict"]["distribution.std_param"]
    torch.save(saved, tmp_path / "hetero.pt")
    with pytest.raises(ExportError, match="heteroscedastic or Beta"):
        load_rsl_rl(tmp_path / "hetero.pt")
    payload, _ = _classic("3.x", False)
    del payload["model_state_dict"]["std"]
    torch.save(payload, tmp_path / "sds.pt")
    with pytest.raises(ExportError, match="state-dependent std"):
        load_rsl_rl(tmp_path / "sds.pt")


def test_plain_sequential_tanh(tmp_path, build_c):
    """A torch.save'd nn.Sequential ending in Tanh (a bounded actor) exports and matches."""
    mlp = nn.Sequential(nn.Linear(N_OBS, 24), nn.ReLU(), nn.Linear(24, N_ACT), nn.Tanh())
    torch.save(mlp, tmp_path / "seq.pt")
    _check(build_c, load_torch_module(tmp_path / "seq.pt"), mlp.eval(), _observations(None))


def test_stages_on_a_wide_input(tmp_path, build_c):
    """More inputs than are passed by value (the normalised copy goes through a buffer), a
    clipped input stage and an affine output stage: C == Network.to_torch within 1e-5, and
    Eigen too."""
    from export import eigen
    from export.network import InputStage, OutputStage, make_network
    from export.sources import _source

    rng = np.random.default_rng(8)
    n_in, n_out = 24, 5
    layers = [(rng.normal(0, 0.5, (20, n_in)), rng.normal(0, 0.5, 20), "elu"),
              (rng.normal(0, 0.5, (n_out, 20)), rng.normal(0, 0.5, n_out), "tanh")]
    net = make_network(layers, "wide",
                       input_stage=InputStage(rng.uniform(-1, 1, n_in), rng.uniform(0.2, 3, n_in),
                                              1.5),
                       output_stage=OutputStage(rng.uniform(0.5, 2, n_out),
                                                rng.uniform(-1, 1, n_out),
                                                np.full(n_out, -1.2), np.full(n_out, 1.4)))
    (tmp_path / "wide.bin").write_bytes(b"wide")
    x = torch.from_numpy(rng.uniform(-4, 4, (2000, n_in)).astype(np.float32))
    _check(build_c, _source("wide", net, tmp_path / "wide.bin"), net.to_torch(), x)
    exe = eigen.build_driver(tmp_path / "policy", tmp_path / "eigen")
    worst, y, rc = eigen.run_driver(exe, x.numpy())
    with torch.no_grad():
        want = net.to_torch()(x).numpy()
    assert worst < TOL and (rc == 0).all() and np.abs(y - want).max() <= TOL


# -- the activation: issue 20 item 11 ------------------------------------------------------
def _tanh_checkpoint(folder, config: str | None = None):
    """A 3.x checkpoint of a tanh actor in ``folder`` (Isaac Lab's log layout: model_<iter>.pt,
    and params/agent.yaml when ``config`` is given); returns (checkpoint, the actor)."""
    torch.manual_seed(9)
    mlp = nn.Sequential(nn.Linear(N_OBS, 32), nn.Tanh(), nn.Linear(32, 16), nn.Tanh(),
                        nn.Linear(16, N_ACT))
    with torch.no_grad():
        for p in mlp.parameters():
            p.mul_(2.0)
    sd = {f"actor.{k}": v for k, v in mlp.state_dict().items()}
    sd["std"] = torch.ones(N_ACT)
    folder.mkdir(parents=True, exist_ok=True)
    torch.save({"model_state_dict": sd, "iter": 50, "infos": None}, folder / "model_50.pt")
    if config is not None:
        (folder / "params").mkdir()
        (folder / "params" / "agent.yaml").write_text(config)
    return folder / "model_50.pt", mlp.eval()


def _cli(capsys, *args) -> tuple[int, str]:
    from export.__main__ import main

    rc = main([*args, "--no-cost", "--quiet"])
    return rc, capsys.readouterr().err


def test_assumed_activation_is_printed_and_recorded(tmp_path, capsys):
    """No --activation and nothing beside the checkpoint: the assumed ELU is printed, saying
    that the checkpoint does not record it, and recorded in export.json."""
    import json

    ckpt, _ = _tanh_checkpoint(tmp_path / "logs")
    rc, err = _cli(capsys, "--rsl-rl", str(ckpt), "--out", str(tmp_path / "out"))
    assert rc == 0, err
    assert "rsl_rl hidden activation elu (assumed: rsl_rl's default; the checkpoint does not " \
           "record it" in err and "pass --activation" in err
    manifest = json.loads((tmp_path / "out" / "export.json").read_text())
    assert manifest["activation"] == "elu" and "assumed" in manifest["activation_from"]
    rc, err = _cli(capsys, "--rsl-rl", str(ckpt), "--out", str(tmp_path / "given"),
                   "--activation", "tanh")
    assert rc == 0 and "hidden activation tanh (given by --activation" in err
    assert json.loads((tmp_path / "given" / "export.json").read_text())["activation"] == "tanh"


@pytest.mark.parametrize("config", [
    "actor:\n  class_name: MLPModel\n  hidden_dims: [32, 16]\n  activation: tanh\n"
    "critic:\n  class_name: MLPModel\n  activation: elu\n",
    "seed: 42\npolicy:\n  class_name: ActorCritic\n  actor_hidden_dims: !!python/tuple [32, 16]\n"
    "  activation: tanh\nalgorithm:\n  class_name: PPO\n"], ids=["5.x", "3.x"])
def test_saved_runner_config_gives_the_activation(tmp_path, build_c, config):
    """Isaac Lab's params/agent.yaml beside the checkpoint names the actor's activation: the
    tanh actor exports as tanh without --activation (it exported as ELU, silently wrong)."""
    ckpt, mlp = _tanh_checkpoint(tmp_path / "logs", config)
    source = load_rsl_rl(ckpt)
    assert source.activation == "tanh" and "params/agent.yaml" in source.activation_from
    _check(build_c, source, mlp, _observations(None))


def test_contradicting_activation_refused(tmp_path, capsys):
    """--activation against what the saved config or a TorchScript file's modules say: one
    line, nothing written."""
    ckpt, mlp = _tanh_checkpoint(tmp_path / "logs", "actor:\n  activation: tanh\n")
    rc, err = _cli(capsys, "--rsl-rl", str(ckpt), "--out", str(tmp_path / "out"),
                   "--activation", "elu")
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert "--activation elu contradicts" in err and "agent.yaml (actor activation tanh)" in err
    assert not (tmp_path / "out").exists()
    torch.jit.script(mlp).save(str(tmp_path / "policy.pt"))
    with pytest.raises(ExportError, match=r"--activation relu contradicts the TorchScript file's "
                                          r"modules \(tanh\)"):
        load_rsl_rl(tmp_path / "policy.pt", activation="relu")
    assert load_rsl_rl(tmp_path / "policy.pt").activation == "tanh"
