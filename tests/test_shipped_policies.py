"""Every shipped policy, run greedily, gives the rewards and crossing order recorded with it."""

import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from gvdn import GvdnError, RelationalNetwork, Switch, load_policy
from gvdn.relational import PRESETS
from gvdn_lab.crossing import crossing_order

SHIPPED = Path(str(resources.files("gvdn.policies")))
NOT_OPTIMUM_ORDER: tuple[str, ...] = ()
"""Presets whose shipped policy does not cross in the optimum's order (README, Results)."""
INDEX = json.loads((SHIPPED / "index.json").read_text()) if (SHIPPED / "index.json").exists() else {}


def test_every_preset_ships_a_policy_under_3_mb():
    assert sorted(INDEX) == sorted(PRESETS)
    assert sum(p.stat().st_size for p in SHIPPED.glob("*.npz")) < 3 * 2**20


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_shipped_policy_replays_its_record(preset):
    policy = load_policy(preset)
    record = policy.meta["shipped"]
    assert policy.network == RelationalNetwork.preset(preset)
    env = Switch(n_agents=policy.n_agents, **policy.env_kwargs)
    obs, info = env.reset()
    total, trace = np.zeros(policy.n_agents), [info["positions"]]
    done = False
    while not done:
        obs, r, term, trunc, info = env.step(policy.act(obs))
        total += r
        trace.append(info["positions"])
        done = bool((term | trunc).all())
    np.testing.assert_allclose(total, record["rewards"], atol=1e-6)
    assert list(crossing_order(np.array(trace))) == record["order"]
    assert (record["order"] == record["optimum"]["order"]) == record["follows_optimum"]


def test_shipped_policies_follow_the_optimum_except_where_recorded():
    """Where no trained seed followed the optimum's order the README says so; keep that list honest."""
    assert sorted(k for k, v in INDEX.items() if not v["follows_optimum"]) == sorted(NOT_OPTIMUM_ORDER)


def test_unknown_name_is_not_a_shipped_policy():
    with pytest.raises(GvdnError, match="no such file"):
        load_policy("fig2z")


@pytest.mark.parametrize("preset", ["fig2b", "fig2i"])
def test_full_observable_policy_acts_on_a_default_switch(preset):
    """Switch's default (own-position) observations, stacked, are the full observation: same actions."""
    policy = load_policy(preset)
    assert policy.env_kwargs["full_observable"]
    own = Switch(n_agents=policy.n_agents)
    full = Switch(n_agents=policy.n_agents, **policy.env_kwargs)
    (o_own, _), (o_full, _) = own.reset(), full.reset()
    done = False
    while not done:
        actions = policy.act(o_own)
        np.testing.assert_array_equal(actions, policy.act(o_full))
        np.testing.assert_array_equal(policy.act(np.stack([o_own, o_own])), [actions, actions])  # batched
        o_own, _, term, trunc, _ = own.step(actions)
        o_full, *_ = full.step(actions)
        done = bool((term | trunc).all())
    with pytest.raises(GvdnError, match="observation shape"):
        policy.act(o_own[:, :2])
