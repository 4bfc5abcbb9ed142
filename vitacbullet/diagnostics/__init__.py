"""Analyses: TMC helpers (synthetic marker images with known motion, a small numpy classifier, the
paper's Fig. 2 experiment, ``vitacbullet tmc-analysis``) and checks of trained policies and datasets
(``python -m vitacbullet.diagnostics.<name>``; the README's command table lists them)."""

import json

from vitacbullet.data.dataset import add_first_frames, key_tuple, load_dataset, split_by_episode
from vitacbullet.errors import VitacError
from vitacbullet.io import write_json_atomic
from vitacbullet.training.checkpoint import load_policy


def print_json(result: dict, out=None) -> None:
    """An analysis's result to stdout as JSON and, with ``out``, atomically to that file."""
    print(json.dumps(result, indent=1))
    if out:
        write_json_atomic(out, result)


def held_out_frames(checkpoint, data, val_fraction: float = 0.1, split: str = "val"):
    """``(policy, keys, frames)``: a checkpoint in eval mode, the observation keys it reads, and the
    demo episodes its training held out (``split="train"``: the ones it trained on, for comparison);
    the split is training's own, so no frame here was seen in training."""
    if split not in ("val", "train"):
        raise VitacError(f"--split {split!r}: choose val (held-out episodes) or train")
    policy = load_policy(checkpoint).eval()
    keys = [key_tuple(k) for k in policy.config["obs_keys"]]
    td, _ = load_dataset(data)
    train, val = split_by_episode(td, val_fraction)
    if val is None:
        raise VitacError(f"{data} has too few episodes for a held-out split")
    return policy, keys, train if split == "train" else val


def policy_inputs(policy, keys, frames, sel):
    """The observation ``policy`` reads at rows ``sel`` of ``frames``, with its reference frames
    (tactile_ref="first": each row's episode's first frame)."""
    obs = frames[sel].select(*keys).to_tensordict()
    add_first_frames(obs, frames, sel, [key_tuple(k) for k in policy.config.get("ref_keys", [])])
    return obs
