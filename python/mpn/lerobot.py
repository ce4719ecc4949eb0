"""Export of an mpn dataset as a LeRobotDataset folder, format ``v2.1``.

Layout (LeRobot ``CODEBASE_VERSION = "v2.1"``, images stored in the parquet files rather
than as videos)::

    out/meta/info.json              fps, features, path templates, splits
    out/meta/tasks.jsonl            {"task_index", "task"} per distinct command
    out/meta/episodes.jsonl         {"episode_index", "tasks", "length"} per episode
    out/meta/episodes_stats.jsonl   {"episode_index", "stats"} per episode
    out/data/chunk-000/episode_000000.parquet   one row per frame

Frame ``t`` of an episode: ``observation.state`` = the demonstration's joints at sample
``t`` (6 angles in radians and the gripper, 1 closed … 0 open), ``action`` = the joints at
sample ``t + 1`` (the next joint-position target, as ``BinningEnv(action_mode=
"joint_position")`` takes it; the last frame repeats its state), ``observation.image`` =
the episode's camera image (the same for every frame: the MPN sees one image, taken before
the arm moves), PNG in the Hugging Face ``Image`` struct ``{bytes, path}``;
``timestamp = t · dt``; ``task_index`` names the command in ``tasks.jsonl``. Episodes are
numbered train first, then validation (``info.json``'s ``splits``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from . import _mpn

#: The LeRobot dataset format version written.
LEROBOT_CODEBASE_VERSION = "v2.1"
#: Episodes per chunk folder (LeRobot's default).
CHUNKS_SIZE = 1000
DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"


def _features(h, w, names):
    vec = {"dtype": "float32", "shape": [7], "names": list(names)}
    scalar = lambda dtype: {"dtype": dtype, "shape": [1], "names": None}  # noqa: E731
    return {
        "observation.image": {
            "dtype": "image",
            "shape": [h, w, 3],
            "names": ["height", "width", "channel"],
        },
        "observation.state": dict(vec),
        "action": dict(vec),
        "timestamp": scalar("float32"),
        "frame_index": scalar("int64"),
        "episode_index": scalar("int64"),
        "index": scalar("int64"),
        "task_index": scalar("int64"),
    }


def _hf_features():
    """The Hugging Face ``datasets`` features LeRobot stores in each parquet's metadata."""
    seq = {"feature": {"dtype": "float32", "_type": "Value"}, "length": 7, "_type": "Sequence"}
    value = lambda dtype: {"dtype": dtype, "_type": "Value"}  # noqa: E731
    return {
        "observation.image": {"_type": "Image"},
        "observation.state": seq,
        "action": seq,
        "timestamp": value("float32"),
        "frame_index": value("int64"),
        "episode_index": value("int64"),
        "index": value("int64"),
        "task_index": value("int64"),
    }


def _stats(x, axis=0, keepdims=False):
    x = np.asarray(x, dtype=np.float64)
    f = lambda v: np.asarray(v).tolist()  # noqa: E731
    return {
        "min": f(x.min(axis=axis, keepdims=keepdims)),
        "max": f(x.max(axis=axis, keepdims=keepdims)),
        "mean": f(x.mean(axis=axis, keepdims=keepdims)),
        "std": f(x.std(axis=axis, keepdims=keepdims)),
        "count": [int(x.shape[0])],
    }


def _image_stats(image, frames):
    # LeRobot's image statistics: per channel, values in [0, 1], shape (3, 1, 1).
    x = image.astype(np.float64).reshape(-1, 3) / 255.0
    s = {k: [[[v]] for v in np.asarray(fn(x, axis=0))] for k, fn in
         (("min", np.min), ("max", np.max), ("mean", np.mean), ("std", np.std))}
    s["count"] = [frames]
    return s


def _write_jsonl(path, rows):
    with open(path, "w", encoding="utf-8") as f:
        for r in rows:
            f.write(json.dumps(r) + "\n")


