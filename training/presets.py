"""Named recipes. Each value that differs from SPEC.md's Table 2.2 says why (see
docs/tuning-log.md for what each change did)."""
from __future__ import annotations

QUADRUPED_LOCAL_STEPS = 10_000_000
"""local budget per run: issue 23's (>= 90% accurate jump within 10M env steps and 1 h); the
first run of its recipe took 45 min here for 10M (docs/quadruped.md)"""
QUADRUPED_CLUSTER_STEPS = 1_500_000_000
"""the thesis's scale: about 3,800 iterations of 16,384 x 24 steps"""

_QUADRUPED: dict[str, object] = dict(
    system="quadruped",
    actor_hidden=(64, 64),  # ours: the thesis gives no Mini Cheetah actor size
    critic_hidden=(128, 128),
    learning_rate=1e-3,  # Table 2.2, Mini Cheetah
    n_steps=24,  # Table 2.2, Mini Cheetah
    # 1,024 simulations, not 16,384 (two cores). Not 512 either (issue 23): at the same 10M env
    # steps, 1,024 per iteration met every one-run target on 4 of 4 seeds (seed 0: 2.0 cm apex
    # error, slope 0.96) against 2 of those 4 at 512, with lower hop-to-hop scatter under pushes
    # (docs/quadruped.md, "Probe: 1,024 simulations per iteration")
    n_envs=1024,
    episode_seconds=10.0,  # the lab's ORCAgym (episode_length_s = 10); the plant's default
    # rewards are ~80 per step (Table 2.10's weights), so 1e-3 keeps the values O(10)
    reward_scale=1e-3,
    # issue 23: per-input running normalisation (clipped). Without it the force inputs' scale
    # (std 60-80 against <= 0.66 for the rest, before they were bounded) sent the first
    # update's KL to 1.7 and the adaptive rate to its floor
    obs_normalization=True,
    target_success=None,  # run the budget; the thesis's 85% is out of reach locally
    max_env_steps=QUADRUPED_LOCAL_STEPS,
    eval_every=25,
    eval_episodes=256,  # the final evaluation: 256 x 1000 steps
    screen_episodes=64,  # every 25 iterations: 64 x 1000 steps, a fifth of 25 iterations' steps
    checkpoint_every=10,
)

PRESETS: dict[str, dict[str, object]] = {
    # The flagship: the 1x14 augmented actor (both groups) to >= 95% pole-stable success.
    "train-min": dict(
        augmentation_group="both",
        actor_hidden=(14,),
        # Table 3.1's theta_dot^2 x 0.0045, theta_dot^3 x 0.0002 (docs/tuning-log.md, #10): on
        # seeds 0-4, 2.8-4.4M env steps to 95% against 3.9M to > 5.5M with SPEC.md's reading
        # (exact rank test p = 0.03).
        scale_reading="swapped",
        # Fewer, longer rollouts than the thesis's 16,384 x 12 (we have 2 cores, not a GPU):
        n_envs=512,
        n_steps=32,
        # More gradient steps per sample: with 5 epochs the 1x14 actor sat on the
        # "spinning pole" plateau for 5M+ steps; with 10 it left it.
        n_epochs=10,
        # 64x64, not 128x128 (tuning log #13): the critic was most of the update's FLOPs; the
        # narrower one halves the update's CPU time and needed no more env steps (32x32 did).
        critic_hidden=(64, 64),
        # The adaptive rate sat at rsl_rl's 1e-2 cap nearly all run (tuning log #16): with the
        # cap at 3e-2, seeds 0-4 reached 95% in 1.5-3.0M env steps instead of 2.8-4.4M.
        learning_rate_max=3e-2,
        eval_every=10,
    ),
    # The thesis comparisons of reports/ (make report): plain PPO with the recipe the committed
    # sweep ran (train-min as it was on 2026-12-14: SPEC.md's scale reading, 128x128 critic,
    # rsl_rl's 1e-2 cap), frozen so that tuning the flagship does not silently change a
    # comparison with the thesis; rerunning it with the swapped reading is a choice to make here.
    "thesis-cartpole": dict(
        augmentation_group="both",
        actor_hidden=(14,),
        scale_reading="spec",
        n_envs=512,
        n_steps=32,
        n_epochs=10,
        critic_hidden=(128, 128),
        learning_rate_max=1e-2,
        eval_every=10,
    ),
    # The Mini Cheetah jump (issue 12), Table 2.2's Mini Cheetah column where it gives a value.
    # Augmented (Table 3.2, all 88 terms) and naive actors, equal in everything else.
    "quadruped-aug": dict(_QUADRUPED, augmentation_group="both"),
    "quadruped-naive": dict(_QUADRUPED, augmentation_group="none"),
}
