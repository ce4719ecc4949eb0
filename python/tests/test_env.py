"""BinningEnv: gymnasium's checker, the evaluation's scenes, both action modes, images."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mpn


@pytest.mark.parametrize("mode", ["trajectory", "joint_position"])
def test_passes_gymnasium_env_checker(mode):
    env = mpn.BinningEnv(action_mode=mode, max_steps=40)
    check_env(env, skip_render_check=True)
    env.close()


def test_render_mode_rgb_array_passes_the_checker_and_draws_the_arm():
    env = mpn.BinningEnv(action_mode="joint_position", render_mode="rgb_array", max_steps=20)
    check_env(env)
    obs, _ = env.reset(seed=1)
    live = env.render()
    assert live.shape == obs["image"].shape and live.dtype == np.uint8
    # The reset image is the training image (no arm); the live one shows the arm.
    assert (live != obs["image"]).any()


def test_registered_with_gymnasium():
    env = gymnasium.make("mpn/Binning-v0", condition="size")
    obs, info = env.reset(seed=0)
    assert info["condition"] == "size"
    env.close()


@pytest.mark.parametrize("condition", mpn.CONDITIONS)
def test_reset_seed_and_index_are_the_evaluation_scenarios(condition):
    n, seed = 3, 21
    report = mpn.evaluate(
        mpn.ScriptedPolicy(), episodes=n, seed=seed, conditions=[condition], mc_samples=0
    )
    env = mpn.BinningEnv(condition=condition)
    for i, rec in enumerate(report["episodes"]):
        obs, info = env.reset(seed=seed) if i == 0 else env.reset()
        assert (info["index"], info["eval_seed"]) == (i, seed)
        assert obs["instruction"] == rec["sentence"]
        assert info["scene_seed"] == rec["scene_seed"]
        assert info["target"] == rec["target"]
        assert len(info["scene"]["bowls"]) == rec["bowls"]
    # options["index"] jumps straight to an episode.
    obs, info = env.reset(options={"index": 1})
    assert obs["instruction"] == report["episodes"][1]["sentence"]
    assert env.observation_space.contains(obs)


def test_image_size_and_spaces():
    env = mpn.BinningEnv(image_size=(48, 64))
    obs, _ = env.reset(seed=2)
    assert obs["image"].shape == (48, 64, 3)
    assert env.observation_space["image"].shape == (48, 64, 3)
    assert env.action_space.shape == (200, 7)
    assert obs["joints"].dtype == np.float32 and obs["joints"][6] == 1.0
    assert mpn.BinningEnv(action_mode="joint_position").action_space.shape == (7,)


def test_scripted_policy_succeeds_in_the_env_with_the_info_scene():
    env = mpn.BinningEnv(condition="six_bowls")
    policy = mpn.ScriptedPolicy()
    for i in range(3):
        obs, info = env.reset(seed=4) if i == 0 else env.reset()
        obs, reward, terminated, truncated, info = env.step(policy(obs, scene=info["scene"]))
        assert (reward, terminated, truncated) == (1.0, True, False)
        assert info["success"] and info["failure"] is None
        assert info["landed_in"] == info["target"]
        assert info["target_error_cm"] < 5.0
        with pytest.raises(RuntimeError, match="reset"):
            env.step(policy(obs, scene=info["scene"]))


def test_joint_position_mode_replays_a_trajectory_to_the_same_outcome():
    traj_env = mpn.BinningEnv(condition="color")
    step_env = mpn.BinningEnv(condition="color", action_mode="joint_position", max_steps=400)
    obs, info = traj_env.reset(seed=8)
    demo = mpn.ScriptedPolicy()(obs, scene=info["scene"])
    _, r1, _, _, whole = traj_env.step(demo)
    obs, _ = step_env.reset(seed=8)
    first_image = obs["image"]
    # Reset commanded sample 0 (the start); every step commands the next sample.
    for k, row in enumerate(demo["trajectory"][1:]):
        obs, r2, terminated, truncated, stepped = step_env.step(row)
        if terminated or truncated:
            break
        assert r2 == 0.0
        assert np.allclose(obs["joints"], row)
    assert terminated and not truncated and r2 == r1 == 1.0
    for key in ("success", "landed_in", "landing", "target_error_cm", "failure"):
        assert stepped[key] == whole[key], key
    assert (obs["image"] != first_image).any()


def test_joint_position_mode_truncates_at_the_step_limit():
    env = mpn.BinningEnv(action_mode="joint_position", max_steps=5)
    obs, _ = env.reset(seed=0)
    for k in range(4):
        obs, reward, terminated, truncated, info = env.step(obs["joints"])
    assert truncated and not terminated and reward == 0.0
    assert info["failure"] == "never_released"


def test_command_mode_runs_a_typed_command_like_xtask_run():
    env = mpn.BinningEnv()
    kind = {"size": "small", "shape": "round", "color": "red"}
    for scene_seed in range(60):
        try:
            obs, info = env.reset(options={"condition": "command", "scene_seed": scene_seed,
                                           "bowls": 6, "instruction": "Small RED round bowl!"})
            break
        except ValueError as e:
            assert "must fit exactly one bowl" in str(e)
    assert obs["instruction"] == "small red round bowl"
    assert len(info["scene"]["bowls"]) == 6
    assert info["scene"]["bowls"][info["target"]]["kind"] == kind
    # A given scene with a given command; the scene's target is the bowl that counts.
    scene = dict(info["scene"], target=(info["target"] + 1) % 6)
    obs2, info2 = env.reset(options={"condition": "command", "scene": scene,
                                     "instruction": "any bowl"})
    assert info2["scene"] == scene and info2["target"] == scene["target"]
    with pytest.raises(ValueError, match="bowls"):
        env.reset(options={"condition": "color", "bowls": 4})
    with pytest.raises(ValueError, match="options"):
        env.reset(options={"colour": "red"})
    with pytest.raises(ValueError, match="scene"):
        env.reset(options={"condition": "command", "scene": {"bowls": []}, "instruction": "x"})


def test_bad_actions_raise_value_error_and_change_nothing():
    env = mpn.BinningEnv(action_mode="joint_position")
    obs, _ = env.reset(seed=0)
    bad = [np.zeros(6), np.full(7, np.nan), np.full(7, 100.0), "left", None, [[1, 2]]]
    for a in bad:
        with pytest.raises(ValueError):
            env.step(a)
    obs2, *_ = env.step(obs["joints"])
    assert np.allclose(obs2["joints"], obs["joints"])
    traj_env = mpn.BinningEnv()
    obs, _ = traj_env.reset(seed=0)
    for a in [np.zeros((200, 6)), np.full((200, 7), np.inf), np.zeros((1, 7)), {"dt": 1}]:
        with pytest.raises(ValueError):
            traj_env.step(a)


def test_calls_after_close_raise_runtime_error():
    env = mpn.BinningEnv()
    env.reset(seed=0)
    env.close()
    with pytest.raises(RuntimeError, match="closed"):
        env.reset()
    with pytest.raises(RuntimeError, match="closed"):
        env.step(np.zeros((200, 7)))
    with pytest.raises(RuntimeError):
        mpn.BinningEnv().step(np.zeros((200, 7)))


def test_bad_constructor_arguments():
    with pytest.raises(ValueError, match="action_mode"):
        mpn.BinningEnv(action_mode="torque")
    with pytest.raises(ValueError, match="condition"):
        mpn.BinningEnv(condition="colour")
    with pytest.raises(ValueError, match="image_size"):
        mpn.BinningEnv(image_size=0)
