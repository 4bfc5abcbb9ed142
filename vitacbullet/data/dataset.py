"""Demo datasets for training: load (with clear errors), split by episode, precompute action chunks, sample.

The on-disk format is the contract in docs/dataset.md: ``DIR/data`` (a TensorDict memmap, batch [N] = all
frames of all episodes in episode order) and ``DIR/meta.json``.

Sampling follows the torchrl note (§5): action chunks and their ``is_pad`` masks are precomputed
once, and a ``TensorDictReplayBuffer`` over a ``TensorStorage`` samples single frames with a
``RandomSampler``; that reads one image per key per sample instead of K (about 10× cheaper than a
SliceSampler). The storage wraps memmap views, so images stay on disk until sampled.

Keys in JSON (config.json, meta) are written ``"pixels/third"``; ``key_str``/``key_tuple`` convert.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.data import RandomSampler, TensorDictReplayBuffer, TensorStorage

from vitacbullet.data.lerobot import is_lerobot_dir, load_lerobot
from vitacbullet.errors import VitacError
from vitacbullet.schema import key_str, key_tuple  # noqa: F401 (imported from here by many modules)
from vitacbullet.io import read_json

REQUIRED_KEYS = ("action", "proprio", "episode", "step")


def load_dataset(path) -> tuple[TensorDict, dict]:
    """Return ``(td, meta)`` for a dataset directory; every problem is a VitacError naming the file."""
    path = Path(path)
    if not path.is_dir():
        raise VitacError(f"dataset directory {path} does not exist; record one with `vitacbullet demos --out {path}`")
    data_dir = path / "data"
    if is_lerobot_dir(path):  # a LeRobot v3.0 export (data/lerobot.py), read into memory
        td, meta = load_lerobot(path)
    else:
        meta = read_json(path / "meta.json", what="dataset metadata")
        if not isinstance(meta, dict):
            raise VitacError(f"dataset metadata {path / 'meta.json'} is not a JSON object; re-record the dataset")
        if not (data_dir / "meta.json").exists():
            raise VitacError(f"dataset memmap {data_dir} is missing (no {data_dir / 'meta.json'}); "
                             "re-record the dataset with `vitacbullet demos`")
        _check_memmap_files(data_dir)
        td = load_memmap(data_dir, "dataset memmap", "re-record the dataset")
    for k in REQUIRED_KEYS:
        if k not in td.keys():
            raise VitacError(f"dataset {data_dir} has no {k!r} entry; it does not follow the dataset contract "
                             "(docs/dataset.md); re-record it")
    frames = meta.get("frames")
    if frames is not None and int(frames) != td.batch_size[0]:
        raise VitacError(f"dataset {path}: meta.json says {frames} frames but {data_dir} holds "
                         f"{td.batch_size[0]}; the dataset is incomplete, re-record it")
    ep = td["episode"]
    if ep.numel() == 0:
        raise VitacError(f"dataset {path} is empty; record at least one episode")
    if bool((ep[1:] < ep[:-1]).any()):
        raise VitacError(f"dataset {path}: frames are not in episode order; re-record the dataset")
    return td, meta


# The files tensordict 0.15 writes a non-tensor leaf to when it is not JSON: pickles, which run code
# when loaded. Named only for the error message: ``allow_pickle=False`` is what refuses them.
_PICKLE_FILES = ("other.pickle", "pickle.pkl")


def load_memmap(data_dir, what: str, fix: str) -> TensorDict:
    """``TensorDict.load_memmap`` that never unpickles: datasets are shared between labs, and a pickled
    non-tensor leaf would run its code here, before any validation. Every failure is a one-line
    VitacError naming ``what`` and ``data_dir`` and ending in ``fix``."""
    data_dir = Path(data_dir)
    pickled = sorted(str(f.relative_to(data_dir)) for name in _PICKLE_FILES for f in data_dir.rglob(name))
    if pickled:
        raise _pickle_refused(what, data_dir, ", ".join(pickled), fix)
    try:
        return TensorDict.load_memmap(data_dir, allow_pickle=False)
    except Exception as e:  # tensordict raises many types for a damaged memmap
        if isinstance(e, RuntimeError) and "pickle" in str(e).lower():  # a pickle the scan did not know by name
            raise _pickle_refused(what, data_dir, "a pickled entry", fix) from None
        raise VitacError(f"{what} {data_dir} is corrupt or truncated ({type(e).__name__}: {e}); {fix}") from None


def _pickle_refused(what: str, data_dir: Path, files: str, fix: str) -> VitacError:
    return VitacError(f"{what} {data_dir} holds pickled non-tensor data ({files}), which can run code when "
                      f"loaded, so it is not loaded; {fix} (entries must be tensors, or JSON values)")


def _check_memmap_files(data_dir: Path) -> None:
    """Check each memmap file's size against tensordict's meta.json BEFORE loading: loading re-extends a
    truncated file with zeros (verified), which would silently train on blank frames."""
    meta_file = data_dir / "meta.json"
    meta = read_json(meta_file, what="dataset memmap metadata")
    for name, entry in meta.items():
        if not isinstance(entry, dict):
            continue
        if entry.get("type") == "TensorDict" or (data_dir / name / "meta.json").exists() and "shape" not in entry:
            _check_memmap_files(data_dir / name)
        elif "shape" in entry and "dtype" in entry:
            f = data_dir / f"{name}.memmap"
            try:
                itemsize = getattr(torch, str(entry["dtype"]).replace("torch.", "")).itemsize
                numel = 1
                for n in entry["shape"]:
                    numel *= int(n)
            except (AttributeError, TypeError, ValueError):
                raise VitacError(f"dataset memmap metadata {meta_file} is corrupt (entry {name!r}); "
                                 "re-record the dataset") from None
            have = os.path.getsize(f) if f.exists() else None
            if have is None or have < numel * itemsize:
                raise VitacError(f"dataset memmap {f} is truncated or missing ({have} of {numel * itemsize} "
                                 "bytes); re-record the dataset")


def dataset_info(td: TensorDict, meta: dict) -> dict:
    """What a policy needs to build itself: task, per-key shapes (per frame), proprio/action dims."""
    shapes = {}
    for k in td.keys(include_nested=True, leaves_only=True):
        if (isinstance(k, tuple) and k[0] in ("privileged", "stage")) or k in ("episode", "step"):
            continue
        shapes[key_str(k)] = list(td.get(k).shape[1:])
    return {"task": meta.get("task"), "sensor": meta.get("sensor"), "control_hz": meta.get("control_hz"),
            "shapes": shapes, "proprio_dim": int(td["proprio"].shape[-1]), "action_dim": int(td["action"].shape[-1]),
            "episodes": int(td["episode"][-1]) + 1 if td.batch_size[0] else 0}


def episode_bounds(episode: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-frame (start, end) frame indices of its episode, end exclusive. Frames are in episode order."""
    n = episode.shape[0]
    change = torch.ones(n, dtype=torch.bool)
    change[1:] = episode[1:] != episode[:-1]
    starts_at = torch.nonzero(change).flatten()
    ends_at = torch.cat([starts_at[1:], torch.tensor([n])])
    ep_id = torch.cumsum(change.long(), 0) - 1
    return starts_at[ep_id], ends_at[ep_id]


