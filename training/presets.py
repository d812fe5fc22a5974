"""Named recipes. Each value that differs from SPEC.md's Table 2.2 says why (see README's
"Tuning log" for what each change did)."""
from __future__ import annotations

PRESETS: dict[str, dict[str, object]] = {
    # The flagship: the 1x14 augmented actor (both groups) to >= 95% pole-stable success.
    "train-min": dict(
        augmentation_group="both",
        actor_hidden=(14,),
        # Table 3.1's theta_dot^2 x 0.0045, theta_dot^3 x 0.0002 (README, tuning log #10): on
        # seeds 0-4, 2.8-4.4M env steps to 95% against 3.9M to > 5.5M with SPEC.md's reading
        # (exact rank test p = 0.03).
        scale_reading="swapped",
        # Fewer, longer rollouts than the thesis's 16,384 x 12 (we have 2 cores, not a GPU):
        n_envs=512,
        n_steps=32,
        # More gradient steps per sample: with 5 epochs the 1x14 actor sat on the
        # "spinning pole" plateau for 5M+ steps; with 10 (and the wider critic) it left it.
        n_epochs=10,
        critic_hidden=(128, 128),
        eval_every=10,
    ),
}