def export_lerobot(dir, out, max_episodes=None) -> Path:
    """Writes the demonstrations of the mpn dataset in ``dir`` as a LeRobotDataset ``v2.1``
    folder ``out`` (see the module docs); ``max_episodes`` keeps only the first ones.
    Needs ``pyarrow``. Returns ``out``."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("export_lerobot needs pyarrow: pip install pyarrow") from e
    data = _mpn.load_dataset(os.fspath(dir))
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f"{out}: exists and is not empty; choose a new directory")
    (out / "meta").mkdir(parents=True, exist_ok=True)
    splits, episodes = {}, []
    for name in ("train", "validation"):
        s = data[name]
        n = len(s["sentences"])
        start = len(episodes)
        episodes.extend((s, i) for i in range(n))
        splits[name] = f"{start}:{len(episodes)}"
    if max_episodes is not None:
        episodes = episodes[: int(max_episodes)]
        splits = {k: v for k, v in splits.items() if int(v.split(":")[0]) < len(episodes)}
        splits = {k: f"{v.split(':')[0]}:{min(int(v.split(':')[1]), len(episodes))}"
                  for k, v in splits.items()}
    tasks, task_rows, ep_rows, stat_rows = {}, [], [], []
    h = w = None
    dt = data["train"]["dt"]
    hf_meta = json.dumps({"info": {"features": _hf_features()}}).encode()
    frame0 = 0
    for e, (s, i) in enumerate(episodes):
        joints = np.asarray(s["joints"][i], dtype=np.float32)
        image = s["images"][i]
        h, w = image.shape[:2]
        t = joints.shape[0]
        sentence = s["sentences"][i]
        if sentence not in tasks:
            tasks[sentence] = len(tasks)
            task_rows.append({"task_index": tasks[sentence], "task": sentence})
        action = np.concatenate([joints[1:], joints[-1:]], axis=0)
        png = _mpn.encode_png(image)
        frames = np.arange(t, dtype=np.int64)
        state_type = pa.list_(pa.float32(), 7)
        table = pa.table(
            {
                "observation.image": pa.array(
                    [{"bytes": png, "path": None}] * t,
                    pa.struct([("bytes", pa.binary()), ("path", pa.string())]),
                ),
                "observation.state": pa.FixedSizeListArray.from_arrays(
                    pa.array(joints.reshape(-1)), 7).cast(state_type),
                "action": pa.FixedSizeListArray.from_arrays(
                    pa.array(action.reshape(-1)), 7).cast(state_type),
                "timestamp": pa.array((frames * dt).astype(np.float32)),
                "frame_index": pa.array(frames),
                "episode_index": pa.array(np.full(t, e, dtype=np.int64)),
                "index": pa.array(frames + frame0),
                "task_index": pa.array(np.full(t, tasks[sentence], dtype=np.int64)),
            }
        ).replace_schema_metadata({b"huggingface": hf_meta})
        path = out / DATA_PATH.format(episode_chunk=e // CHUNKS_SIZE, episode_index=e)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, path)
        ep_rows.append({"episode_index": e, "tasks": [sentence], "length": t})
        stat_rows.append(
            {
                "episode_index": e,
                "stats": {
                    "observation.image": _image_stats(image, t),
                    "observation.state": _stats(joints),
                    "action": _stats(action),
                    "timestamp": _stats((frames * dt)[:, None]),
                    "frame_index": _stats(frames[:, None]),
                    "episode_index": _stats(np.full((t, 1), e)),
                    "index": _stats((frames + frame0)[:, None]),
                    "task_index": _stats(np.full((t, 1), tasks[sentence])),
                },
            }
        )
        frame0 += t
    if h is None:
        h, w = data["manifest"]["image"]["height"], data["manifest"]["image"]["width"]
    info = {
        "codebase_version": LEROBOT_CODEBASE_VERSION,
        "robot_type": "ur5",
        "total_episodes": len(episodes),
        "total_frames": frame0,
        "total_tasks": len(tasks),
        "total_videos": 0,
        "total_chunks": (len(episodes) + CHUNKS_SIZE - 1) // CHUNKS_SIZE,
        "chunks_size": CHUNKS_SIZE,
        "fps": round(1.0 / dt),
        "splits": splits,
        "data_path": DATA_PATH,
        "video_path": None,
        "features": _features(int(h), int(w), data["manifest"]["dof_names"]),
    }
    (out / "meta" / "info.json").write_text(json.dumps(info, indent=4) + "\n")
    _write_jsonl(out / "meta" / "tasks.jsonl", task_rows)
    _write_jsonl(out / "meta" / "episodes.jsonl", ep_rows)
    _write_jsonl(out / "meta" / "episodes_stats.jsonl", stat_rows)
    return out
