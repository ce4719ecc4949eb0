"""load_dataset (numpy per split), its errors, and the LeRobot v2.1 export read back."""

import json
import shutil

import numpy as np
import pytest

import mpn


def test_load_dataset_gives_numpy_arrays_per_split(tiny_dataset):
    d = mpn.load_dataset(tiny_dataset)
    train, val = d["train"], d["validation"]
    assert train["images"].shape == (10, 64, 64, 3) and train["images"].dtype == np.uint8
    assert train["joints"].shape == (10, 200, 7) and train["joints"].dtype == np.float32
    assert val["joints"].shape[0] == 2 and len(val["sentences"]) == 2
    assert train["bowls"].shape == (10, 6, 6) and train["scene_seeds"].dtype == np.uint64
    assert np.allclose(train["start_joints"], train["joints"][:, 0, :6])
    assert d["manifest"]["format"] == "mpn-dataset" and train["dt"] == 0.025
    assert all(isinstance(s, str) for s in train["sentences"])


def test_missing_and_corrupt_datasets(tmp_path, tiny_dataset):
    with pytest.raises(FileNotFoundError, match="manifest.json"):
        mpn.load_dataset(tmp_path / "none")
    bad = tmp_path / "bad"
    shutil.copytree(tiny_dataset, bad)
    shard = sorted(bad.glob("shard-*.safetensors"))[0]
    raw = bytearray(shard.read_bytes())
    raw[-1] ^= 0xFF
    shard.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="sha256"):
        mpn.load_dataset(bad)
    (bad / "manifest.json").write_text("[]")
    with pytest.raises(ValueError, match="format"):
        mpn.load_dataset(bad)


def test_generate_dataset_arguments():
    with pytest.raises(ValueError, match="preset"):
        mpn.generate_dataset("/tmp/never", preset="huge")
    with pytest.raises(ValueError, match="validation"):
        mpn.generate_dataset("/tmp/never", validation=3)


def test_export_lerobot_reads_back(tmp_path, tiny_dataset):
    pq = pytest.importorskip("pyarrow.parquet")
    d = mpn.load_dataset(tiny_dataset)
    out = mpn.export_lerobot(tiny_dataset, tmp_path / "lerobot")
    info = json.loads((out / "meta/info.json").read_text())
    assert info["codebase_version"] == mpn.LEROBOT_CODEBASE_VERSION == "v2.1"
    assert info["total_episodes"] == 12 and info["total_frames"] == 12 * 200
    assert info["fps"] == 40 and info["splits"] == {"train": "0:10", "validation": "10:12"}
    assert info["features"]["observation.image"]["shape"] == [64, 64, 3]
    tasks = [json.loads(l) for l in (out / "meta/tasks.jsonl").read_text().splitlines()]
    episodes = [json.loads(l) for l in (out / "meta/episodes.jsonl").read_text().splitlines()]
    stats = [json.loads(l) for l in (out / "meta/episodes_stats.jsonl").read_text().splitlines()]
    assert len(episodes) == len(stats) == 12 and len(tasks) == info["total_tasks"]
    task_of = {t["task_index"]: t["task"] for t in tasks}
    sentences = d["train"]["sentences"] + d["validation"]["sentences"]
    joints = np.concatenate([d["train"]["joints"], d["validation"]["joints"]])
    images = np.concatenate([d["train"]["images"], d["validation"]["images"]])
    index = 0
    for e in (0, 11):
        path = out / info["data_path"].format(episode_chunk=0, episode_index=e)
        t = pq.read_table(path)
        assert b"huggingface" in t.schema.metadata
        assert t.num_rows == 200 and episodes[e]["tasks"] == [sentences[e]]
        state = np.array(t.column("observation.state").to_pylist(), dtype=np.float32)
        action = np.array(t.column("action").to_pylist(), dtype=np.float32)
        assert np.array_equal(state, joints[e])
        assert np.array_equal(action[:-1], joints[e][1:])
        assert t.column("frame_index").to_pylist() == list(range(200))
        assert set(t.column("episode_index").to_pylist()) == {e}
        assert t.column("index").to_pylist()[0] == e * 200
        assert task_of[t.column("task_index")[0].as_py()] == sentences[e]
        assert np.isclose(t.column("timestamp")[199].as_py(), 199 * 0.025)
        png = t.column("observation.image")[0].as_py()["bytes"]
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
        assert stats[e]["stats"]["observation.state"]["count"] == [200]
    # The image decodes to the dataset's image (via the stdlib: PNG = zlib rows + filters).
    assert decode_png(png).tolist() == images[11].tolist()
    with pytest.raises(FileExistsError):
        mpn.export_lerobot(tiny_dataset, out)


def decode_png(data):
    import struct
    import zlib

    pos, idat, w, h = 8, b"", 0, 0
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            w, h = struct.unpack(">II", body[:8])
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    raw = zlib.decompress(idat)
    stride = w * 3
    out = np.zeros((h, stride), dtype=np.int32)
    for r in range(h):
        f, line = raw[r * (stride + 1)], np.frombuffer(raw, np.uint8, stride, r * (stride + 1) + 1)
        line = line.astype(np.int32)
        prev = out[r - 1] if r else np.zeros(stride, np.int32)
        cur = np.zeros(stride, np.int32)
        for i in range(stride):
            a = cur[i - 3] if i >= 3 else 0
            b = prev[i]
            c = prev[i - 3] if i >= 3 else 0
            if f == 0:
                p = 0
            elif f == 1:
                p = a
            elif f == 2:
                p = b
            elif f == 3:
                p = (a + b) // 2
            else:
                pa, pb, pc = abs(b - c), abs(a - c), abs(a + b - 2 * c)
                p = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
            cur[i] = (line[i] + p) % 256
        out[r] = cur
    return out.reshape(h, w, 3).astype(np.uint8)
