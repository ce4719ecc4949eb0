"""The done-when check: mpn.evaluate of the shipped checkpoint is cargo xtask eval's report.

The xtask binary is ``$MPN_XTASK`` when set (CI points it at the ``target/debug/xtask`` the
Rust tests built), else ``cargo run -p xtask``. The whole report must match — timings, the
label and the failure animations ``xtask eval`` lists beside it aside — for the native path
(``MpnPolicy`` handed to evaluate) and for the Python callback path (a plain Python object
delegating to it).
"""

import json
import os
import shutil
import subprocess

import pytest

import mpn

EPISODES = 50
SEED = 7


def xtask_report(root, tmp_path):
    exe = os.environ.get("MPN_XTASK")
    if exe:
        cmd = [exe]
    elif shutil.which("cargo"):
        cmd = ["cargo", "run", "--quiet", "--locked", "-p", "xtask", "--"]
    else:
        pytest.skip("needs cargo or MPN_XTASK to run the Rust evaluation")
    out = tmp_path / "eval.json"
    subprocess.run(
        cmd + ["eval", "--checkpoint", "assets/checkpoints/mpn", "--episodes", str(EPISODES),
               "--seed", str(SEED), "--json", str(out), "--report", str(tmp_path / "report"),
               "--quiet"],
        cwd=root, check=True, stdout=subprocess.DEVNULL,
    )
    return json.loads(out.read_text())


def comparable(report):
    # `failure_gifs` is what `xtask eval` adds beside the report (animations it wrote).
    return {k: v for k, v in report.items()
            if k not in ("wall_s", "timing", "checkpoint", "failure_gifs")}


class Delegating:
    """A plain Python policy: every call goes through the callback bridge."""

    def __init__(self, policy):
        self.policy = policy

    def __call__(self, obs):
        return self.policy(obs)

    def act_batch(self, observations):
        return self.policy.act_batch(observations)

    def sample_goals(self, observations, passes):
        return self.policy.sample_goals(observations, passes)


def test_evaluate_matches_cargo_xtask_eval_exactly(root, tmp_path, checkpoint):
    rust = xtask_report(root, tmp_path)
    native = mpn.evaluate(checkpoint, episodes=EPISODES, seed=SEED)
    called_back = mpn.evaluate(Delegating(checkpoint), episodes=EPISODES, seed=SEED)
    for report in (native, called_back):
        for c, r in rust["conditions"].items():
            assert report["conditions"][c]["successes"] == r["successes"], c
        assert comparable(report) == comparable(rust)
    print({c: r["successes"] for c, r in rust["conditions"].items()},
          rust["uncertainty"]["auroc_invalid"])
