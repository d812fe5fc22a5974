"""The actor path of a trained SB3 policy, as the actor file (common.actor_file) stores it."""
from __future__ import annotations

from torch import nn

from common.actor_file import activations, build_mlp


def actor_from_sb3(policy) -> nn.Sequential:
    """Copy an SB3 ActorCriticPolicy's actor path (policy MLP + action mean head)."""
    linears = [m for m in policy.mlp_extractor.policy_net if isinstance(m, nn.Linear)]
    linears.append(policy.action_net)
    sizes = [linears[0].in_features] + [m.out_features for m in linears]
    act = next((name for name, cls in activations().items()
                if any(isinstance(m, cls) for m in policy.mlp_extractor.policy_net)), "elu")
    mlp = build_mlp(sizes, act)
    for dst, src in zip([m for m in mlp if isinstance(m, nn.Linear)], linears):
        dst.load_state_dict(src.state_dict())
    return mlp
