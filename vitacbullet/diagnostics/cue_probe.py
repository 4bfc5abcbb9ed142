"""Is a quantity readable from the recorded camera frames at all? A probe on held-out demo episodes.

When every method fails a stage, either the policies cannot learn what the frames show or the frames
do not show it. This probe separates the two: a small CNN is trained to predict one privileged
quantity (for example the lightbulb's ``yaw_error``, the turn still needed) from the camera frames
alone, on the training episodes of a demo dataset, and is scored on held-out episodes (the same split
as training's validation). If the probe reads it there, the information is in the frames and the
failure lies with the policy or its data; if it does not, the frames lack it (resolution, view).

The network is deliberately small and its settings are fixed (no search), so nothing is tuned to a
result. ``--angle`` treats the target as an angle in radians: the probe regresses its sine and cosine
and is scored by circular correlation and the mean absolute error in degrees; otherwise by Pearson's r
and the mean absolute error. The baseline error is that of always predicting the training mean.
The ``early_`` scores use only each held-out episode's first ``--early`` steps, before the expert acts
on the quantity (the lightbulb expert turns the bulb after step 70): what a policy must read to plan.
``--shuffle`` trains on labels permuted across training episodes, a control that must score near zero.
``--first-steps K`` keeps each episode's first K steps only: before the arm has moved, so the probe
sees one scene per episode, as a policy does at the moment it must decide from the first frames.
``--encoder resnet18`` swaps the probe's CNN for the camera encoder the policies use at the ``cpu``
preset (a width-16 GroupNorm ResNet-18 shared by the views and its 1×1 projection, whose token map is 2×2 at 64
px), trained with the policies' optimizer (the ``cpu`` training preset: AdamW, lr 5e-4 with warmup and
cosine decay, batch 16, gradient clipping), to ask whether that encoder, trained on the quantity
directly, can read it.
``--index I`` probes element I of a vector quantity (for example ``privileged/hole_pose`` of pencil
sharpening: 0 is the hole's x, 1 its y, in metres).

A probe that scores like the mean has only said something if it fitted its training frames: from
scratch this CNN can sit on a plateau where it predicts the mean for many epochs before the loss falls
(the results log's entry 17 found the ``--angle`` probe on the lightbulb's first frames at the training loss of the mean
after 26 epochs, where the same frames probed without ``--angle`` fit to 0.0002). So the
result carries ``train_loss``, the last epoch's mean squared error on the training frames in units of
the target's variance (1.0 is the mean's), and ``fitted`` (below 0.9); an unfitted probe is reported
as such, not as an unreadable cue.

    python -m vitacbullet.diagnostics.cue_probe DATA --target privileged/yaw_error --angle [--views pixels/third pixels/wrist]
    python -m vitacbullet.diagnostics.cue_probe DATA --target privileged/hole_pose --index 0
"""
from __future__ import annotations

import argparse

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from vitacbullet.algorithms.act.configuration_act import ACT_PRESETS, ACTConfig
from vitacbullet.algorithms.common.encoders import ResNet18
from vitacbullet.algorithms.common.train_presets import TRAIN_PRESETS
from vitacbullet.data.dataset import key_tuple, load_dataset, split_by_episode
from vitacbullet.diagnostics import print_json
from vitacbullet.diagnostics.angles import circular_correlation, wrap_deg
from vitacbullet.errors import VitacError, run_script
from vitacbullet.training.loop import cosine_with_warmup


class ProbeCNN(nn.Module):
    """Four strided convolutions and a linear head; keeps the spatial map (no global pooling) so that
    where and at what angle a mark lies both survive to the head."""

    def __init__(self, in_ch: int, hw: tuple[int, int], out: int):
        super().__init__()
        self.conv = nn.Sequential(
            nn.Conv2d(in_ch, 32, 5, 2, 2), nn.ReLU(), nn.Conv2d(32, 64, 3, 2, 1), nn.ReLU(),
            nn.Conv2d(64, 64, 3, 2, 1), nn.ReLU(), nn.Conv2d(64, 32, 3, 1, 1), nn.ReLU())
        with torch.no_grad():
            n = self.conv(torch.zeros(1, in_ch, *hw)).numel()
        self.head = nn.Sequential(nn.Flatten(), nn.Linear(n, 128), nn.ReLU(), nn.Linear(128, out))

    def forward(self, x):
        return self.head(self.conv(x))


