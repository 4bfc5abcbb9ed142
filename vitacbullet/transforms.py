"""torchrl transforms: Tactile Motion Correlation, and an image resize that needs no torchvision.

``TactileMotionCorrelation`` keeps the first and previous (preprocessed) tactile frame of every env
as state in the transform, CatFrames style (torchrl-0.15 note, §2), and resets it with the episode,
including partial resets of batched envs (the ``"_reset"`` mask). Its ``forward`` is the offline
version over a stored TensorDict with time as the last batch dim; both paths call the same
:class:`vitacbullet.tmc.TMC` on the same arrays, so they agree bit for bit (``torch.equal``).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from torchrl.data import Unbounded
from torchrl.envs import ObservationTransform, Transform

from vitacbullet.errors import VitacError
from vitacbullet.schema import CAMERAS, PADS
from vitacbullet.tmc import (DEFAULT_DIS, TMC, DISParams, Preprocess, TMCOutput, TMCTracker, episode_starts_from_done,
                             tmc_episode)

FLOW_KINDS = ("cumulative", "transient")


class TactileMotionCorrelation(Transform):
    """Adds ``("tmc", pad)`` float32 (h, w) for every pad, and with ``flows=True`` also
    ``("flow", pad, "cumulative" | "transient")`` float32 (h, w, 2).

    Online: the first frame after a (partial) reset is the episode's T0; outputs there are zero.
    Offline: ``transform(td)`` on a TensorDict whose last batch dim is time fills the same keys at the
    root and under ``"next"`` (when ``("next", "tactile", pad)`` is stored). Episode starts come from
    ``"is_init"`` (InitTracker) if present, else from ``("next", "done")`` shifted by one step; the data
    must begin at an episode start (a SliceSampler slice that starts mid-episode has no T0).
    Partial *steps* (``"_step"`` masks) are not supported: every env is assumed to step.
    """

    def __init__(self, pads: Sequence[str] = PADS, flows: bool = False, dis: DISParams = DEFAULT_DIS,
                 preprocess: Preprocess | None = None, tactile_key: str = "tactile", out_key: str = "tmc",
                 flow_key: str = "flow", reset_key: str = "_reset"):
        pads = tuple(pads)
        if not pads:
            raise VitacError("TactileMotionCorrelation needs at least one pad, e.g. pads=('left', 'right')")
        in_keys = [(tactile_key, p) for p in pads]
        out_keys = [(out_key, p) for p in pads]
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        self.pads, self.flows, self.reset_key = pads, bool(flows), reset_key
        self.flow_keys = {p: [(flow_key, p, k) for k in FLOW_KINDS] for p in pads}
        self.tmc = TMC(dis=dis, preprocess=Preprocess() if preprocess is None else preprocess)
        self._trackers = {p: TMCTracker(self.tmc, flows=self.flows) for p in pads}

    # -- online ---------------------------------------------------------------------------------
    def _get_frames(self, td: TensorDictBase, key) -> torch.Tensor:
        x = td.get(key, None)
        if x is None:
            raise VitacError(f"TactileMotionCorrelation: the data has no {key} entry; the env must emit "
                             f"uint8 (h, w, 3) tactile images under ('tactile', pad) for pads {list(self.pads)}")
        if x.device.type != "cpu":
            x = x.cpu()
        return x

    def _write(self, td: TensorDictBase, pad: str, out) -> None:
        dev = td.device
        put = (lambda a: torch.from_numpy(a)) if dev is None or dev.type == "cpu" else (
            lambda a: torch.from_numpy(a).to(dev))
        td.set(self.out_keys[self.pads.index(pad)], put(out.tmc))
        if self.flows:
            cum_key, tra_key = self.flow_keys[pad]
            td.set(cum_key, put(out.cumulative))
            td.set(tra_key, put(out.transient))

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        mask = None
        if tensordict is not None:
            m = tensordict.get(self.reset_key, None)
            if m is not None:
                mask = m.reshape(*tensordict_reset.batch_size, -1).any(-1).cpu().numpy()
        for pad, key in zip(self.pads, self.in_keys):
            x = self._get_frames(tensordict_reset, key)
            out = self._trackers[pad].reset(x.numpy(), mask)
            self._write(tensordict_reset, pad, out)
        return tensordict_reset

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        for pad, key in zip(self.pads, self.in_keys):
            x = self._get_frames(next_tensordict, key)
            out = self._trackers[pad].step(x.numpy())
            self._write(next_tensordict, pad, out)
        return next_tensordict

    # -- offline --------------------------------------------------------------------------------
    def _episode_starts(self, td: TensorDictBase) -> np.ndarray:
        if td.batch_dims < 1:
            raise VitacError("offline TMC needs a TensorDict with time as the last batch dim, e.g. a rollout (T,) "
                             "or (envs, T)")
        init = td.get("is_init", None)
        if init is not None:
            return init.reshape(*td.batch_size, -1).any(-1).cpu().numpy()
        done = td.get(("next", "done"), None)
        if done is None:
            raise VitacError("offline TMC cannot find episode starts: the data has neither 'is_init' (add "
                             "InitTracker()) nor ('next', 'done')")
        return episode_starts_from_done(done.reshape(*td.batch_size, -1).any(-1).cpu().numpy())

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        starts = self._episode_starts(tensordict)  # (..., T)
        has_next = all(("next", *k) in tensordict.keys(True) for k in self.in_keys)
        for pad, key in zip(self.pads, self.in_keys):
            x = self._get_frames(tensordict, key).numpy()  # (..., T, h, w, 3)
            tx = np.moveaxis(x, tensordict.batch_dims - 1, 0)  # (T, ..., h, w, 3)
            st = np.moveaxis(starts, -1, 0)
            out = tmc_episode(tx, st, self.tmc, flows=self.flows)
            self._write(tensordict, pad, _time_last(out, tensordict.batch_dims))
            if has_next:
                # ("next", ...) at t is frame t+1 of the same episode: T0 = first[t], Tt-1 = frame t.
                nx = np.moveaxis(self._get_frames(tensordict, ("next", *key)).numpy(), tensordict.batch_dims - 1, 0)
                pre, pre_next = self.tmc.preprocess(tx), self.tmc.preprocess(nx)
                T = tx.shape[0]
                t = np.arange(T).reshape(T, *[1] * (st.ndim - 1))
                first_idx = np.maximum.accumulate(np.where(st, t, 0), axis=0)
                first = np.take_along_axis(pre, first_idx[..., None, None], 0)
                nout = self.tmc.from_preprocessed(first, pre, pre_next, flows=self.flows)
                self._write(tensordict.get("next"), pad, _time_last(nout, tensordict.batch_dims))
        return tensordict

    # -- specs ----------------------------------------------------------------------------------
    def transform_observation_spec(self, observation_spec):
        for pad, key, out_key in zip(self.pads, self.in_keys, self.out_keys):
            try:
                s = observation_spec[key]
            except KeyError:
                raise VitacError(f"TactileMotionCorrelation: the env's observation spec has no {key}; "
                                 f"its keys are {list(observation_spec.keys(True, True))}") from None
            if s.shape[-1] != 3:
                raise VitacError(f"{key} spec has shape {tuple(s.shape)}; TMC expects RGB (..., h, w, 3)")
            observation_spec[out_key] = Unbounded(shape=s.shape[:-1], dtype=torch.float32, device=s.device)
            if self.flows:
                for fk in self.flow_keys[pad]:
                    observation_spec[fk] = Unbounded(shape=(*s.shape[:-1], 2), dtype=torch.float32, device=s.device)
        return observation_spec


def _time_last(out, batch_dims: int):
    """Move time from dim 0 back to the TensorDict's last batch dim."""
    mv = lambda v: None if v is None else np.ascontiguousarray(np.moveaxis(v, 0, batch_dims - 1))
    return TMCOutput(mv(out.tmc), mv(out.cumulative), mv(out.transient))


