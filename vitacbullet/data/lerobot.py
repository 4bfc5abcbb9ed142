"""LeRobot v3.0 datasets: ``vitacbullet export --format lerobot DATA --out DIR``, and ``train --data DIR``.

The ``lerobot`` package pins ``torch<2.11`` (lerobot 0.4.4), so it cannot install beside this project's
torch, and torchrl's ``LeRobotExperienceReplay`` needs it. So the documented v3.0 layout is written and
read here with pyarrow (``pip install -e ".[lerobot]"``):

- ``data/chunk-000/file-NNN.parquet``: one row per frame: ``observation.state`` (proprio),
  ``action``, the cameras and tactile images as ``image`` features (PNG bytes, lossless), TMC maps and
  the privileged and stage entries as extra features, and LeRobot's ``timestamp``, ``frame_index``,
  ``episode_index``, ``index``, ``task_index``; a new file every ~100 MB, at an episode's end;
- ``meta/info.json`` (``features`` with dtype, shape and names; ``fps`` = the control rate) and, under
  ``"vitacbullet"``, our meta.json and each feature's dataset key, so an import is exact;
- ``meta/stats.json`` (mean, std, min, max, count per feature; images per channel in [0, 1]),
  ``meta/tasks.parquet`` and ``meta/episodes/chunk-000/file-000.parquet``.

``load_lerobot(DIR)`` reads such a directory back into the frames ``load_dataset`` gives (same keys,
dtypes and values), so every policy trains on it. A LeRobot dataset that vitacbullet did not export has
no simulator task to act in; it is refused with that reason.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import torch
from tensordict import TensorDict
from tqdm import tqdm

from vitacbullet.errors import VitacError
from vitacbullet.io import read_json, write_json_atomic
from vitacbullet.schema import key_str, key_tuple

CODEBASE_VERSION = "v3.0"
FILE_MB = 100
DATA_FILE = "data/chunk-{chunk:03d}/file-{file:03d}.parquet"
EPISODES_FILE = "meta/episodes/chunk-000/file-000.parquet"
DEFAULT_FEATURES = ("timestamp", "frame_index", "episode_index", "index", "task_index")
INSTALL = 'pip install -e ".[lerobot]" (pyarrow)'


def _pyarrow():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise VitacError(f"LeRobot datasets need pyarrow, which is not installed; {INSTALL}") from None
    return pa, pq


def is_lerobot_dir(path) -> bool:
    return (Path(path) / "meta" / "info.json").exists() and not (Path(path) / "meta.json").exists()


def feature_name(key) -> str:
    """The LeRobot name of dataset key ``key`` (a tuple or ``a/b``)."""
    parts = key.split("/") if isinstance(key, str) else list(key)
    if parts[0] == "proprio":
        return "observation.state"
    if parts[0] == "pixels":
        return f"observation.images.{parts[1]}"
    if parts[0] == "tactile":
        return f"observation.images.tactile_{parts[1]}"
    if parts[0] in ("tmc", "flow"):
        return "observation." + ".".join(parts)
    return ".".join(parts)


def _frame_keys(td: TensorDict) -> list:
    return [k for k in td.keys(include_nested=True, leaves_only=True) if k not in ("episode", "step")]


def _is_image(key, value: torch.Tensor) -> bool:
    top = key[0] if isinstance(key, tuple) else key
    return top in ("pixels", "tactile") and value.dtype == torch.uint8 and value.dim() == 4


def _png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", img[..., ::-1] if img.shape[-1] == 3 else img)
    if not ok:
        raise VitacError("could not encode an image as PNG for the LeRobot export")
    return buf.tobytes()


def _column(pa, value: torch.Tensor):
    """A pyarrow column for (N, *shape) values: scalars as is, arrays as nested fixed-size lists."""
    arr = value.numpy()
    if arr.ndim == 1:
        return pa.array(arr)
    col = pa.array(arr.reshape(-1))
    for n in reversed(arr.shape[1:]):
        col = pa.FixedSizeListArray.from_arrays(col, int(n))
    return col


def _stats(value: torch.Tensor, image: bool) -> dict:
    x = value.float()
    if image:  # LeRobot's convention: per channel, in [0, 1], shaped (C, 1, 1)
        x = (x / 255.0).flatten(0, -2)
        f = {"mean": x.mean(0), "std": x.std(0, unbiased=False), "min": x.amin(0), "max": x.amax(0)}
        return {k: v.reshape(-1, 1, 1).tolist() for k, v in f.items()} | {"count": [int(value.shape[0])]}
    f = {"mean": x.mean(0), "std": x.std(0, unbiased=False), "min": x.amin(0), "max": x.amax(0)}
    return {k: (v.tolist() if v.dim() else [float(v)]) for k, v in f.items()} | {"count": [int(value.shape[0])]}


def _dtype(value: torch.Tensor) -> str:
    return str(value.dtype).replace("torch.", "")


def export_lerobot(td: TensorDict, meta: dict, out, source=None, progress: bool = True) -> dict:
    """Write the frames ``td`` and ``meta`` of a dataset (``load_dataset``) as a LeRobot v3.0 dataset in
    ``out`` (module docstring); returns info.json. It is written into ``out.partial`` and renamed at the
    end, so a killed export leaves no half dataset."""
    pa, pq = _pyarrow()
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise VitacError(f"{out} is not empty; choose a new --out for the LeRobot dataset")
    n = td.batch_size[0]
    episode = td["episode"].numpy()
    starts = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]])
    ends = np.r_[starts[1:], n]
    fps = float(meta.get("control_hz") or 20.0)
    task = str(meta.get("task"))
    keys = _frame_keys(td)
    features, key_of, stats, shapes = {}, {}, {}, {}
    for k in keys:
        v = td.get(k)
        name = feature_name(k)
        key_of[name] = key_str(k)
        shapes[name] = list(v.shape[1:])  # exact (LeRobot writes a scalar as shape [1])
        if _is_image(k, v):
            features[name] = {"dtype": "image", "shape": list(v.shape[1:]), "names": ["height", "width", "channel"]}
        else:
            features[name] = {"dtype": _dtype(v), "shape": list(v.shape[1:]) or [1], "names": None}
        stats[name] = _stats(v, features[name]["dtype"] == "image")
    for name, dt in zip(DEFAULT_FEATURES, ("float32", "int64", "int64", "int64", "int64")):
        features[name] = {"dtype": dt, "shape": [1], "names": None}

    tmp = out.with_name(out.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    # episode index as LeRobot wants it: 0..E-1 in order (our ids already are; renumbered to be sure)
    ep_index = np.zeros(n, dtype=np.int64)
    for i, (s, e) in enumerate(zip(starts, ends)):
        ep_index[s:e] = i
    frame_index = td["step"].numpy().astype(np.int64)
    episodes, file_no, rows_in_file, bytes_in_file, file_start = [], 0, [], 0, 0
    bar = tqdm(total=len(starts), desc="export lerobot", unit="ep", disable=not progress)

    def flush(rows):
        nonlocal file_no
        lo, hi = rows[0][0], rows[-1][1]
        cols = {}
        for k in keys:
            name, v = feature_name(k), td.get(k)[lo:hi]
            if features[name]["dtype"] == "image":
                cols[name] = pa.array([{"bytes": _png(img), "path": None} for img in v.numpy()],
                                      type=pa.struct([("bytes", pa.binary()), ("path", pa.string())]))
            else:
                cols[name] = _column(pa, v)
        cols["timestamp"] = pa.array((frame_index[lo:hi] / fps).astype(np.float32))
        cols["frame_index"] = pa.array(frame_index[lo:hi])
        cols["episode_index"] = pa.array(ep_index[lo:hi])
        cols["index"] = pa.array(np.arange(lo, hi, dtype=np.int64))
        cols["task_index"] = pa.array(np.zeros(hi - lo, dtype=np.int64))
        f = tmp / DATA_FILE.format(chunk=0, file=file_no)
        f.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.table(cols), f)
        file_no += 1

    per_frame = sum(td.get(k)[:1].numel() * td.get(k).element_size() for k in keys)
    for i, (s, e) in enumerate(zip(starts, ends)):
        rows_in_file.append((int(s), int(e)))
        bytes_in_file += per_frame * int(e - s)
        episodes.append({"episode_index": i, "tasks": [task], "length": int(e - s), "data/chunk_index": 0,
                         "data/file_index": file_no, "dataset_from_index": int(s), "dataset_to_index": int(e),
                         "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
        if bytes_in_file > FILE_MB * 2 ** 20 or i == len(starts) - 1:
            flush(rows_in_file)
            rows_in_file, bytes_in_file = [], 0
        bar.update(1)
    bar.close()
    pq.write_table(pa.Table.from_pylist(episodes), tmp / EPISODES_FILE)
    tasks = pa.table({"task": [task], "task_index": pa.array([0], pa.int64())})
    pandas_meta = {"index_columns": ["task"], "column_indexes": [], "pandas_version": "2.2.3",
                   "columns": [{"name": "task", "field_name": "task", "pandas_type": "unicode",
                                "numpy_type": "object", "metadata": None},
                               {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
                                "numpy_type": "int64", "metadata": None}]}
    tasks = tasks.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})
    pq.write_table(tasks, tmp / "meta" / "tasks.parquet")
    info = {"codebase_version": CODEBASE_VERSION, "robot_type": "vitacbullet_gripper",
            "total_episodes": len(starts), "total_frames": int(n), "total_tasks": 1, "chunks_size": 1000,
            "data_files_size_in_mb": FILE_MB, "video_files_size_in_mb": 200, "fps": fps,
            "splits": {"train": f"0:{len(starts)}"}, "data_path": DATA_FILE.replace("{chunk", "{chunk_index")
                                                                        .replace("{file", "{file_index"),
            "video_path": None, "features": features,
            "vitacbullet": {"meta": meta, "keys": key_of, "shapes": shapes, "source": None if source is None else str(source)}}
    write_json_atomic(tmp / "meta" / "info.json", info)
    write_json_atomic(tmp / "meta" / "stats.json", stats)
    if out.exists():
        out.rmdir()
    tmp.rename(out)
    return info


def _decode(pa, col, feature: dict, rows: int) -> np.ndarray:
    """One column of ``rows`` frames as the numpy array of its feature (images decoded from PNG)."""
    if feature["dtype"] == "image":
        imgs = [cv2.imdecode(np.frombuffer(c["bytes"], np.uint8), cv2.IMREAD_UNCHANGED) for c in col.to_pylist()]
        return np.stack([im[..., ::-1] if im.ndim == 3 else im[..., None] for im in imgs])
    flat = col.combine_chunks()
    nested = pa.types.is_fixed_size_list(flat.type)
    while pa.types.is_fixed_size_list(flat.type):
        flat = flat.flatten()
    shape = [int(x) for x in feature["shape"]]
    return np.array(flat.to_numpy(zero_copy_only=False).reshape(rows, *(shape if nested or shape != [1] else [])))


def load_lerobot(path) -> tuple[TensorDict, dict]:
    """``(td, meta)`` of a LeRobot v3.0 directory that ``export_lerobot`` wrote (as ``load_dataset``)."""
    pa, pq = _pyarrow()
    path = Path(path)
    info = read_json(path / "meta" / "info.json", what="LeRobot dataset info")
    if not isinstance(info, dict) or info.get("codebase_version") != CODEBASE_VERSION:
        got = info.get("codebase_version") if isinstance(info, dict) else None
        raise VitacError(f"LeRobot dataset {path} has codebase version {got!r}; vitacbullet reads {CODEBASE_VERSION} "
                         "(convert it with lerobot's conversion script)")
    ours = info.get("vitacbullet")
    if not isinstance(ours, dict) or not isinstance(ours.get("keys"), dict):
        raise VitacError(f"LeRobot dataset {path} was not exported by vitacbullet (its info.json has no "
                         "'vitacbullet' entry), so it names no simulator task to train and evaluate in; "
                         "export our demos with `vitacbullet export --format lerobot`")
    files = sorted((path / "data").rglob("*.parquet"))
    if not files:
        raise VitacError(f"LeRobot dataset {path} has no data/*.parquet files; export it again")
    feats = info.get("features", {})
    # one file at a time into preallocated tensors: the whole table at once would hold its arrow form,
    # its numpy copy and the tensors together
    shapes = {**{n: [] for n in ("episode_index", "frame_index")}, **ours.get("shapes", {})}
    try:
        sizes = [pq.ParquetFile(f).metadata.num_rows for f in files]
        n = sum(sizes)
        out = {name: torch.empty((n, *shapes.get(name, feats[name]["shape"])),
                                 dtype=torch.uint8 if feats[name]["dtype"] == "image" else getattr(torch, feats[name]["dtype"]))
               for name in [*ours["keys"], "episode_index", "frame_index"]}
        start = 0
        for f, rows in zip(files, sizes):
            table = pq.read_table(f, columns=list(out))
            for name, dest in out.items():
                dest[start:start + rows] = torch.from_numpy(_decode(pa, table.column(name), feats[name], rows)
                                                            ).reshape(rows, *dest.shape[1:])
            start += rows
            del table
    except VitacError:
        raise
    except Exception as e:  # pyarrow, numpy and torch raise several types for a damaged or mismatched file
        raise VitacError(f"LeRobot dataset {path}: a data file is corrupt or does not match its info.json "
                         f"({type(e).__name__}: {e}); export it again") from None
    td = TensorDict({}, batch_size=[n])
    for name, key in ours["keys"].items():
        td.set(key_tuple(key), out[name])
    td.set("episode", out["episode_index"].long())
    td.set("step", out["frame_index"].long())
    return td, dict(ours.get("meta") or {})