class PolicyEncoderProbe(nn.Module):
    """The ACT family's ``cpu``-preset camera encoder (``ACT_PRESETS["cpu"]``, GroupNorm): one ResNet-18 for all
    views, a 1×1 projection to the transformer's width; the tokens of every view, flattened, feed the
    same head as ``ProbeCNN``'s."""

    def __init__(self, in_ch: int, hw: tuple[int, int], out: int):
        super().__init__()

        cpu = ACT_PRESETS["cpu"]["model"]
        self.views = in_ch // 3
        self.backbone = ResNet18(3, cpu["resnet_width"], ACTConfig.backbone_norm)
        self.proj = nn.Conv2d(self.backbone.out_channels, cpu["hidden"], 1)
        with torch.no_grad():
            n = self._tokens(torch.zeros(1, in_ch, *hw)).shape[1]
        self.head = nn.Sequential(nn.Linear(n, 128), nn.ReLU(), nn.Linear(128, out))

    def _tokens(self, x):
        b, _, h, w = x.shape
        return self.proj(self.backbone(x.reshape(b * self.views, 3, h, w))).reshape(b, -1)

    def forward(self, x):
        return self.head(self._tokens(x))


ENCODERS = {"probe": ProbeCNN, "resnet18": PolicyEncoderProbe}


def _frames(td, views) -> torch.Tensor:
    """(N, 3·len(views), h, w) uint8 (a quarter of float's memory; scaled per batch by ``_float``)."""
    return torch.cat([td.get(v).permute(0, 3, 1, 2) for v in views], 1).contiguous()


def _float(x: torch.Tensor) -> torch.Tensor:
    return x.float() / 255.0


def _scores(pred: np.ndarray, true: np.ndarray, base: np.ndarray, angle: bool) -> dict:
    if angle:
        p, t, b = np.degrees(pred), np.degrees(true), np.degrees(base)
        return {"circular_correlation": round(circular_correlation(p, t), 3),
                "mae_deg": round(float(np.abs(wrap_deg(p - t)).mean()), 2),
                "baseline_mae_deg": round(float(np.abs(wrap_deg(b - t)).mean()), 2)}
    r = float(np.corrcoef(pred, true)[0, 1]) if pred.std() > 0 and true.std() > 0 else float("nan")
    return {"pearson_r": round(r, 3), "mae": round(float(np.abs(pred - true).mean()), 4),
            "baseline_mae": round(float(np.abs(base - true).mean()), 4)}


