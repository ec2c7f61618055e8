"""The channel-aware reference (docs/network.md): qp_aware is qp_observer on the ideal channel,
and on ring4 it reaches what the network page states under delay and loss."""

from __future__ import annotations

import numpy as np
import pytest

import coop_marl
from coop_marl import policies


def final_error(policy: str, seed: int = 0, **overrides) -> float:
    env = coop_marl.parallel_env("ring4", **overrides)
    pol = policies.make(policy, env)
    obs, _ = env.reset(seed=seed)
    while env.agents:
        obs, _, _, _, infos = env.step(pol(obs))
    return float(np.mean([i["tracking_error"] for i in infos.values()]))


def test_on_the_ideal_channel_qp_aware_is_qp_observer_bit_for_bit():
    a, b = coop_marl.parallel_env("star6", max_cycles=80), coop_marl.parallel_env("star6", max_cycles=80)
    pa, pb = policies.make("qp_aware", a), policies.make("qp_observer", b)
    oa, _ = a.reset(seed=2)
    ob, _ = b.reset(seed=2)
    while a.agents:
        ua, ub = pa(oa), pb(ob)
        assert all(np.array_equal(ua[k], ub[k]) for k in ua)
        oa, *_ = a.step(ua)
        ob, *_ = b.step(ub)


@pytest.mark.parametrize("channel, bound, blind_at_least", [
    ({"delay": 5}, 0.5e-3, 5e-3),     # qp_observer: 9.35 mm
    ({"delay": 15}, 2e-3, 20e-3),     # 27.4 mm
    ({"loss": 0.3}, 1e-3, None),      # 0.86 mm
])
def test_message_ages_recover_what_delay_and_loss_cost(channel, bound, blind_at_least):
    aware = final_error("qp_aware", channel=channel)
    assert aware <= bound
    if blind_at_least is not None:
        assert final_error("qp_observer", channel=channel) >= blind_at_least
