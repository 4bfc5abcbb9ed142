"""Which action dimensions has a trained policy learned? Its chunks against the expert's, offline.

On held-out demo episodes (the training split's validation episodes), each sampled frame's predicted
chunk is compared with what the expert did next: for every action dimension, the displacement over
the chunk (the chunk's last entry minus the quantity it commands now, e.g. a joint's current angle)
predicted against the expert's. Reported per dimension: Pearson's r, the mean absolute error, and the
spread of the expert's displacement (what a policy that always predicts no motion would miss). A
dimension with r near 0 is one the policy has not learned to read from its inputs, even where its
overall loss is low; a closed-loop failure with high r lies in execution rather than in fitting.

    python -m vitacbullet.diagnostics.action_fit RUN DATA [--frames-per-episode 40] [--min-move 0.02] [--at-step K] [--split val|train]

``--min-move`` keeps only frames where the expert's displacement of that dimension is larger than it
(radians or metres): e.g. only the frames where the lightbulb expert turns the wrist. ``--at-step 0``
scores each episode's first frame only, where nothing in the proprio yet tells what the expert will
do: whatever the policy gets right there it read from its images (and touch). ``--split train``
scores the training episodes instead, to tell not-learned from not-generalized.
"""
from __future__ import annotations

import argparse

import numpy as np
import torch

from vitacbullet.diagnostics import held_out_frames, policy_inputs, print_json
from vitacbullet.errors import run_script
from vitacbullet.schema import action_reference_index


def action_fit(checkpoint, data, frames_per_episode: int = 40, val_fraction: float = 0.1,
               min_move: float = 0.0, at_step: int | None = None, split: str = "val") -> dict:
    policy, keys, val = held_out_frames(checkpoint, data, val_fraction, split)  # split=train: for comparison
    ref = action_reference_index(int(val["action"].shape[-1]))
    ep = val["episode"]
    pred, true = [], []
    for e in ep.unique().tolist():
        idx = torch.nonzero(ep == e).flatten()
        if at_step is not None:
            if at_step >= len(idx):
                continue
            sel = idx[at_step:at_step + 1]
        else:
            sel = idx[torch.linspace(0, len(idx) - 1, min(frames_per_episode, len(idx))).long()]
        with torch.no_grad():
            chunk = policy.predict_chunk(policy_inputs(policy, keys, val, sel))  # (n, K, A) in env units
        # the chunk's horizon, cut at the episode's end: the expert's action at the same step
        last = torch.clamp(sel + chunk.shape[1] - 1, max=int(idx[-1]))
        now = val["proprio"][sel][:, ref]
        pred.append((chunk[torch.arange(len(sel)), last - sel] - now).numpy())
        true.append((val["action"][last] - now).numpy())
    pred, true = np.concatenate(pred), np.concatenate(true)
    dims = []
    for d in range(pred.shape[1]):
        m = np.abs(true[:, d]) > min_move
        p, t = pred[m, d], true[m, d]
        r = float(np.corrcoef(p, t)[0, 1]) if m.sum() > 2 and p.std() > 0 and t.std() > 0 else float("nan")
        dims.append({"dim": d, "frames": int(m.sum()), "pearson_r": round(r, 3),
                     "mae": round(float(np.abs(p - t).mean()), 5) if m.any() else float("nan"),
                     "expert_mean_abs": round(float(np.abs(t).mean()), 5) if m.any() else float("nan")})
    return {"checkpoint": str(checkpoint), "policy": policy.config.get("policy"), "data": str(data),
            "split": split, "episodes": int(len(ep.unique())), "at_step": at_step, "horizon": int(chunk.shape[1]),
            "min_move": min_move, "dims": dims}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("checkpoint")
    p.add_argument("data")
    p.add_argument("--frames-per-episode", type=int, default=40)
    p.add_argument("--min-move", type=float, default=0.0)
    p.add_argument("--at-step", type=int, default=None, help="use each episode's frame at this step only")
    p.add_argument("--split", default="val", help="val (held-out episodes) or train")
    p.add_argument("--out", default=None, help="also write the result to this JSON file")
    a = p.parse_args(argv)
    torch.set_num_threads(1)

    fit = lambda: action_fit(a.checkpoint, a.data, a.frames_per_episode, min_move=a.min_move,  # noqa: E731
                             at_step=a.at_step, split=a.split)
    return run_script(lambda: print_json(fit(), a.out), "action_fit")


if __name__ == "__main__":
    raise SystemExit(main())