def cue_probe(data, target: str = "privileged/yaw_error", views=("pixels/third", "pixels/wrist"),
              angle: bool = False, epochs: int = 8, val_fraction: float = 0.2, shuffle: bool = False,
              early: int = 40, first_steps: int | None = None, seed: int = 0, progress: bool = False,
              index: int | None = None, encoder: str = "probe") -> dict:
    if encoder not in ENCODERS:
        raise VitacError(f"unknown --encoder {encoder!r}; choose one of {', '.join(ENCODERS)}")
    td, meta = load_dataset(data)
    keys = {key_tuple(k) for k in td.keys(include_nested=True, leaves_only=True)}
    tkey, vkeys = key_tuple(target), [key_tuple(v) for v in views]
    for k, what in [(tkey, "--target")] + [(v, "--views") for v in vkeys]:
        if k not in keys:
            have = sorted("/".join(x) if isinstance(x, tuple) else x for x in keys)
            raise VitacError(f"{data} has no {'/'.join(k) if isinstance(k, tuple) else k!r} ({what}); it has: {', '.join(have)}")
    shape = tuple(td.get(tkey).shape[1:])
    if index is None and shape:
        raise VitacError(f"--target {target} is not a scalar per frame (shape {shape}); "
                         f"probe one element of it with --index I")
    if index is not None and (len(shape) != 1 or not 0 <= index < shape[0]):
        raise VitacError(f"--index {index} does not name an element of --target {target} (shape {shape})")
    label = (lambda x: x.get(tkey)) if index is None else (lambda x: x.get(tkey)[:, index])
    if len({tuple(td.get(v).shape[1:3]) for v in vkeys}) != 1:
        raise VitacError(f"--views {' '.join(views)} differ in size; probe views of one size at a time")
    train, val = split_by_episode(td, val_fraction)
    if val is None:
        raise VitacError(f"{data} has one episode; the probe needs held-out episodes (record at least 2)")
    if first_steps is not None:  # only each episode's first steps: as many distinct scenes as episodes
        train, val = (x[torch.nonzero(x["step"] < first_steps).flatten()] for x in (train, val))
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    y_tr, y_val = label(train).double().numpy(), label(val).double().numpy()
    if shuffle:  # permute whole episodes' labels: keeps each label's distribution, breaks its link to frames
        ep = train["episode"].numpy()
        uniq = np.unique(ep)
        perm = uniq[torch.randperm(len(uniq), generator=gen).numpy()]
        y_tr = np.concatenate([np.resize(y_tr[ep == p], (ep == e).sum()) for e, p in zip(uniq, perm)])
    enc = (lambda y: np.stack([np.sin(y), np.cos(y)], 1)) if angle else (lambda y: y[:, None])
    z_tr = enc(y_tr)
    mu, sd = z_tr.mean(0), z_tr.std(0) + 1e-8
    x_tr, x_val = _frames(train, vkeys), _frames(val, vkeys)
    z_t = torch.from_numpy((z_tr - mu) / sd).float()
    net = ENCODERS[encoder](x_tr.shape[1], tuple(x_tr.shape[2:]), z_t.shape[1])
    if encoder == "probe":
        opt, batch, clip = torch.optim.Adam(net.parameters(), lr=1e-3, weight_decay=1e-4), 64, None
        sched = None
    else:  # the policies' encoder is trained as the policies are: the cpu training preset's optimizer
        hp = TRAIN_PRESETS["cpu"]
        opt = torch.optim.AdamW(net.parameters(), lr=hp["lr"], weight_decay=hp["weight_decay"])
        batch, clip = hp["batch_size"], hp["grad_clip"]
        total = epochs * -(-len(x_tr) // batch)
        sched = torch.optim.lr_scheduler.LambdaLR(opt, cosine_with_warmup(min(hp["warmup_steps"], total // 10), total))

    train_loss = float("nan")
    for _ in tqdm(range(epochs), desc="cue probe", disable=not progress):
        net.train()
        total_loss = 0.0
        for idx in torch.randperm(len(x_tr), generator=gen).split(batch):
            loss = nn.functional.mse_loss(net(_float(x_tr[idx])), z_t[idx])
            total_loss += float(loss) * len(idx)
            opt.zero_grad()
            loss.backward()
            if clip is not None:
                nn.utils.clip_grad_norm_(net.parameters(), clip)
            opt.step()
            if sched is not None:
                sched.step()
        train_loss = total_loss / len(x_tr)  # the normalized targets have unit variance: 1.0 is the mean's
    net.eval()
    with torch.no_grad():
        z_val = torch.cat([net(_float(x)) for x in x_val.split(256)]).double().numpy() * sd + mu
    dec = (lambda z: np.arctan2(z[:, 0], z[:, 1])) if angle else (lambda z: z[:, 0])
    base = np.full_like(y_val, dec(np.asarray(mu)[None])[0])
    early_m = val["step"].numpy() < early
    return {"data": str(data), "task": meta.get("task"), "target": target, "index": index, "encoder": encoder,
            "views": list(views),
            "frames_hw": list(x_tr.shape[2:]), "train_frames": len(x_tr), "val_frames": len(x_val),
            "val_episodes": int(len(torch.unique(val["episode"]))), "epochs": epochs, "shuffled_labels": shuffle,
            "first_steps": first_steps, "train_loss": round(train_loss, 4), "fitted": bool(train_loss < 0.9),
            **_scores(dec(z_val), y_val, base, angle),
            "early_steps": early, **{f"early_{k}": v for k, v in
                                     _scores(dec(z_val)[early_m], y_val[early_m], base[early_m], angle).items()}}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("data")
    p.add_argument("--target", default="privileged/yaw_error")
    p.add_argument("--views", nargs="+", default=["pixels/third", "pixels/wrist"])
    p.add_argument("--encoder", default="probe", choices=sorted(ENCODERS),
                   help="probe: the small CNN; resnet18: the policies' cpu-preset camera encoder")
    p.add_argument("--index", type=int, default=None, help="probe element I of a vector target")
    p.add_argument("--angle", action="store_true", help="the target is an angle in radians")
    p.add_argument("--epochs", type=int, default=8)
    p.add_argument("--val-fraction", type=float, default=0.2)
    p.add_argument("--shuffle", action="store_true", help="control: labels permuted across training episodes")
    p.add_argument("--early", type=int, default=40, help="also score each held-out episode's first EARLY steps")
    p.add_argument("--first-steps", type=int, default=None,
                   help="train and score on each episode's first K steps only (one scene per episode)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="also write the scores to this JSON file")
    a = p.parse_args(argv)
    torch.set_num_threads(1)

    probe = lambda: cue_probe(a.data, a.target, a.views, a.angle, a.epochs, a.val_fraction,  # noqa: E731
                              a.shuffle, a.early, a.first_steps, a.seed, progress=True,
                              index=a.index, encoder=a.encoder)
    def report():
        res = probe()
        print_json(res, a.out)
        if not res["fitted"]:
            import sys

            print(f"cue_probe: warning: the probe did not fit its training frames (train_loss {res['train_loss']}, "
                  f"1.0 is the mean's), so its scores say nothing about the cue: train longer (--epochs) "
                  f"or try --encoder resnet18", file=sys.stderr)
        return 0

    return run_script(report, "cue_probe")


if __name__ == "__main__":
    raise SystemExit(main())
