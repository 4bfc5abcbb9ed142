"""Does a trained policy use touch? A check on held-out demo frames.

For frames where the held object presses on the scene (a privileged force above 1 N), the tactile
inputs (tactile images, TMC, flows) are replaced by those of one frame of the same episode where the
object is held but touches nothing else. Reported: how much the predicted chunk moves (|Δ joints|,
against the chunk's own step-to-step motion) and the L1 error to the expert's actions with the real
and with the swapped touch. A policy that ignores touch gives Δ = 0 and equal errors.

    python -m vitacbullet.diagnostics.touch_sensitivity RUN DATA [--force-key board_force] [--grasp-stage grasp_eraser]

Bare names are a privileged force and a stage; paths name any key, e.g. for pencil sharpening (no
grasp stage): ``--force-key blade_force --grasp-stage privileged/contact_left``.
"""
from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from vitacbullet.data.dataset import key_tuple
from vitacbullet.diagnostics import held_out_frames, policy_inputs
from vitacbullet.errors import VitacError, run_script

TOUCH_GROUPS = ("tactile", "tmc", "flow")


def touch_sensitivity(checkpoint, data, force_key: str = "board_force", grasp_stage: str = "grasp_eraser",
                      frames_per_episode: int = 8, val_fraction: float = 0.1) -> dict:
    policy, keys, val = held_out_frames(checkpoint, data, val_fraction)
    touch = [k for k in keys if isinstance(k, tuple) and k[0] in TOUCH_GROUPS]
    if not touch:
        raise VitacError(f"{checkpoint} reads no tactile input ({', '.join(map(str, keys))}); nothing to swap")
    # bare names are privileged forces and stages; a path (privileged/contact_left) names any boolean key
    fkey = key_tuple(force_key) if "/" in force_key else ("privileged", force_key)
    gkey = key_tuple(grasp_stage) if "/" in grasp_stage else ("stage", grasp_stage)
    for k, flag in ((fkey, "--force-key"), (gkey, "--grasp-stage")):
        if k not in val.keys(include_nested=True, leaves_only=True):
            raise VitacError(f"{data} has no {'/'.join(k)} ({flag}); see its meta.json and privileged/stage keys")
    force, grasped, ep = val.get(fkey), val.get(gkey).bool(), val["episode"]
    delta, motion, err_real, err_swap = [], [], [], []
    for e in ep.unique().tolist():
        idx = torch.nonzero(ep == e).flatten()
        press, free = idx[force[idx] > 1.0], idx[(force[idx] == 0) & grasped[idx]]
        if len(press) == 0 or len(free) == 0:
            continue
        sel = press[torch.linspace(0, len(press) - 1, frames_per_episode).long()]
        # reference frames (tactile_ref="first") are the episode's first, the same for real and swapped touch
        obs = policy_inputs(policy, keys, val, sel)
        swapped = obs.clone()
        donor = free[len(free) // 2]
        for k in touch:
            swapped.set(k, val[k][donor].expand_as(obs.get(k)).clone())
        with torch.no_grad():
            a, b = policy.predict_chunk(obs), policy.predict_chunk(swapped)
        k_len = min(a.shape[1], int(idx[-1] - sel.max()) + 1)  # expert actions inside the episode
        gt = torch.stack([val["action"][int(i):int(i) + k_len] for i in sel])
        delta.append(float((a - b)[..., :6].abs().mean()))
        motion.append(float((a[:, 1:] - a[:, :-1])[..., :6].abs().mean()))
        err_real.append(float((a[:, :k_len] - gt)[..., :6].abs().mean()))
        err_swap.append(float((b[:, :k_len] - gt)[..., :6].abs().mean()))
    if not delta:
        raise VitacError(f"no held-out episode of {data} has both contact frames ({force_key} > 1 N) and "
                         f"in-hand free frames ({grasp_stage}); choose --force-key/--grasp-stage for this task")
    return {"checkpoint": str(checkpoint), "episodes": len(delta), "touch_keys": ["/".join(k) for k in touch],
            "mean_abs_delta_joints": float(np.mean(delta)), "chunk_step_motion": float(np.mean(motion)),
            "l1_to_expert_real_touch": float(np.mean(err_real)),
            "l1_to_expert_swapped_touch": float(np.mean(err_swap))}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("checkpoint")
    p.add_argument("data")
    p.add_argument("--force-key", default="board_force")
    p.add_argument("--grasp-stage", default="grasp_eraser")
    a = p.parse_args(argv)
    torch.set_num_threads(1)

    return run_script(lambda: print(json.dumps(touch_sensitivity(a.checkpoint, a.data, a.force_key, a.grasp_stage),
                                               indent=1)), "touch_sensitivity")


if __name__ == "__main__":
    raise SystemExit(main())
