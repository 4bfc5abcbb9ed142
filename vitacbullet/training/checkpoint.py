"""Checkpoints: weights in safetensors, metadata in JSON, training state via torch.load(weights_only=True).

Layout of a training run directory ``RUN``::

    RUN/checkpoints/step_00001000/{model.safetensors, config.json, train_state.pt}
    RUN/checkpoints/latest.json        {"step": 1000, "dir": "step_00001000"}

Each step directory is written complete under a temporary name and renamed into place (os.replace),
then ``latest.json`` is replaced atomically, so a killed job leaves the previous checkpoint intact.
``load_policy`` accepts RUN or a step directory, and a half-precision export (``export_half``:
model.safetensors + config.json, for sharing; ``vitacbullet export CKPT --format half``).
"""
from __future__ import annotations

import json
import os
import platform
import shutil
from pathlib import Path

import tensordict
import torch
import torchrl
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

import vitacbullet
from vitacbullet.algorithms.common.base import policy_class
from vitacbullet.errors import VitacError
from vitacbullet.io import default_file_mode, read_json, write_json_atomic

# 2: one config.json layout for every policy family (the architecture under "model")
FORMAT_VERSION = 2
FILES = ("model.safetensors", "config.json", "train_state.pt")


def versions() -> dict:
    return {"vitacbullet": vitacbullet.__version__, "torch": torch.__version__, "torchrl": torchrl.__version__,
            "tensordict": tensordict.__version__, "python": platform.python_version()}


def _state_dict(policy) -> dict:
    # contiguous, unshared copies: safetensors refuses aliased tensors
    return {k: v.detach().cpu().contiguous().clone() for k, v in policy.state_dict().items()}


def _write_dir(final: Path, state: dict, metadata: dict, config: dict, train_state: dict | None = None) -> None:
    """Write a checkpoint directory (weights, config.json, optionally train_state.pt) complete under a
    temporary name, then rename it to ``final`` (replacing an older one)."""
    tmp = final.parent / f".tmp-{final.name}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    save_file(state, str(tmp / "model.safetensors"), metadata=metadata)
    os.chmod(tmp / "model.safetensors", default_file_mode())  # readable as any other file, not 0600
    write_json_atomic(tmp / "config.json", config)
    if train_state is not None:
        torch.save(train_state, tmp / "train_state.pt")
    for f in tmp.iterdir():  # data on disk before the rename makes it visible
        with open(f, "rb") as fh:
            os.fsync(fh.fileno())
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)


def save_checkpoint(run_dir, policy, step: int, train_state: dict | None = None, keep_last: int = 2) -> Path:
    """Write ``RUN/checkpoints/step_<step>/`` atomically and point ``latest.json`` to it."""
    root = Path(run_dir) / "checkpoints"
    root.mkdir(parents=True, exist_ok=True)
    name = f"step_{step:08d}"
    config = dict(policy.config)
    config["checkpoint"] = {"step": step, "format_version": FORMAT_VERSION, "versions": versions()}
    final = root / name
    _write_dir(final, _state_dict(policy), {"step": str(step), "policy": policy.config["policy"]}, config,
               train_state)
    write_json_atomic(root / "latest.json", {"step": step, "dir": name})
    steps = sorted(p for p in root.glob("step_*") if p.is_dir())
    for old in steps[:-keep_last] if keep_last > 0 else []:
        shutil.rmtree(old, ignore_errors=True)
    return final


# tensors with fewer elements stay float32 in a half-precision export: the normalization statistics
# (a 1e-3 relative error in an action mean is a millimetre at the tool) and other scales
HALF_MIN_ELEMENTS = 1024


def export_half(src, out) -> Path:
    """A half-precision copy of checkpoint ``src`` (a run or step directory) in the new directory ``out``,
    for sharing: floating tensors of at least HALF_MIN_ELEMENTS elements in float16, the rest as they are,
    config.json (``checkpoint.precision``), no training state. ``load_policy`` reads it into float32."""
    step_dir = resolve_checkpoint(src)
    policy = load_policy(step_dir)
    state = {k: v.half() if v.is_floating_point() and v.numel() >= HALF_MIN_ELEMENTS else v
             for k, v in _state_dict(policy).items()}
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    step = int(policy.config.get("checkpoint", {}).get("step", 0))
    config = {k: v for k, v in policy.config.items() if k != "checkpoint"}
    config["checkpoint"] = {**policy.config.get("checkpoint", {}), "precision": "float16",
                            "exported_from": str(step_dir.resolve())}
    _write_dir(out, state, {"step": str(step), "policy": policy.config["policy"], "precision": "float16"}, config)
    return out


