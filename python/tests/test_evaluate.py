"""mpn.evaluate: Python callables, the scripted demonstrator and the report schema."""

import numpy as np
import pytest

import mpn

SEED = 11


def random_policy(seed):
    rng = np.random.default_rng(seed)

    def act(obs):
        # Hold the start pose, jump to a random nearby one, open the gripper half-way.
        traj = np.tile(obs["joints"], (200, 1))
        traj[50:, :6] += rng.uniform(-0.5, 0.5, 6)
        traj[120:, 6] = 0.0
        return traj

    return act


def test_random_python_policy_scores_about_zero():
    report = mpn.evaluate(random_policy(0), episodes=50, seed=SEED)
    total = sum(c["successes"] for c in report["conditions"].values())
    assert total <= 0.05 * 300
    assert report["uncertainty"]["scenes"] == 0  # no goal samples offered: mc_samples = 0


def test_scripted_demonstrator_scores_at_least_99_5_percent():
    report = mpn.evaluate(mpn.ScriptedPolicy(), episodes=50, seed=SEED, mc_samples=2,
                          uncertainty_scenes=4)
    n = sum(c["episodes"] for c in report["conditions"].values())
    ok = sum(c["successes"] for c in report["conditions"].values())
    assert n == 300 and ok / n >= 0.995
    assert report["checkpoint"] == "scripted"
    # No stochasticity: zero spread everywhere.
    assert report["uncertainty"]["valid_goal_std_mean"] == 0.0


def test_report_has_the_xtask_eval_schema():
    report = mpn.evaluate(mpn.ScriptedPolicy(), episodes=2, seed=1, conditions="color,size",
                          mc_samples=0)
    assert set(report) == {"checkpoint", "seed", "conditions", "uncertainty", "wall_s",
                           "eval_version", "camera", "timing", "episodes"}
    assert list(report["conditions"]) == ["color", "size"]
    c = report["conditions"]["color"]
    assert {"episodes", "successes", "success_rate", "wilson95", "target_error_cm", "landed",
            "target_error_cm_success", "failures", "unknown_word_episodes"} <= set(c)
    assert report["eval_version"] == mpn.EVAL_VERSION
    assert report["camera"]["width"] == 96
    assert len(report["episodes"]) == 4


def test_dict_actions_batches_and_goal_samples():
    seen = []

    class Batched:
        def act_batch(self, observations):
            seen.append(len(observations))
            return [{"trajectory": np.tile(o["joints"], (10, 1)), "dt": 0.05}
                    for o in observations]

        def __call__(self, obs):
            raise AssertionError("act_batch is preferred")

    report = mpn.evaluate(Batched(), episodes=5, seed=2, conditions=["shape"], batch_size=2)
    assert seen == [2, 2, 1]
    assert report["conditions"]["shape"]["failures"] == {"never_released": 5}

    def with_samples(obs):
        k = obs.get("mc_samples", 0)
        out = {"trajectory": np.tile(obs["joints"], (10, 1))}
        if k:
            out["goal_samples"] = np.random.default_rng(len(obs["instruction"])).normal(
                size=(k, 7))
        return out

    report = mpn.evaluate(with_samples, episodes=3, seed=2, conditions=["size"], mc_samples=4)
    u = report["uncertainty"]
    assert u["mc_samples"] == 4 and u["scenes"] == 3 and len(u["valid_goal_std"]) == 3


def test_small_images_and_nan_trajectories_count_as_failures():
    def nan_policy(obs):
        assert obs["image"].shape == (32, 48, 3)
        return np.full((200, 7), np.nan, dtype=np.float32)

    report = mpn.evaluate(nan_policy, episodes=2, seed=0, conditions=["color"],
                          image_size=(32, 48))
    assert report["conditions"]["color"]["failures"] == {"non_finite": 2}


class Boom(Exception):
    pass


def test_exceptions_inside_the_policy_come_back_unchanged():
    def fails(obs):
        raise Boom("policy bug")

    with pytest.raises(Boom, match="policy bug"):
        mpn.evaluate(fails, episodes=2, seed=0)

    class BadSamples:
        def __call__(self, obs):
            return np.tile(obs["joints"], (5, 1))

        def sample_goals(self, observations, passes):
            raise KeyError("no samples")

    with pytest.raises(KeyError):
        mpn.evaluate(BadSamples(), episodes=1, seed=0, conditions=["color"])


@pytest.mark.parametrize(
    "action, message",
    [
        (np.zeros((200, 6)), "shape"),
        (np.zeros(7), "shape"),
        ("left", "numeric"),
        ({"goal": np.zeros(7)}, "trajectory"),
        ({"trajectory": np.zeros((5, 7)), "goal": np.zeros(3)}, "goal"),
        ({"trajectory": np.zeros((5, 7)), "dt": "fast"}, "dt"),
    ],
)
def test_malformed_actions_are_value_errors(action, message):
    with pytest.raises(ValueError, match=message):
        mpn.evaluate(lambda obs: action, episodes=1, seed=0, conditions=["color"])


def test_bad_arguments_are_value_errors_with_the_cli_messages():
    ok = random_policy(0)
    with pytest.raises(ValueError, match="unknown condition `colour`"):
        mpn.evaluate(ok, episodes=1, conditions=["colour"])
    with pytest.raises(ValueError, match="episodes"):
        mpn.evaluate(ok, episodes=0)
    with pytest.raises(ValueError, match="listed twice"):
        mpn.evaluate(ok, episodes=1, conditions=["color", "color"])
    with pytest.raises(ValueError, match="batch_size"):
        mpn.evaluate(ok, episodes=1, batch_size=0)
    with pytest.raises(ValueError, match="callable"):
        mpn.evaluate(42, episodes=1)
    with pytest.raises(ValueError, match="goal samples"):
        mpn.evaluate(ok, episodes=1, conditions=["color"], mc_samples=3)
    with pytest.raises(OverflowError):
        mpn.evaluate(ok, episodes=-1)
