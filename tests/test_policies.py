"""The policy registry and the one Policy contract: every name builds, saves and loads with one config layout."""
import json

import pytest
import torch

from vitacbullet.algorithms import policy_class, policy_names
from vitacbullet.algorithms.act.modeling_act import ACTPolicy
from vitacbullet.algorithms.common.base import Policy, PolicyConfig
from vitacbullet.algorithms.vitacmotor.modeling_vitacmotor import ViTacMotorPolicy
from vitacbullet.data.dataset import dataset_info, load_dataset
from vitacbullet.data.synthetic import write_synthetic_dataset
from vitacbullet.errors import VitacError
from vitacbullet.training.checkpoint import load_policy, resolve_checkpoint, save_checkpoint

LAYOUT = {"policy", "preset", "options", "task", "model", "train", "obs_keys", "obs_shapes", "chunk_size",
          "action_offset", "obs_horizon", "executor", "n_action_steps"}


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    path = write_synthetic_dataset(tmp_path_factory.mktemp("pol") / "d", episodes=2, steps=8, camera_hw=(16, 16),
                                   tactile_hw=(12, 16))
    td, meta = load_dataset(path)
    return td, dataset_info(td, meta)


def test_names_in_order_and_unknown_is_clear():
    assert policy_names() == ("act", "act_t", "tactile_act", "vitacmotor", "dp", "policy_consensus")
    with pytest.raises(VitacError, match="unknown policy 'actt'.*act, act_t, tactile_act, vitacmotor, dp"):
        policy_class("actt")


def test_vitacmotor_has_its_own_class():
    assert policy_class("vitacmotor") is ViTacMotorPolicy and ViTacMotorPolicy is not ACTPolicy
    assert policy_class("act") is ACTPolicy and policy_class("tactile_act") is ACTPolicy


@pytest.mark.parametrize("name", ["act", "act_t", "tactile_act", "vitacmotor", "dp", "policy_consensus"])
def test_every_policy_builds_saves_and_loads_in_one_layout(name, data, tmp_path):
    torch.set_num_threads(1)
    td, info = data
    torch.manual_seed(0)
    cls = policy_class(name)
    pol = cls.from_dataset(name, "tiny", info, {})
    assert isinstance(pol, Policy) and isinstance(pol.cfg, PolicyConfig) and pol.config["policy"] == name
    assert LAYOUT <= set(pol.config) and pol.config["model"] == pol.cfg.to_dict()
    pol.fit_stats(td)
    save_checkpoint(tmp_path / "run", pol, step=1)
    saved = json.loads((resolve_checkpoint(tmp_path / "run") / "config.json").read_text())
    assert LAYOUT <= set(saved) and saved["model"] == pol.config["model"]
    back = load_policy(tmp_path / "run")
    assert type(back) is cls and back.cfg == pol.cfg
    assert set(back.config) == set(saved)  # nothing lost or added by the round trip
    obs = td[:1].clone()
    if hasattr(pol, "seed"):  # the diffusion family samples: same generator seed, same chunk
        pol.seed(0), back.seed(0)
    assert torch.equal(pol.eval().predict_chunk(obs), back.predict_chunk(obs))


def test_a_family_builds_only_its_own_names(data):
    _, info = data
    assert type(ACTPolicy.from_dataset("vitacmotor", "tiny", info, {})) is ViTacMotorPolicy
    with pytest.raises(VitacError, match="ACTPolicy builds act, act_t, tactile_act, not 'dp'"):
        ACTPolicy.from_dataset("dp", "tiny", info, {})


def test_another_format_version_is_a_clear_error(data, tmp_path):
    _, info = data
    save_checkpoint(tmp_path / "run", policy_class("act").from_dataset("act", "tiny", info, {}), step=1)
    f = resolve_checkpoint(tmp_path / "run") / "config.json"
    cfg = json.loads(f.read_text())
    cfg["checkpoint"]["format_version"] = 1
    f.write_text(json.dumps(cfg))
    with pytest.raises(VitacError, match="format version 1, this vitacbullet reads version 2; train it again"):
        load_policy(tmp_path / "run")


def test_config_validation_runs_at_construction():
    from vitacbullet.algorithms.diffusion.configuration_diffusion import DiffusionConfig
    from vitacbullet.algorithms.vitacmotor.configuration_vitacmotor import ViTacMotorConfig

    with pytest.raises(VitacError, match="unknown fusion 'sum'"):
        ViTacMotorConfig(fusion="sum")
    with pytest.raises(VitacError, match="n_action_steps must be in 1..horizon=16"):
        DiffusionConfig(n_action_steps=17)
