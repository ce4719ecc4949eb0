"""The binning world as a ``gymnasium.Env`` on exactly the evaluation's scenes.

Scenes and seeds
----------------
With ``condition`` one of :data:`mpn.CONDITIONS` (``color``, ``size``, ``shape``,
``heldout_words``, ``typos``, ``six_bowls``) an episode is the evaluation scenario
``mpn_eval::scenario(condition, eval_seed, index)`` — the scene and command that
:func:`mpn.evaluate` and ``cargo xtask eval --seed eval_seed`` use for episode ``index``:

* ``reset(seed=S)`` sets the evaluation seed to ``S`` and the index to 0;
* every ``reset()`` after it takes the next index (1, 2, …), so ``reset(seed=S)`` followed
  by N−1 plain resets visits episodes ``0..N`` of ``evaluate(..., seed=S)``;
* ``options={"index": i}`` picks episode ``i`` (the next reset then takes ``i + 1``);
* before any seed the evaluation seed is 0 (``cargo xtask eval``'s default).

``options={"condition": "command", "instruction": "...", "scene_seed": n, "bowls": k}``
runs a typed command on the scene ``cargo xtask scene --seed n --bowls k`` prints (``bowls``
1–6, default 3–5; ``scene_seed`` defaults to a draw from the env's seeded RNG); the target is
the one bowl the command's words fit (otherwise ``ValueError``), as in ``cargo xtask run``.
``options={"condition": "command", "scene": info["scene"], "instruction": "..."}`` runs a
command on a given scene (its ``target`` is the bowl that counts).

Observations, actions, rewards
------------------------------
Observation: ``{"image": uint8 (H, W, 3), "instruction": str, "joints": float32 (7,)}``
(6 joint angles in radians and the gripper, 1 closed … 0 open).
The image returned by ``reset`` is the one the policy was trained on: table and bowls
only, without the arm and the cube (``mpn_sim::render``). The images returned by ``step``
are live renders of the current state with the arm and the cube (``World::render``);
``render()`` (``render_mode="rgb_array"``) is the live render too.

``action_mode="trajectory"``: one step, the action is a (T, 7) joint trajectory sampled
every ``dt`` seconds (any T in 2..=10000; ``action_space`` advertises the MPN's T = 200), or
a dict with ``"trajectory"`` and optionally ``"dt"`` (what :class:`mpn.MpnPolicy` returns).
It is executed by ``mpn_sim::execute``'s rules; the episode ends with that step.

``action_mode="joint_position"``: one 7-vector target per control step (``dt`` apart;
``mpn_sim::World::step``). Reset commands the start configuration as sample 0; the cube is
released when the gripper channel drops below 0.5. ``terminated`` when the outcome is
decided (the cube rests, fell, or diverged); ``truncated`` after ``max_steps`` steps, when the
episode is judged as it stands (``World::finish``: a released cube settles, a held one
counts as never released).

A trajectory or target that the simulator would reject (wrong shape, NaN, a joint past its
limit) raises ``ValueError``. ``reward`` is 1.0 when the cube ends in the target bowl, else 0.
``info`` holds ``condition``, ``index``, ``eval_seed``, ``scene_seed``, ``scene`` (a dict:
bowls, target, start_joints, seed — what :class:`mpn.ScriptedPolicy` needs), ``target``,
and once decided the outcome: ``success``, ``failure`` (reason or None), ``failure_detail``,
``landed_in``, ``landing`` ([x, y, z] m), ``target_error_cm``, ``release_time``,
``time_to_rest``.
"""

from __future__ import annotations

import copy
import string

import gymnasium
import numpy as np
from gymnasium import spaces

from . import _mpn

