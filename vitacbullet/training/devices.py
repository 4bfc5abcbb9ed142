"""Where a policy runs: ``--device cpu | cuda | cuda:N | auto`` and ``--amp none | bf16``.

``auto`` is CUDA when torch sees a GPU, else the CPU. Mixed precision (``bf16``) is bf16 autocast
around the training loss (forward and loss; gradients and the optimizer stay float32), on CUDA or
CPU alike; a run records it in ``config.json`` (``train.amp``). Weights are saved on the CPU
(safetensors), so a checkpoint trained on one device loads on any other; the policy moves each
observation to its device and hands its action back on the CPU, where the env runs.
"""
from __future__ import annotations

import contextlib

import torch

from vitacbullet.errors import VitacError, check_choice

DEVICE_HELP = "cpu | cuda | cuda:N | auto (a GPU when torch sees one, else the CPU; default cpu)"
AMP_MODES = ("none", "bf16")


def resolve_device(name: str) -> str:
    """The torch device ``name`` (``auto`` resolved) as a string; a one-line VitacError when torch cannot
    use it here."""
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    try:
        dev = torch.device(name)
    except RuntimeError:
        dev = None
    if dev is None or dev.type not in ("cpu", "cuda"):
        raise VitacError(f"unknown --device {name!r}; choose cpu, cuda, cuda:N or auto")
    if dev.type == "cuda" and (dev.index or 0) >= torch.cuda.device_count():
        raise VitacError(f"--device {name}: torch sees {torch.cuda.device_count()} CUDA GPU(s) here; "
                         "use --device cpu, auto or another GPU index")
    return str(dev)


def check_amp(amp: str) -> str:
    check_choice("--amp mode", amp, AMP_MODES)
    return amp


def autocast(device: str, amp: str):
    """The context the training loss runs in: bf16 autocast for ``amp == "bf16"``, else nothing."""
    if amp == "bf16":
        return torch.autocast(device_type=torch.device(device).type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


def add_device_argument(p) -> None:
    p.add_argument("--device", default="cpu", help=DEVICE_HELP)
