"""gvdn: G-VDN (VDN with a relational-network team reward) on ma-gym's Switch grid.

The grid layer: ``Switch`` (the env), ``RelationalNetwork`` (who cares about whom),
the batched VDN/G-VDN trainer and ``load_policy`` for trained agents.
"""

import gymnasium as _gym

from gvdn.errors import GvdnError
from gvdn.planner import Plan, optimal_plan
from gvdn.policy import GridPolicy, load_policy
from gvdn.relational import RelationalNetwork
from gvdn.switch import ACTION_NAMES, AGENT_NAMES, Switch, SwitchOptions, VecSwitch

__all__ = ["ACTION_NAMES", "AGENT_NAMES", "GridPolicy", "GvdnError", "Plan", "RelationalNetwork", "Switch",
           "SwitchOptions", "VecSwitch", "load_policy", "optimal_plan"]

for _n in (2, 3, 4):
    _id = f"gvdn/Switch{_n}-v0"
    if _id not in _gym.registry:
        _gym.register(_id, entry_point="gvdn.switch:Switch", kwargs={"n_agents": _n}, max_episode_steps=None,
                      disable_env_checker=True)  # per-agent reward/flag arrays, which the checker expects scalar
    _id = f"gvdn/SwitchTeam{_n}-v0"
    if _id not in _gym.registry:  # the joint problem as one agent: scalar team reward, env checker on
        _gym.register(_id, entry_point="gvdn.team_env:SwitchTeam", kwargs={"n_agents": _n}, max_episode_steps=None)
