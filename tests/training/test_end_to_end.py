"""End to end: the `make train-min` recipe, trained from scratch, reaches the target."""
from plants.systems import get_system
from tests.conftest import E2E_ACTOR
from common.actor_file import load_actor
from training.evaluate import evaluate_policy, mlp_policy


def test_train_min_recipe_reaches_95_percent_pole_stable(e2e_result):
    """The recipe (with the actor of tests/conftest.py, see there why) reaches >= 95%
    pole-stable success on a deterministic evaluation of 1000 fresh episodes (an outcome, not
    a time), and the saved actor.pt holds >= 90% on another 1000 episodes of another seed."""
    assert e2e_result.reached_target, f"not reached within {e2e_result.env_steps:,} steps"
    assert e2e_result.final_eval.episodes >= 1000
    assert e2e_result.final_eval.success >= 0.95
    mlp, meta = load_actor(e2e_result.run_dir / "actor.pt")
    assert meta["sizes"] == [10, *E2E_ACTOR, 1]
    # the observation the actor was trained on: its scale reading, from its own file
    system = get_system("cartpole", meta["scale_reading"])
    again = evaluate_policy(mlp_policy(mlp), system, "both", episodes=1000, seed=777)
    assert again.success >= 0.90, again.table()
