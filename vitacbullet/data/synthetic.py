"""A small synthetic dataset in the exact dataset format (docs/dataset.md), for tests and benchmarks.

A learnable toy: a red square moves across the third-view camera, a green one across the wrist
camera, and a contact blob grows then shrinks on both tactile pads. The action reads all of them:
square positions (vision), contact depth and its rate (tactile / TMC) and part of the proprio, so a
policy that ignores a modality cannot fit it exactly.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from vitacbullet.io import write_json_atomic
from vitacbullet.schema import ACTION_PER_ARM, PADS, PROPRIO_PER_ARM


def _square(hw, center, color, size):
    h, w = hw
    img = np.full((h, w, 3), 30, np.uint8)
    cy, cx = int(center[0] * (h - 1)), int(center[1] * (w - 1))
    r = max(1, size // 2)
    img[max(0, cy - r):cy + r + 1, max(0, cx - r):cx + r + 1] = color
    return img


def synthetic_episode(rng: np.random.Generator, steps: int, camera_hw, tactile_hw, flows: bool) -> dict:
    t = np.arange(steps)
    phase = t / max(1, steps - 1)
    start, vel = rng.uniform(0.2, 0.8, 2), rng.uniform(-0.3, 0.3, 2)
    pos = np.clip(start[None] + vel[None] * phase[:, None], 0.05, 0.95)  # (T, 2)
    contact = np.clip(np.sin(np.pi * phase) * rng.uniform(0.6, 1.0), 0, 1)  # rises then falls
    rate = np.diff(contact, prepend=contact[:1])
    th, tw = tactile_hw
    yy, xx = np.mgrid[0:th, 0:tw]
    dist = np.hypot((yy - th / 2) / th, (xx - tw / 2) / tw)
    frames = {("pixels", "third"): [], ("pixels", "wrist"): [], }
    for pad in PADS:
        frames[("tactile", pad)], frames[("tmc", pad)] = [], []
        if flows:
            frames[("flow", pad, "cumulative")], frames[("flow", pad, "transient")] = [], []
    for i in range(steps):
        frames[("pixels", "third")].append(_square(camera_hw, pos[i], (220, 40, 40), max(2, camera_hw[0] // 6)))
        frames[("pixels", "wrist")].append(_square(camera_hw, pos[i, ::-1], (40, 220, 40), max(2, camera_hw[0] // 5)))
        for j, pad in enumerate(PADS):
            blob = (dist < 0.1 + 0.3 * contact[i] * (1.0 - 0.2 * j)).astype(np.float32)
            img = np.full((th, tw, 3), 180, np.float32) - 120 * blob[..., None] * contact[i]
            frames[("tactile", pad)].append(img.clip(0, 255).astype(np.uint8))
            frames[("tmc", pad)].append((blob * rate[i] * contact[i] * 50).astype(np.float32))
            if flows:
                cum = np.stack([blob * contact[i], blob * contact[i] * 0.5], -1).astype(np.float32)
                frames[("flow", pad, "cumulative")].append(cum)
                frames[("flow", pad, "transient")].append(np.stack([blob * rate[i]] * 2, -1).astype(np.float32))
    proprio = np.zeros((steps, PROPRIO_PER_ARM), np.float32)
    proprio[:, 0], proprio[:, 1] = np.sin(2 * np.pi * phase), np.cos(2 * np.pi * phase)
    proprio[:, 2:4] = pos + rng.normal(0, 0.01, (steps, 2))
    proprio[:, 6] = 0.04 * (1 - contact)  # gripper opening
    proprio[:, 7:] = rng.normal(0, 0.1, 7)[None]
    action = np.zeros((steps, ACTION_PER_ARM), np.float32)
    action[:, 0:2] = pos * 2 - 1
    action[:, 2] = contact
    action[:, 3] = rate * 10
    action[:, 4:6] = proprio[:, 0:2]
    action[:, 6] = 0.04 * (1 - contact)
    out = {k: np.stack(v) for k, v in frames.items()}
    out.update({"proprio": proprio, "action": action, "step": t.astype(np.int64)})
    return out


def write_synthetic_dataset(path, episodes: int = 3, steps: int = 20, camera_hw=(32, 32), tactile_hw=(24, 32),
                            seed: int = 0, flows: bool = False, vary_length: bool = True) -> Path:
    """Write ``episodes`` toy episodes (lengths ``steps`` + 0/1/2… when ``vary_length``) to ``path``."""
    path = Path(path)
    rng = np.random.default_rng(seed)
    eps = []
    for e in range(episodes):
        n = steps + (e % 3 if vary_length else 0)
        d = synthetic_episode(rng, n, camera_hw, tactile_hw, flows)
        d["episode"] = np.full(n, e, np.int64)
        eps.append(d)
    cat = {k: torch.from_numpy(np.concatenate([d[k] for d in eps])) for k in eps[0]}
    n = cat["action"].shape[0]
    td = TensorDict({}, batch_size=[n])
    for k, v in cat.items():
        td.set(k, v)
    path.mkdir(parents=True, exist_ok=True)
    td.memmap_(path / "data")
    obs_keys = [list(k) if isinstance(k, tuple) else k for k in cat if k not in ("action", "episode", "step")]
    meta = {"task": "synthetic", "episodes": episodes, "frames": n, "seed": seed, "sensor": "dense",
            "resolutions": {"camera": list(camera_hw), "tactile": list(tactile_hw)}, "control_hz": 10,
            "proprio_dim": PROPRIO_PER_ARM, "action_dim": ACTION_PER_ARM, "obs_keys": obs_keys,
            "versions": {"torch": torch.__version__}, "expert_success_rate": 1.0, "attempted": episodes}
    json.dumps(meta)
    write_json_atomic(path / "meta.json", meta)
    return path