def split_by_episode(td: TensorDict, val_fraction: float = 0.1) -> tuple[TensorDict, TensorDict | None]:
    """Training frames and validation frames as contiguous memmap views (no copy).

    The LAST ``round(val_fraction·E)`` episodes (at least one when E ≥ 2) are held out: episodes are
    recorded from independent seeds, so the last ones are as random a choice as any, and a contiguous
    split keeps both parts zero-copy views of the memmap. One episode -> no validation split.
    """
    ep = td["episode"]
    uniq = torch.unique_consecutive(ep)
    e = len(uniq)
    n_val = 0 if e < 2 or val_fraction <= 0 else max(1, round(val_fraction * e))
    if n_val == 0:
        return td, None
    first_val = int(torch.nonzero(ep == uniq[e - n_val]).flatten()[0])
    return td[:first_val], td[first_val:]


def action_chunks(action: torch.Tensor, episode: torch.Tensor, chunk: int, offset: int = 0,
                  valid: torch.Tensor | None = None):
    """``chunk[t, i] = action[t + offset + i]`` within t's episode; ``is_pad`` marks steps outside it, and
    with ``valid`` (a dataset's ``action_valid``) also the steps whose action is no label to imitate.

    Padded entries outside the episode repeat the nearest valid action (their value never reaches the loss:
    they are masked). A negative ``offset`` gives past actions (Diffusion Policy predicts from t − n_obs + 1).
    """
    start, end = episode_bounds(episode)
    idx = torch.arange(action.shape[0])[:, None] + offset + torch.arange(chunk)[None, :]
    is_pad = (idx < start[:, None]) | (idx >= end[:, None])
    idx = torch.maximum(torch.minimum(idx, end[:, None] - 1), start[:, None])
    if valid is not None:
        is_pad = is_pad | ~valid.bool().reshape(-1)[idx]
    return action[idx], is_pad


def _chunks(td: TensorDict, spec: "BatchSpec"):
    """``action_chunks`` of a dataset, masked by its ``action_valid`` where it records one."""
    valid = td.get("action_valid").clone() if "action_valid" in td.keys() else None
    return action_chunks(td["action"].clone(), td["episode"].clone(), spec.chunk_size, spec.action_offset, valid)


