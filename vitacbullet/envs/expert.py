"""The scripted expert as a torchrl policy.

The expert's state machine runs inside the env (it reads privileged simulator state, and in a
multi-process collector the policy lives apart from the env); the env publishes its next action as
``("privileged", "expert_action")`` and this module copies it to ``"action"``.
"""
from __future__ import annotations

from tensordict.nn import TensorDictModuleBase

from vitacbullet.errors import VitacError

EXPERT_KEY = ("privileged", "expert_action")


class ExpertPolicy(TensorDictModuleBase):
    in_keys = [EXPERT_KEY]
    out_keys = ["action"]

    def forward(self, td):
        if EXPERT_KEY not in td.keys(True):
            raise VitacError("the expert policy needs an env made with expert=True "
                             "(it publishes ('privileged', 'expert_action'))")
        td.set("action", td.get(EXPERT_KEY).clone())
        return td