#: Sample period of the demonstrations and of the MPN's trajectories, seconds.
DEFAULT_DT = 0.025
#: Samples of the MPN's trajectories.
DEFAULT_STEPS = 200
#: Longest command, characters (``mpn_eval::MAX_SENTENCE_CHARS``).
MAX_INSTRUCTION_CHARS = 2048
#: Characters of a normalized command (lowercase, ASCII punctuation removed).
INSTRUCTION_CHARSET = string.ascii_lowercase + string.digits + " "

_OPTION_KEYS = {"condition", "index", "instruction", "scene_seed", "bowls", "scene"}


def _image_size(image_size):
    if isinstance(image_size, (int, np.integer)):
        return int(image_size), int(image_size)
    h, w = image_size
    return int(h), int(w)


class BinningEnv(gymnasium.Env):
    """Drop the held cube into the bowl a typed command names (see the module docs)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": round(1 / DEFAULT_DT)}

    def __init__(
        self,
        action_mode: str = "trajectory",
        condition: str = "color",
        image_size=96,
        dt: float = DEFAULT_DT,
        max_steps: int = 400,
        trajectory_steps: int = DEFAULT_STEPS,
        render_mode: str | None = None,
    ):
        if action_mode not in ("trajectory", "joint_position"):
            raise ValueError(
                f"invalid `action_mode`: {action_mode!r}; expected 'trajectory' or 'joint_position'"
            )
        if condition not in _mpn.CONDITIONS and condition != "command":
            raise ValueError(
                f"invalid `condition`: unknown condition `{condition}`; expected one of "
                + ", ".join(_mpn.CONDITIONS)
                + " or command"
            )
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"invalid `render_mode`: {render_mode!r}; expected None or 'rgb_array'")
        if not (isinstance(max_steps, (int, np.integer)) and max_steps >= 2):
            raise ValueError(f"invalid `max_steps`: {max_steps!r}; expected an int >= 2")
        self.action_mode = action_mode
        self.condition = condition
        self.height, self.width = _image_size(image_size)
        if not (1 <= self.height <= 2048 and 1 <= self.width <= 2048):
            raise ValueError(f"invalid `image_size`: {image_size!r}; expected 1..=2048 pixels")
        self.dt = float(dt)
        self.max_steps = int(max_steps)
        self.render_mode = render_mode
        limits = np.array(_mpn.Episode.joint_limits(), dtype=np.float64)
        low = np.append(limits[:, 0], 0.0).astype(np.float32)
        high = np.append(limits[:, 1], 1.0).astype(np.float32)
        self.observation_space = spaces.Dict(
            {
                "image": spaces.Box(0, 255, (self.height, self.width, 3), np.uint8),
                "instruction": spaces.Text(
                    MAX_INSTRUCTION_CHARS, min_length=1, charset=INSTRUCTION_CHARSET
                ),
                "joints": spaces.Box(low, high, (7,), np.float32),
            }
        )
        if action_mode == "trajectory":
            t = int(trajectory_steps)
            self.action_space = spaces.Box(
                np.tile(low, (t, 1)), np.tile(high, (t, 1)), (t, 7), np.float32
            )
        else:
            self.action_space = spaces.Box(low, high, (7,), np.float32)
        self._eval_seed = 0
        self._next_index = 0
        self._episode = None
        self._info = {}
        self._done = True
        self._closed = False

    # -- episode set-up ------------------------------------------------------------------

    def _new_episode(self, opts):
        condition = opts.get("condition", self.condition)
        h, w = self.height, self.width
        if condition == "command":
            if "index" in opts:
                raise ValueError("invalid `index`: only for evaluation conditions")
            instruction = opts.get("instruction")
            if not isinstance(instruction, str):
                raise ValueError("invalid `instruction`: condition 'command' needs a str")
            if "scene" in opts:
                if "bowls" in opts or "scene_seed" in opts:
                    raise ValueError("invalid `scene`: give a scene or scene_seed/bowls, not both")
                ep = _mpn.Episode.custom(opts["scene"], instruction, h, w)
                return ep, {"condition": condition, "index": None, "scene_seed": ep.scene["seed"]}
            scene_seed = opts.get("scene_seed")
            if scene_seed is None:
                scene_seed = int(self.np_random.integers(0, 2**63 - 1))
            ep = _mpn.Episode.command(int(scene_seed), opts.get("bowls"), instruction, h, w)
            return ep, {"condition": condition, "index": None, "scene_seed": int(scene_seed)}
        for key in ("instruction", "scene_seed", "bowls", "scene"):
            if key in opts:
                raise ValueError(
                    f"invalid `{key}`: evaluation condition `{condition}` fixes the scene and "
                    "command; use condition='command' for your own"
                )
        index = opts.get("index", self._next_index)
        if not isinstance(index, (int, np.integer)) or index < 0:
            raise ValueError(f"invalid `index`: {index!r}; expected an int >= 0")
        ep = _mpn.Episode.scenario(condition, self._eval_seed, int(index), h, w)
        self._next_index = int(index) + 1
        return ep, {"condition": condition, "index": int(index), "scene_seed": ep.scene["seed"]}

    def _obs(self, image, joints):
        return {"image": image, "instruction": self._episode.instruction, "joints": joints}

    def _check_open(self):
        if self._closed:
            raise RuntimeError("the environment is closed")

    # -- gymnasium API -------------------------------------------------------------------

    def reset(self, *, seed=None, options=None):
        """Starts an episode (see the module docs for ``seed`` and ``options``)."""
        self._check_open()
        super().reset(seed=seed)
        opts = dict(options or {})
        unknown = set(opts) - _OPTION_KEYS
        if unknown:
            raise ValueError(
                f"invalid `options`: unknown keys {sorted(unknown)}; expected some of "
                f"{sorted(_OPTION_KEYS)}"
            )
        if seed is not None:
            self._eval_seed = int(seed)
            self._next_index = 0
        episode, info = self._new_episode(opts)
        self._episode = episode
        if self.action_mode == "joint_position":
            episode.begin(self.dt)
        scene = episode.scene
        self._info = {
            **info,
            "eval_seed": self._eval_seed,
            "scene": scene,
            "target": episode.target,
        }
        self._done = False
        return self._obs(episode.image(), episode.start_state()), copy.deepcopy(self._info)

    def step(self, action):
        """One step: a whole trajectory or one joint-position target (see the docs)."""
        self._check_open()
        if self._episode is None or self._done:
            raise RuntimeError("the episode is over (or never started); call reset() first")
        ep = self._episode
        if self.action_mode == "trajectory":
            dt = self.dt
            if isinstance(action, dict):
                if "trajectory" not in action:
                    raise ValueError("invalid `action`: a dict action needs a `trajectory` entry")
                dt = float(action.get("dt", dt))
                action = action["trajectory"]
            outcome = ep.execute(action, dt)
            rows = np.asarray(action, dtype=np.float32)
            obs = self._obs(ep.live_image(), rows[-1].copy())
            return self._end(obs, outcome, truncated=False)
        ended = ep.step(action)
        joints = ep.joints()
        if ended or ep.steps() >= self.max_steps:
            obs = self._obs(ep.live_image(), joints)
            return self._end(obs, ep.finish(), truncated=not ended)
        return self._obs(ep.live_image(), joints), 0.0, False, False, copy.deepcopy(self._info)

    def _end(self, obs, outcome, truncated):
        self._done = True
        info = {**copy.deepcopy(self._info), **outcome}
        reward = 1.0 if outcome["success"] else 0.0
        return obs, reward, not truncated, truncated, info

    def render(self):
        """The live image (``render_mode="rgb_array"``), uint8 (H, W, 3); None otherwise."""
        self._check_open()
        if self.render_mode is None or self._episode is None:
            return None
        return self._episode.live_image()

    def close(self):
        """Releases the episode; later calls raise ``RuntimeError``."""
        self._episode = None
        self._closed = True
