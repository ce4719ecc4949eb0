"""Nothing a caller passes crashes the interpreter: random inputs give results or ordinary
exceptions, and a Rust panic arrives as RuntimeError."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import mpn

ORDINARY = (ValueError, RuntimeError, TypeError, OverflowError)
SETTINGS = settings(max_examples=40, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])

dtypes = st.sampled_from([np.float32, np.float64, np.int64, np.uint8, np.bool_, np.complex64])
shapes = st.one_of(
    hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=9),
    st.sampled_from([(7,), (200, 7), (3, 7), (1, 7)]),
)
arrays = hnp.arrays(dtypes, shapes, elements=None)
junk = st.one_of(
    arrays,
    st.none(),
    st.text(max_size=5),
    st.integers(),
    st.floats(),
    st.lists(st.floats(), max_size=8),
    st.dictionaries(st.sampled_from(["trajectory", "dt", "goal", "x"]), arrays, max_size=3),
)


def test_a_rust_panic_is_a_runtime_error_not_a_base_exception():
    with pytest.raises(RuntimeError, match="internal error in mpn"):
        mpn._mpn._panic_for_test()
    try:
        mpn._mpn._panic_for_test()
    except Exception:  # a PanicException (BaseException) would escape this
        pass


@SETTINGS
@given(action=junk)
def test_env_steps_take_any_action(action):
    for mode in ("trajectory", "joint_position"):
        env = mpn.BinningEnv(action_mode=mode, max_steps=5)
        env.reset(seed=0)
        try:
            obs, reward, terminated, truncated, info = env.step(action)
            assert reward in (0.0, 1.0)
        except ORDINARY:
            pass


@SETTINGS
@given(action=junk)
def test_evaluate_survives_any_policy_output(action):
    try:
        mpn.evaluate(lambda obs: action, episodes=1, seed=0, conditions=["color"],
                     mc_samples=0)
    except ORDINARY:
        pass


@SETTINGS
@given(y0=arrays, goal=arrays, w=arrays)
def test_dmp_takes_any_arrays(y0, goal, w):
    dmp = mpn.Dmp(dofs=7, basis=3, steps=10, dt=0.05, tau=1.0)
    for call in (lambda: dmp.rollout(y0, goal, w), lambda: dmp.fit(w),
                 lambda: dmp.rollout_vjp(y0, goal, w, y0)):
        try:
            call()
        except ORDINARY:
            pass


@SETTINGS
@given(image=arrays, joints=arrays, instruction=st.one_of(st.text(max_size=40), st.integers()))
def test_the_checkpoint_takes_any_observation(checkpoint, image, joints, instruction):
    try:
        checkpoint({"image": image, "joints": joints, "instruction": instruction})
    except ORDINARY:
        pass


scenes = st.fixed_dictionaries({
    "bowls": st.lists(st.fixed_dictionaries({
        "kind": st.fixed_dictionaries({
            "size": st.sampled_from(["small", "large", "huge"]),
            "shape": st.sampled_from(["round", "square"]),
            "color": st.sampled_from(["red", "blue", 3]),
        }),
        "x": st.floats(), "y": st.floats(-1, 1), "yaw": st.floats(-4, 4),
    }), max_size=7),
    "target": st.integers(-1, 7),
    "start_joints": st.lists(st.floats(-3, 3), min_size=5, max_size=7),
    "seed": st.integers(-1, 2**64),
})


@SETTINGS
@given(scene=st.one_of(scenes, junk), text=st.text(max_size=30))
def test_given_scenes_and_commands_are_checked(scene, text):
    env = mpn.BinningEnv()
    try:
        obs, info = env.reset(options={"condition": "command", "scene": scene,
                                       "instruction": text})
        env.step(mpn.ScriptedPolicy()(obs, scene=info["scene"]))
    except ORDINARY:
        pass
