"""The policy contract every method implements, its config base class and the one policy registry.

A policy is a ``Policy`` (an ``nn.Module``) registered under its names with ``@register_policy``;
its architecture is a ``PolicyConfig`` dataclass (validated in ``__post_init__``) whose family keeps
one preset table beside it. What the training loop, the checkpoint loader and the evaluator call:

- ``Cls.from_dataset(name, preset, info, options)``: built for a dataset (``dataset_info``); unknown
  options are a VitacError. ``Cls.from_config(config)``: the same architecture, untrained.
- ``policy.config``: the JSON-serializable dict written as config.json, one layout for every family
  (``config_layout``): policy, preset, options, task, model (the dataclass's dict), train, obs_keys,
  obs_shapes, chunk_size, action_offset, obs_horizon, executor, n_action_steps, plus family entries.
- ``fit_stats(train_td)``, ``loss(batch) -> TensorDict`` of ``loss_*``, ``param_groups()``,
  ``on_step_end(step)``: training. ``act(td)``, ``reset(env_ids)``, ``check_obs_keys(shapes)``,
  ``predict_chunk(obs)``: acting.

A batch is a TensorDict in the shared key schema (vitacbullet.schema) with a batch dimension, plus
``action_chunk`` (B, K, A) and ``action_is_pad`` (B, K) for chunked training targets.
"""
from __future__ import annotations

import dataclasses
import importlib
from typing import ClassVar

import torch
from tensordict import TensorDict
from torch import nn

from vitacbullet.algorithms.common.train_presets import PRESETS, TRAIN_PRESETS
from vitacbullet.data.dataset import key_str
from vitacbullet.errors import VitacError, check_choice

_REGISTRY: dict[str, type] = {}


def register_policy(*names: str):
    """Class decorator: ``names`` build this class through ``policy_class``; the first is its ``name``."""
    def deco(cls):
        for n in names:
            if n in _REGISTRY and _REGISTRY[n] is not cls:
                raise ValueError(f"policy name {n!r} is registered twice ({_REGISTRY[n].__name__}, {cls.__name__})")
            _REGISTRY[n] = cls
        cls.names, cls.name = tuple(names), names[0]
        return cls
    return deco


def _load_families() -> None:
    # The families register on import. Imported by name because they import this module: the
    # registry is the one place that knows them, so the loop and the loader need not.
    importlib.import_module("vitacbullet.algorithms")


def policy_names() -> tuple:
    """Every registered policy name, in registration order (act, act_t, tactile_act, vitacmotor, dp, ...)."""
    _load_families()
    return tuple(_REGISTRY)


def policy_class(name: str) -> type:
    """The class that builds policy ``name``; an unknown name is a VitacError listing the names."""
    check_choice("policy", name, policy_names())
    return _REGISTRY[name]


def check_bool(what: str, value) -> None:
    """A VitacError unless ``value`` is a bool (``--set x=False`` would otherwise be a truthy string)."""
    if not isinstance(value, bool):
        raise VitacError(f"{what} must be true or false, got {value!r}; write e.g. --set {what}=false")


def subsample(n: int, max_frames: int) -> torch.Tensor:
    """Up to ``max_frames`` evenly spaced frame indices of ``n``: statistics of large maps on a budget."""
    return torch.linspace(0, n - 1, min(n, max_frames)).round().long().unique()


