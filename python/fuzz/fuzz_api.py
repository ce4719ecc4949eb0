"""Fuzz the Python API's argument conversion for a wall-clock budget.

Runs the property tests of `python/tests/test_robustness.py` (any action, any policy
output, any arrays for the DMP, any observation for the checkpoint, any scene and command)
round-robin, each call a fresh Hypothesis search of `--batch` examples, until `--seconds`
have passed. An example may return or raise an ordinary exception (ValueError,
RuntimeError, TypeError, OverflowError); anything else — another exception, a Rust panic
escaping as BaseException, the interpreter dying — is a crash. Prints one JSON object
(examples and crashes per target, total time) and exits 1 on any crash.

    python python/fuzz/fuzz_api.py --seconds 600 --json /tmp/fuzz-py.json
"""

import argparse
import json
import os
import sys
import time
import traceback

from hypothesis import HealthCheck, settings

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
import conftest  # noqa: E402
import test_robustness as t  # noqa: E402

import mpn  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=600.0, help="wall-clock budget")
    ap.add_argument("--batch", type=int, default=50, help="examples per Hypothesis search")
    ap.add_argument("--json", help="also write the result here")
    a = ap.parse_args()

    checkpoint = mpn.MpnPolicy.load(str(conftest.CHECKPOINT))
    targets = {
        "env_step": lambda: t.test_env_steps_take_any_action(),
        "evaluate_policy_output": lambda: t.test_evaluate_survives_any_policy_output(),
        "dmp_arrays": lambda: t.test_dmp_takes_any_arrays(),
        "checkpoint_observation": lambda: t.test_the_checkpoint_takes_any_observation(checkpoint),
        "scene_and_command": lambda: t.test_given_scenes_and_commands_are_checked(),
    }
    fns = {
        "env_step": t.test_env_steps_take_any_action,
        "evaluate_policy_output": t.test_evaluate_survives_any_policy_output,
        "dmp_arrays": t.test_dmp_takes_any_arrays,
        "checkpoint_observation": t.test_the_checkpoint_takes_any_observation,
        "scene_and_command": t.test_given_scenes_and_commands_are_checked,
    }
    stats = {k: {"searches": 0, "examples": 0, "crashes": 0, "seconds": 0.0} for k in targets}
    # Count examples: wrap each test's inner function (what Hypothesis calls per example).
    for k, fn in fns.items():
        inner = fn.hypothesis.inner_test

        def counted(*args, _inner=inner, _k=k, **kw):
            stats[_k]["examples"] += 1
            return _inner(*args, **kw)

        fn.hypothesis.inner_test = counted
        # Hypothesis keeps a test's settings here; re-decorating a decorated test is refused.
        fn._hypothesis_internal_use_settings = settings(
            fn._hypothesis_internal_use_settings, max_examples=a.batch, deadline=None,
            database=None, suppress_health_check=list(HealthCheck))
    crashes = []
    start = time.monotonic()
    while time.monotonic() - start < a.seconds:
        for k, run in targets.items():
            if time.monotonic() - start >= a.seconds:
                break
            s = time.monotonic()
            try:
                run()
            except BaseException as e:  # noqa: BLE001 — anything escaping is a crash
                if isinstance(e, KeyboardInterrupt):
                    raise
                stats[k]["crashes"] += 1
                crashes.append({"target": k, "error": repr(e),
                                "traceback": traceback.format_exc()[-2000:]})
            stats[k]["searches"] += 1
            stats[k]["seconds"] += time.monotonic() - s
    out = {"seconds": time.monotonic() - start, "targets": stats, "crashes": crashes}
    text = json.dumps(out, indent=2)
    print(text)
    if a.json:
        tmp = a.json + ".tmp"
        with open(tmp, "w") as f:
            f.write(text + "\n")
        os.replace(tmp, a.json)
    sys.exit(1 if crashes else 0)


if __name__ == "__main__":
    main()