class Resize(ObservationTransform):
    """Resize images to (h, w) with ``F.interpolate(antialias=True)``: torchrl's Resize needs torchvision.

    Works on channel-last uint8 images (``channels_last=True``, the env schema) and on channel-first float
    images; uint8 stays uint8 (rounded).
    """

    def __init__(self, h: int, w: int, in_keys: Sequence | None = None, out_keys: Sequence | None = None,
                 mode: str = "bilinear", channels_last: bool = True):
        if h < 1 or w < 1:
            raise VitacError(f"Resize({h}, {w}): sizes must be positive")
        if in_keys is None:
            in_keys = [("pixels", c) for c in CAMERAS]
        super().__init__(in_keys=in_keys, out_keys=in_keys if out_keys is None else out_keys)
        self.h, self.w, self.mode, self.channels_last = int(h), int(w), mode, channels_last

    def _apply_transform(self, obs: torch.Tensor) -> torch.Tensor:
        x = obs
        if self.channels_last:
            x = x.movedim(-1, -3)
        lead = x.shape[:-3]
        y = x.reshape(-1, *x.shape[-3:]).float()
        aa = self.mode in ("bilinear", "bicubic")
        y = F.interpolate(y, size=(self.h, self.w), mode=self.mode, antialias=aa,
                          **({"align_corners": False} if aa else {}))
        if obs.dtype == torch.uint8:
            y = y.round_().clamp_(0, 255).to(torch.uint8)
        else:
            y = y.to(obs.dtype)
        y = y.reshape(*lead, *y.shape[-3:])
        if self.channels_last:
            y = y.movedim(-3, -1).contiguous()
        return y

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec):
        for key in self.in_keys:
            out_key = self.out_keys[self.in_keys.index(key)]
            s = observation_spec[key].clone()
            shape = list(s.shape)
            hi, wi = (-3, -2) if self.channels_last else (-2, -1)
            shape[hi], shape[wi] = self.h, self.w
            low = getattr(s, "low", None)
            if low is not None:
                from torchrl.data import Bounded

                observation_spec[out_key] = Bounded(low=s.low.min().item(), high=s.high.max().item(),
                                                    shape=shape, dtype=s.dtype, device=s.device)
            else:
                observation_spec[out_key] = Unbounded(shape=shape, dtype=s.dtype, device=s.device)
        return observation_spec
