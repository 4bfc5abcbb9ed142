"""Has an image encoder gone blind? Its output spread across real frames, stage by stage.

For frames drawn at random from a dataset, each ACT-family backbone (cameras, tactile, TMC/flow)
is run on exactly what the policy feeds it (resized, scaled, minus the reference frame with
``tactile_ref="first"``). Per stage (the input, then ResNet layers 1–4) the spread is the std across
frames, averaged over features, divided by the mean |activation|. An encoder that passes on its
input keeps a spread of the input's order (about 0.1 here at initialization); one whose output no
longer depends on its input falls towards 0 at layer 4 (the README's touch probes).

    python -m vitacbullet.diagnostics.encoder_spread DATA RUN [RUN ...] [--frames 64]
"""
from __future__ import annotations

import argparse
import json

import torch

from vitacbullet.data.dataset import add_first_frames, load_dataset
from vitacbullet.errors import VitacError, run_script
from vitacbullet.training.checkpoint import load_policy

STAGES = ("layer1", "layer2", "layer3", "layer4")


@torch.no_grad()
def encoder_spread(policy, data, frames: int = 64, seed: int = 0) -> dict:
    """{token group: {"input": s, "layer1": s, …, "layer4": s}} for one ACT-family policy (or checkpoint)."""
    if not isinstance(policy, torch.nn.Module):
        policy = load_policy(policy)
    if not hasattr(policy, "groups"):
        raise VitacError(f"{policy.config.get('policy')} is not an ACT-family policy; encoder_spread reads "
                         "ACT-family backbones (act, act_t, tactile_act, vitacmotor)")
    policy.eval()
    td, _ = load_dataset(data) if not hasattr(data, "batch_size") else (data, None)
    n = td.batch_size[0]
    idx = torch.randperm(n, generator=torch.Generator().manual_seed(seed))[:frames]
    batch = add_first_frames(td[idx].to_tensordict(), td, idx, policy.ref_keys)

    def spread(x):
        return float(x.std(0).mean() / x.abs().mean().clamp_min(1e-12))

    out = {}
    for g in policy.groups:
        k = g["keys"][0]  # the first camera / pad stands for its group
        x = policy._backbone_input(batch, g, k)
        bb, acts = policy.backbones[g["backbone"]], {}
        hooks = [getattr(bb, s).register_forward_hook(lambda m, i, o, s=s: acts.__setitem__(s, o)) for s in STAGES]
        try:
            bb(x)
        finally:
            for h in hooks:
                h.remove()
        out[g["name"]] = {"input": spread(x), **{s: spread(acts[s]) for s in STAGES}}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("data")
    p.add_argument("runs", nargs="+")
    p.add_argument("--frames", type=int, default=64)
    a = p.parse_args(argv)
    torch.set_num_threads(1)

    return run_script(lambda: print(json.dumps({r: encoder_spread(r, a.data, a.frames) for r in a.runs}, indent=1)),
                      "encoder_spread")


if __name__ == "__main__":
    raise SystemExit(main())
