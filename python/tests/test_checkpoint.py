"""MpnPolicy: loading, calling, batches, MC goal samples, and its errors."""

import shutil

import numpy as np
import pytest

import mpn


def observation(env_seed=0):
    obs, _ = mpn.BinningEnv().reset(seed=env_seed)
    return obs


def test_a_call_gives_a_trajectory_and_the_batch_agrees(checkpoint):
    obs = observation()
    a = checkpoint(obs)
    assert a["trajectory"].shape == (200, 7) and a["trajectory"].dtype == np.float32
    assert a["goal"].shape == (7,) and a["dt"] == checkpoint.dt
    assert a["goal_samples"].shape == (checkpoint.mc_samples, 7)
    b = checkpoint.act_batch([obs, observation(1)])
    # Batches round differently from single observations (float sums in other orders).
    assert np.allclose(b[0]["trajectory"], a["trajectory"], atol=1e-4)
    g = checkpoint.sample_goals([obs], 5)
    assert g.shape == (1, 5, 7)
    assert np.array_equal(g, checkpoint.sample_goals([obs], 5))  # reseeded per call
    assert checkpoint.image_size == (96, 96)
    assert checkpoint.camera["width"] == 96


def test_the_checkpoint_drives_the_env(checkpoint):
    env = mpn.BinningEnv(condition="color")
    wins = 0
    for i in range(4):
        obs, _ = env.reset(seed=12345) if i == 0 else env.reset()
        _, reward, *_ = env.step(checkpoint(obs))
        wins += reward
    assert wins >= 2


def test_missing_and_corrupt_checkpoints(tmp_path, root):
    with pytest.raises(FileNotFoundError, match="config.json"):
        mpn.MpnPolicy.load(str(tmp_path / "nope"))
    bad = tmp_path / "bad"
    shutil.copytree(root / "assets/checkpoints/mpn", bad)
    (bad / "model.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(ValueError):
        mpn.MpnPolicy.load(str(bad))
    (bad / "config.json").write_text("{")
    with pytest.raises(ValueError, match="config.json"):
        mpn.MpnPolicy.load(str(bad))


def test_bad_observations_are_value_errors(checkpoint):
    obs = observation()
    for bad in [
        {**obs, "image": obs["image"][:10]},
        {**obs, "image": obs["image"].astype(np.float32) * 300},
        {**obs, "joints": np.full(7, np.nan)},
        {**obs, "joints": np.zeros(3)},
        {**obs, "instruction": 5},
        {"image": obs["image"]},
        {**obs, "mc_samples": -1},
    ]:
        with pytest.raises(ValueError):
            checkpoint(bad)
    with pytest.raises(ValueError):
        checkpoint.act_batch(7)
    with pytest.raises(ValueError, match="image_size"):
        mpn.evaluate(checkpoint, episodes=1, image_size=64)
