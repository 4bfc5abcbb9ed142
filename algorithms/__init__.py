"""The policies, one folder per family; importing this package registers every policy name.

``policy_class(name)`` and ``policy_names()`` (algorithms/common/base.py) read the registry. The
families are imported in the order ``policy_names()`` lists them (the registry keeps registration order).
"""
# isort: off
from vitacbullet.algorithms.common.base import Policy, PolicyConfig, policy_class, policy_names, register_policy
from vitacbullet.algorithms.act import modeling_act  # noqa: F401  act, act_t, tactile_act
from vitacbullet.algorithms.vitacmotor import modeling_vitacmotor  # noqa: F401  vitacmotor
from vitacbullet.algorithms.diffusion import modeling_diffusion  # noqa: F401  dp
from vitacbullet.algorithms.consensus import modeling_consensus  # noqa: F401  policy_consensus
# isort: on

__all__ = ["Policy", "PolicyConfig", "policy_class", "policy_names", "register_policy"]
