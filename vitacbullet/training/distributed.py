"""Data-parallel training over processes: torch.distributed + DistributedDataParallel.

``vitacbullet train --nproc N …`` starts ``torchrun --standalone --nproc-per-node N -m vitacbullet.cli
train …`` (torchrun itself works too, and across nodes). Under it, the training loop (loop.py):

- joins the process group (gloo on the CPU, nccl on CUDA; rank r on ``cuda:LOCAL_RANK``);
- wraps the policy's loss in DDP, so each backward averages the gradients over the ranks;
- draws the GLOBAL batch of ``batch_size`` frames from the replay buffer on every rank (the sampler's
  generator has the same seed everywhere) and keeps its own shard, rows ``rank::world``. The ranks'
  shards partition the batch a 1-process run would draw, so N processes take the same steps as one
  at the same global batch, up to the per-rank random draws of dropout and the CVAE noise;
- logs the loss averaged over the ranks; rank 0 alone writes checkpoints, logs, rollouts and the
  summary, which records ``ddp`` (world size, backend, and the largest weight difference between the
  ranks at the end: 0 when the gradients were synchronized). ``--resume`` restores each rank's RNG.
"""
from __future__ import annotations

import datetime
import os
import warnings

import torch
import torch.distributed as dist
from torch import nn

from vitacbullet.errors import VitacError


def world_size() -> int:
    """The number of training processes (``WORLD_SIZE``, set by torchrun; 1 outside it)."""
    return int(os.environ.get("WORLD_SIZE", "1"))


class Group:
    """This process's place in the training: ``rank``, ``world``, ``device``; a 1-process run has world 1
    and does no collective at all."""

    def __init__(self, device: str):
        self.world = world_size()
        self.rank = int(os.environ.get("RANK", "0"))
        self.device = device
        self.backend = None
        if self.world > 1:
            cuda = torch.device(device).type == "cuda"
            if cuda:
                self.device = f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}"
                torch.cuda.set_device(self.device)
            self.backend = "nccl" if cuda else "gloo"
            if not dist.is_initialized():
                # rollouts during training run on rank 0 alone while the others wait at the next step
                dist.init_process_group(self.backend, timeout=datetime.timedelta(hours=3))

    @property
    def main(self) -> bool:
        return self.rank == 0

    def shard_size(self, batch_size: int) -> int:
        if batch_size % self.world:
            raise VitacError(f"a batch of {batch_size} does not split over {self.world} processes; choose "
                             f"--nproc dividing it or --set batch_size=<a multiple of {self.world}>")
        return batch_size // self.world

    def shard(self, batch):
        return batch if self.world == 1 else batch[self.rank::self.world]

    def wrap(self, model: nn.Module, total):
        """The module whose forward gives ``(total(policy.loss(batch)), policy.loss(batch))``: DDP over the
        policy for world > 1."""
        module = _Loss(model, total)
        if self.world == 1:
            return module
        ids = [torch.device(self.device).index] if self.backend == "nccl" else None
        # channels-last convolutions hand back grads in another layout than DDP's buckets: a copy, not an error
        warnings.filterwarnings("ignore", message="Grad strides do not match bucket view strides")
        return nn.parallel.DistributedDataParallel(module, device_ids=ids, gradient_as_bucket_view=True)

    def mean(self, x: torch.Tensor) -> torch.Tensor:
        if self.world == 1:
            return x.detach()
        x = x.detach().clone()
        dist.all_reduce(x)
        return x / self.world

    def max(self, value: float) -> float:
        if self.world == 1:
            return value
        t = torch.tensor([float(value)], device=self.device)
        dist.all_reduce(t, op=dist.ReduceOp.MAX)
        return float(t)

    def gather(self, obj) -> list:
        if self.world == 1:
            return [obj]
        out = [None] * self.world
        dist.all_gather_object(out, obj)
        return out

    def weight_spread(self, model: nn.Module) -> float:
        """The largest |w_rank − w_rank0| over every weight and rank (0.0 for one process)."""
        if self.world == 1:
            return 0.0
        flat = torch.cat([p.detach().flatten().float() for p in model.parameters()])
        ref = flat.clone()
        dist.broadcast(ref, 0)
        return self.max(float((flat - ref).abs().max()))

    def record(self) -> dict:
        return {"world_size": self.world, "backend": self.backend}

    def close(self) -> None:
        if self.world > 1 and dist.is_initialized():
            dist.destroy_process_group()


class _Loss(nn.Module):
    """The policy's loss as a forward, so DDP sees the call it synchronizes the backward of."""

    def __init__(self, policy: nn.Module, total):
        super().__init__()
        self.policy, self.total = policy, total

    def forward(self, batch):
        out = self.policy.loss(batch)
        return self.total(out), out


def launch(argv: list, nproc: int) -> int:
    """Run ``vitacbullet <argv>`` as ``nproc`` torchrun processes on this machine; their exit status."""
    if world_size() > 1:
        raise VitacError("--nproc is for starting a multi-process training; this process already runs under "
                         "torchrun, so drop --nproc")
    from torch.distributed.run import main as torchrun
    try:
        torchrun(["--standalone", f"--nproc-per-node={int(nproc)}", "-m", "vitacbullet.cli", *argv])
    except Exception as e:  # torchrun's ChildFailedError names the failing rank; its own error was printed
        raise VitacError(f"the {nproc}-process training failed ({type(e).__name__}); see the ranks' messages "
                         "above") from None
    return 0


def strip_nproc(argv: list) -> list:
    """``argv`` without its ``--nproc N`` / ``--nproc=N``."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--nproc":
            skip = True
        elif not a.startswith("--nproc="):
            out.append(a)
    return out