@dataclasses.dataclass
class PolicyConfig:
    """Base of the family configs: (de)serialization, presets and the one dataset-to-config path.

    A family sets ``presets`` ({preset: {"model": fields, "train": loop entries}}) and ``not_options``
    (fields the dataset or the code fills, never a user option), and may override ``dataset_fields``.
    """

    presets: ClassVar[dict] = {p: {"model": {}, "train": {}} for p in PRESETS}
    not_options: ClassVar[frozenset] = frozenset({"preset", "proprio_dim", "action_dim"})
    # Fields a saved config may lack (written before the field existed), with the value that rebuilds
    # the network it was trained as; ``Policy.from_config`` fills them in.
    legacy_defaults: ClassVar[dict] = {}

    def __post_init__(self):
        self.validate()

    def validate(self):
        """Raise a VitacError naming the bad field and its fix; returns self."""
        check_choice("preset", self.preset, PRESETS)
        return self

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict):
        """The config of ``d`` (a ``to_dict`` output, e.g. config.json's ``model``): lists become tuples
        where the field's default is a tuple; unknown fields are a VitacError."""
        names = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise VitacError(f"unknown {cls.__name__} fields {unknown}; this checkpoint was written by another "
                             "version, or the option is misspelled")
        kw = {}
        for k, v in d.items():
            default = names[k].default if names[k].default is not dataclasses.MISSING else None
            kw[k] = tuple(v) if isinstance(v, list) and isinstance(default, tuple) else v
        return cls(**kw)

    @classmethod
    def from_preset(cls, preset: str = "cpu", **overrides):
        check_choice("preset", preset, PRESETS)
        return cls.from_dict({"preset": preset, **cls.presets[preset]["model"], **overrides})

    @classmethod
    def option_names(cls) -> set:
        return {f.name for f in dataclasses.fields(cls)} - cls.not_options

    @classmethod
    def dataset_fields(cls, name: str, info: dict, model: dict) -> dict:
        """Fields read from the dataset ``info`` given the user's model options ``model``."""
        return {"proprio_dim": int(info["proprio_dim"]), "action_dim": int(info["action_dim"])}

    @classmethod
    def from_dataset(cls, name: str, preset: str, info: dict, options: dict | None = None):
        """(model config, training hyperparameters) from a dataset's ``info`` and the user's ``options``.

        ``options`` may hold any field of the config (e.g. ``chunk_size``, ``tactile_repr``) and any
        training-preset key (e.g. ``lr``); anything else is a VitacError naming the allowed keys. The
        training entries are the loop's preset, then the family's, then the options.
        """
        check_choice("preset", preset, PRESETS)
        names = cls.option_names()
        model, train = {}, {}
        for k, v in dict(options or {}).items():
            if k in names:
                model[k] = v
            elif k in TRAIN_PRESETS[preset]:
                train[k] = v
            else:
                raise VitacError(f"unknown option {k!r} for {name}; choose from: "
                                 f"{', '.join(sorted(names | set(TRAIN_PRESETS[preset])))}")
        cfg = cls.from_preset(preset, **{**model, **cls.dataset_fields(name, info, model)})
        return cfg, {**TRAIN_PRESETS[preset], **cls.presets[preset]["train"], **train}


