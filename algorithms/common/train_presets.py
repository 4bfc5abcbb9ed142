"""Training-loop presets shared by every policy (a policy may override any entry in its config["train"]).

``paper`` is the paper's Table 6 where it speaks (lr 2e-4 cosine, batch 16); the rest are our choices.
``cpu`` is sized so the ACT family learns a simple task on 2 cores in under 30 minutes; ``tiny`` is for
tests (seconds). ``steps`` is the default total when ``--steps`` is not given.
"""
from __future__ import annotations

PRESETS = ("tiny", "cpu", "paper")

TRAIN_PRESETS = {
    "tiny": dict(lr=2e-3, weight_decay=1e-4, batch_size=8, steps=200, warmup_steps=10, grad_clip=10.0,
                 save_every=100, val_every=100, log_every=10, val_batches=2, keep_last=2),
    "cpu": dict(lr=5e-4, weight_decay=1e-4, batch_size=16, steps=6000, warmup_steps=200, grad_clip=10.0,
                save_every=1000, val_every=500, log_every=50, val_batches=8, keep_last=2),
    "paper": dict(lr=2e-4, weight_decay=1e-4, batch_size=16, steps=100_000, warmup_steps=500, grad_clip=10.0,
                  save_every=5000, val_every=2500, log_every=100, val_batches=16, keep_last=2),
}