def has_checkpoint(run_dir) -> bool:
    root = Path(run_dir) / "checkpoints"
    return (root / "latest.json").exists() or any(root.glob("step_*"))


def resolve_checkpoint(path) -> Path:
    """A step directory from either itself or a run directory (through checkpoints/latest.json)."""
    path = Path(path)
    if not path.exists():
        raise VitacError(f"checkpoint {path} does not exist; pass a `vitacbullet train --out` directory")
    if (path / "config.json").exists() or (path / "model.safetensors").exists():
        return path
    latest = path / "checkpoints" / "latest.json"
    if latest.exists():
        info = read_json(latest, what="checkpoint pointer")
        try:
            step_dir = path / "checkpoints" / str(info["dir"])
        except (KeyError, TypeError):
            raise VitacError(f"checkpoint pointer {latest} is corrupt; delete it to use the newest step directory")
        if not step_dir.is_dir():
            raise VitacError(f"checkpoint pointer {latest} names {step_dir}, which is missing; delete {latest}")
        return step_dir
    steps = sorted(p for p in (path / "checkpoints").glob("step_*") if p.is_dir())
    if steps:
        return steps[-1]
    raise VitacError(f"{path} holds no checkpoint (no config.json, model.safetensors or checkpoints/); "
                     "train one with `vitacbullet train --out DIR`")


def read_config(ckpt_dir) -> dict:
    f = Path(ckpt_dir) / "config.json"
    cfg = read_json(f, what="checkpoint config")
    if not isinstance(cfg, dict) or "policy" not in cfg:
        raise VitacError(f"checkpoint config {f} has no 'policy' entry; it is not a vitacbullet checkpoint")
    info = cfg.get("checkpoint")
    version = info.get("format_version") if isinstance(info, dict) else None
    if version != FORMAT_VERSION:
        raise VitacError(f"checkpoint {ckpt_dir} has format version {version}, this vitacbullet reads version "
                         f"{FORMAT_VERSION}; train it again with this version")
    return cfg


def load_weights(ckpt_dir) -> dict:
    f = Path(ckpt_dir) / "model.safetensors"
    if not f.exists():
        raise VitacError(f"checkpoint weights {f} are missing; the checkpoint is incomplete, retrain or resume")
    try:
        return load_file(str(f))
    except (SafetensorError, OSError, ValueError, RuntimeError) as e:
        raise VitacError(f"checkpoint weights {f} are corrupt or truncated ({e}); "
                         "use an earlier checkpoint or retrain") from None


def load_policy(path, device: str = "cpu"):
    """Rebuild the policy from config.json and load model.safetensors (strict)."""
    ckpt = resolve_checkpoint(path)
    config = read_config(ckpt)
    weights = load_weights(ckpt)
    try:
        policy = policy_class(config["policy"]).from_config(config)
    except VitacError:
        raise
    except Exception as e:
        raise VitacError(f"checkpoint config {ckpt / 'config.json'} does not describe a buildable "
                         f"{config['policy']} ({type(e).__name__}: {e}); it is corrupt or from another version") from None
    try:
        policy.load_state_dict(weights, strict=True)
    except RuntimeError as e:
        raise VitacError(f"checkpoint weights {ckpt / 'model.safetensors'} do not match config.json "
                         f"({str(e).splitlines()[0]}); the files come from different runs or versions") from None
    policy.config.update({k: v for k, v in config.items() if k not in ("checkpoint",)})
    policy.config["checkpoint"] = config.get("checkpoint", {})
    return policy.to(device).eval()


def load_train_state(ckpt_dir) -> dict:
    f = Path(ckpt_dir) / "train_state.pt"
    if not f.exists():
        raise VitacError(f"training state {f} is missing; this checkpoint cannot be resumed (train without --resume "
                         "into a new --out)")
    try:
        return torch.load(f, weights_only=True, map_location="cpu")
    except Exception as e:
        raise VitacError(f"training state {f} is corrupt ({type(e).__name__}); resume from an earlier checkpoint "
                         "or retrain") from None


def config_json(policy) -> str:
    return json.dumps(policy.config)