def history_index(episode: torch.Tensor, horizon: int) -> torch.Tensor:
    """(N, horizon) frame indices t−horizon+1 … t, clamped to the episode's first frame (repeat-pad)."""
    start, _ = episode_bounds(episode)
    idx = torch.arange(episode.shape[0])[:, None] - torch.arange(horizon - 1, -1, -1)[None, :]
    return torch.maximum(idx, start[:, None])


@dataclass
class BatchSpec:
    """What the training loop must feed a policy (read from the policy's config)."""
    obs_keys: list  # keys as tuples/str
    chunk_size: int
    action_offset: int = 0
    obs_horizon: int = 1
    ref_keys: list = field(default_factory=list)  # keys whose episode-first frame the batch also carries

    @classmethod
    def from_config(cls, config: dict) -> "BatchSpec":
        return cls([key_tuple(k) for k in config["obs_keys"]], int(config["chunk_size"]),
                   int(config.get("action_offset", 0)), int(config.get("obs_horizon", 1)),
                   [key_tuple(k) for k in config.get("ref_keys", [])])


def first_frame_key(key: tuple) -> tuple:
    """Where a batch carries the episode's first frame of ``key``: ("tactile", "left") -> ("tactile_first", "left")."""
    return (f"{key[0]}_first", *key[1:])


def add_first_frames(batch: TensorDict, td: TensorDict, frames: torch.Tensor, ref_keys, starts=None) -> TensorDict:
    """Set ``first_frame_key(k)`` in ``batch`` to the first frame of each of ``frames``' episodes in ``td``.

    A reference frame is what a real tactile pipeline subtracts (the gel before contact); offline it is the
    episode's first frame, online ``ChunkPolicy`` keeps the first frame after each reset (the same thing).
    """
    if not ref_keys:
        return batch
    if starts is None:
        starts, _ = episode_bounds(td["episode"])
    first = starts[frames.long()]
    for k in ref_keys:
        batch.set(first_frame_key(k), td.get(k)[first])
    return batch


class ChunkSampler:
    """Random single-frame batches with precomputed ``action_chunk`` (B, K, A) and ``action_is_pad`` (B, K).

    With ``obs_horizon > 1`` the observation keys come back with a time dim (B, T_o, ...), oldest first,
    repeat-padded at episode starts.
    """

    def __init__(self, td: TensorDict, spec: BatchSpec, batch_size: int, generator: torch.Generator):
        missing = [k for k in spec.obs_keys if k not in td.keys(include_nested=True)]
        if missing:
            raise VitacError(f"the dataset has no {', '.join(key_str(k) for k in missing)} entries that this policy "
                             "needs; re-record the dataset (`vitacbullet demos`, with --flows for the cumulative "
                             "tactile representation) or choose another policy/option")
        self.spec, self.td = spec, td
        chunk, is_pad = _chunks(td, spec)
        store = td.select(*spec.obs_keys, "action", "episode", "step")  # memmap views, no copy
        store = store.clone(recurse=False)
        store.set("action_chunk", chunk)
        store.set("action_is_pad", is_pad)
        self._hist = history_index(td["episode"].clone(), spec.obs_horizon) if spec.obs_horizon > 1 else None
        self._obs = td.select(*spec.obs_keys) if self._hist is not None else None
        self.generator = generator
        self._starts = episode_bounds(td["episode"].clone())[0] if spec.ref_keys else None
        self.rb = TensorDictReplayBuffer(storage=TensorStorage(store), sampler=RandomSampler(),
                                         batch_size=batch_size, generator=generator)

    def __len__(self) -> int:
        return self.td.batch_size[0]

    def sample(self) -> TensorDict:
        batch = self.rb.sample()
        if self._hist is not None:
            hidx = self._hist[batch["index"]]  # (B, T_o)
            hist = self._obs[hidx.flatten()].reshape(*hidx.shape)
            batch.update(hist)
        return add_first_frames(batch, self.td, batch["index"], self.spec.ref_keys, self._starts)


def fixed_batches(td: TensorDict, spec: BatchSpec, batch_size: int, max_batches: int):
    """Deterministic validation batches: evenly spaced frames, no RNG (so validation never perturbs training)."""
    n = td.batch_size[0]
    count = min(n, batch_size * max_batches)
    idx = torch.linspace(0, n - 1, count).round().long().unique()
    chunk, is_pad = _chunks(td, spec)
    if spec.obs_horizon > 1:
        hidx = history_index(td["episode"].clone(), spec.obs_horizon)
    starts = episode_bounds(td["episode"].clone())[0] if spec.ref_keys else None
    for s in range(0, len(idx), batch_size):
        i = idx[s:s + batch_size]
        b = td.select(*spec.obs_keys, "action")[i].clone()
        if spec.obs_horizon > 1:
            b.update(td.select(*spec.obs_keys)[hidx[i].flatten()].reshape(len(i), spec.obs_horizon))
        b.set("action_chunk", chunk[i])
        b.set("action_is_pad", is_pad[i])
        yield add_first_frames(b, td, i, spec.ref_keys, starts)