class Policy(nn.Module):
    """Base class of every policy; the parts each family must provide raise NotImplementedError."""

    name: str = "base"
    names: tuple = ()
    config_class: type = PolicyConfig

    def __init__(self):
        super().__init__()
        self.config: dict = {}

    # ---- construction ------------------------------------------------------------------------
    def config_layout(self, cfg: PolicyConfig, train: dict | None, obs_shapes: dict | None, task: str | None,
                      obs_keys: list, chunk_size: int, **entries) -> dict:
        """The config.json layout every family writes; ``entries`` add or set family entries."""
        return {"policy": self.name, "preset": cfg.preset, "options": {}, "task": task, "model": cfg.to_dict(),
                "train": dict(train or {}), "obs_keys": list(obs_keys), "obs_shapes": dict(obs_shapes or {}),
                "chunk_size": int(chunk_size), "action_offset": 0, "obs_horizon": 1, **entries}

    @classmethod
    def from_dataset(cls, name: str, preset: str, info: dict, options: dict | None = None) -> "Policy":
        """The policy ``name`` sized for a dataset; a name of a subclass builds that subclass."""
        target = policy_class(name)
        if target is not cls:
            if not issubclass(target, cls):
                raise VitacError(f"{cls.__name__} builds {', '.join(cls.names)}, not {name!r}; "
                                 f"use policy_class({name!r})")
            return target.from_dataset(name, preset, info, options)
        cfg, train = cls.config_class.from_dataset(name, preset, info, options or {})
        pol = cls(cfg, train, task=info.get("task"))
        missing = [k for k in pol.config["obs_keys"] if k not in info["shapes"]]
        if missing:
            hint = " (record the dataset with --flows)" if any(k.startswith("flow/") for k in missing) else ""
            raise VitacError(f"{name} (tactile_repr={cfg.tactile_repr}) needs dataset entries {', '.join(missing)} "
                             f"that the dataset lacks{hint}; re-record it or pick another option")
        pol.config["obs_shapes"] = {k: list(info["shapes"][k]) for k in pol.config["obs_keys"]}
        pol.config["options"] = dict(options or {})
        return pol

    @classmethod
    def from_config(cls, config: dict) -> "Policy":
        """The architecture of a saved ``config`` (config.json), untrained; load the weights next."""
        cfg = cls.config_class.from_dict({**cls.config_class.legacy_defaults, **config["model"]})
        pol = cls(cfg, config.get("train"), config.get("obs_shapes"), config.get("task"))
        pol.config["options"] = config.get("options", {})
        return pol

    # ---- training ----------------------------------------------------------------------------
    def fit_stats(self, td: TensorDict, max_frames: int = 2000) -> dict:
        """Normalization statistics from the TRAINING frames, stored as buffers; returns a summary."""
        raise NotImplementedError

    def loss(self, batch: TensorDict) -> TensorDict:
        """Scalar entries; those named ``loss_*`` are summed and optimized, the rest are logged."""
        raise NotImplementedError

    def param_groups(self) -> list:
        """The optimizer's parameter groups (default: one group of every parameter)."""
        return [{"params": list(self.parameters())}]

    def on_step_end(self, step: int | None = None) -> None:
        """Called after every optimizer step (e.g. an EMA update)."""

    # ---- acting ------------------------------------------------------------------------------
    @property
    def device(self) -> torch.device:
        """Where the weights are (``load_policy(path, device)``); ``act`` moves observations there."""
        return next(self.parameters()).device

    def predict_chunk(self, obs: TensorDict) -> torch.Tensor:
        """Action chunk (B, K, A) in env units."""
        raise NotImplementedError

    def act(self, td: TensorDict) -> TensorDict:
        """Set ``td["action"]``, batched over env rows."""
        raise NotImplementedError

    def reset(self, env_ids=None, seeds=None) -> None:
        """Clear the executor state of all env rows, or of ``env_ids``."""
        raise NotImplementedError

    def check_obs_keys(self, env_shapes) -> None:
        """Raise a VitacError when the env lacks a key this policy reads, or gives it another shape.

        ``env_shapes``: {key (tuple or "a/b"): shape} or a TensorDict/Composite spec of one (unbatched) step.
        """
        if hasattr(env_shapes, "keys") and not isinstance(env_shapes, dict):
            env_shapes = {key_str(k): tuple(env_shapes[k].shape)
                          for k in env_shapes.keys(include_nested=True, leaves_only=True)}
        got = {key_str(k): tuple(v) for k, v in env_shapes.items()}
        for k in self.config["obs_keys"]:
            want = tuple(self.config["obs_shapes"][k])
            if k not in got:
                raise VitacError(f"the env has no observation {k!r}, which this {self.config['policy']} checkpoint "
                                 f"reads (it has: {', '.join(sorted(got))}); make the env with the dataset's "
                                 "sensors/cameras, or train on data that matches the env")
            if tuple(got[k]) != want:
                raise VitacError(f"observation {k!r} has shape {tuple(got[k])} in the env but {want} in the "
                                 "training data; make the env with the dataset's resolutions (meta.json)")
