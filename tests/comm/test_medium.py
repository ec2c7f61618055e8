"""The shared medium (docs/network.md): a receiver hears at most ``capacity`` messages sent in
one step; when more of its neighbours send, all of them collide there and are lost on those
links. Counted in the infos, per link and on the board; changed by a channel event; nothing
changes where no receiver has more neighbours than the capacity."""

from __future__ import annotations

import numpy as np
import pytest

import coop_marl
from coop_marl import policies
from coop_marl.errors import ScenarioError


def _star_sends(capacity, pattern):
    """star6 (arm 0 the hub of leaves 1..5) in the send mode; at step t the arms of
    ``pattern[t]`` send (the hub never does). Returns each step's infos, hub ages, the env."""
    env = coop_marl.parallel_env("star6", action_mode="send", channel={"capacity": capacity})
    env.reset(seed=0)
    out = []
    for talkers in pattern:
        acts = {a: np.append(np.zeros(7), 1.0 if int(a[4:]) in talkers else -1.0) for a in env.agents}
        _, _, _, _, infos = env.step(acts)
        ages = env.local_view("arm_0").neighbor_ages
        out.append((infos, ages))
    return out, env


def test_a_star_hub_hears_at_most_capacity_senders_and_more_collide_all():
    pattern = [{1, 2}, {1, 2, 3}, {4}, {1, 2, 3, 4, 5}, set(), {5, 3}]
    steps, env = _star_sends(2, pattern)
    collided_at_hub = [infos["arm_0"]["messages_collided"] for infos, _ in steps]
    assert collided_at_hub == [0, 3, 0, 5, 0, 0]  # 3 > 2 and 5 > 2 senders: every one of them lost at the hub
    for (infos, _), talkers in zip(steps, pattern):  # a leaf hears the hub alone (which never sends): nothing collides there
        assert all(infos[f"arm_{k}"]["messages_collided"] == 0 for k in range(1, 6))
        assert {a for a, i in infos.items() if i["messages_sent"]} == {f"arm_{k}" for k in talkers}
    # what the hub holds: a message that collided is a lost one, its age grows from the last one heard
    expected = [{1: 0, 2: 0, 3: 1, 4: 1, 5: 1},  # step 1: 1 and 2 heard
                {1: 1, 2: 1, 3: 2, 4: 2, 5: 2},  # step 2: 1, 2 and 3 collided
                {1: 2, 2: 2, 3: 3, 4: 0, 5: 3},  # step 3: 4 alone, heard
                {1: 3, 2: 3, 3: 4, 4: 1, 5: 4},  # step 4: all five collided
                {1: 4, 2: 4, 3: 5, 4: 2, 5: 5},  # step 5: silence
                {1: 5, 2: 5, 3: 0, 4: 3, 5: 0}]  # step 6: 3 and 5 heard
    for t, (_, ages) in enumerate(steps):
        assert ages == {f"arm_{k}": a for k, a in expected[t].items()}, t
    # the per-link record: the collisions on each directed link (hub ← leaf), the load as sent
    ch = env.system.channel
    per_link = {(int(r), int(s)): int(c) for (r, s), c in zip(ch.link_ends, ch.link_collisions)}
    assert per_link == {(0, 1): 2, (0, 2): 2, (0, 3): 2, (0, 4): 1, (0, 5): 1, (1, 0): 0, (2, 0): 0, (3, 0): 0, (4, 0): 0, (5, 0): 0}
    sent = {(int(r), int(s)): int(c) for (r, s), c in zip(ch.link_ends, ch.link_messages)}
    assert sent[(0, 1)] == 3 and sent[(0, 5)] == 2  # what collided was sent: the load counts it


def test_capacity_one_lets_a_lone_sender_through():
    steps, _ = _star_sends(1, [{3}, {3, 4}, {4}])
    assert [infos["arm_0"]["messages_collided"] for infos, _ in steps] == [0, 2, 0]
    assert [ages["arm_3"] for _, ages in steps] == [0, 1, 2] and [ages["arm_4"] for _, ages in steps] == [1, 2, 0]


def _episode(scenario, policy, steps, **kw):
    env = coop_marl.parallel_env(scenario, **kw)
    pol = policies.make(policy, env)
    obs, _ = env.reset(seed=1)
    out = []
    for _ in range(steps):
        obs, rew, term, trunc, infos = env.step(pol(obs))
        out.append(({a: o.tobytes() for a, o in obs.items()}, rew, {a: {k: v for k, v in i.items() if k != "qp_solve_time"}
                                                                     for a, i in infos.items()}))
    load = env.system.channel.link_messages.copy()
    env.close()
    return out, load


@pytest.mark.parametrize("scenario, policy, capacity", [("star6", "qp_observer", 5), ("lossy6", "qp_aware", 2),
                                                       ("grid9", "qp", 4)])
def test_a_capacity_no_receiver_exceeds_changes_nothing_bit_for_bit(scenario, policy, capacity):
    base = coop_marl.load_scenario(scenario)
    assert max(d for _, d in coop_marl.parallel_env(scenario).topology.graph.degree) <= capacity
    medium = {"channel": {**base.to_dict().get("channel", {}), "capacity": capacity}}
    a, load_a = _episode(scenario, policy, 40)
    b, load_b = _episode(scenario, policy, 40, **medium)
    assert a == b and np.array_equal(load_a, load_b)


def test_no_limit_leaves_every_digest_and_a_limit_changes_it():
    lossy = coop_marl.load_scenario("lossy6")
    assert "capacity" not in lossy.to_dict()["channel"]
    limited = coop_marl.load_scenario("ring4", channel={"capacity": 1})
    assert limited.digest() != coop_marl.load_scenario("ring4").digest()
    assert coop_marl.Scenario.from_dict(limited.to_dict()) == limited
    assert "a shared medium of 1 message per receiver and step" in limited.channel.describe()


@pytest.mark.parametrize("capacity", [0, -2])
def test_a_capacity_below_one_is_refused_with_the_value_and_the_fix(capacity):
    with pytest.raises(ScenarioError, match=rf"channel.capacity = {capacity} must be a whole number of messages >= 1.*leave the key out"):
        coop_marl.load_scenario("ring4", channel={"capacity": capacity})
    with pytest.raises(ScenarioError, match=rf"events\[0\] \(channel\).channel.capacity = {capacity} must be"):
        coop_marl.load_scenario("ring4", events=[{"kind": "channel", "step": 3, "channel": {"capacity": capacity}}])


def test_a_channel_event_sets_the_capacity_at_its_step_and_another_lifts_it():
    events = [{"kind": "channel", "step": 10, "channel": {"capacity": 2}}, {"kind": "channel", "step": 20, "channel": {}}]
    env = coop_marl.parallel_env("star6", events=events)
    pol = policies.make("qp_observer", env)
    obs, _ = env.reset(seed=0)
    hub = []
    for _ in range(30):
        obs, _, _, _, infos = env.step(pol(obs))
        hub.append(infos["arm_0"]["messages_collided"])
        assert all(infos[f"arm_{k}"]["messages_collided"] == 0 for k in range(1, 6))
    # every leaf sends every step: from the step the event fires on, all five collide at the hub
    assert hub == [0] * 9 + [5] * 10 + [0] * 11
    assert int(env.system.channel.link_collisions.sum()) == 50


def test_the_board_counts_collisions_per_agent_step(tmp_path):
    from coop_marl.benchmark.rollout import Job, run_episode
    from coop_marl.task.scenario import scenario_dir

    text = (scenario_dir() / "star6.toml").read_text(encoding="utf-8")
    path = tmp_path / "medium6.toml"
    path.write_text(text.replace('name = "star6"', 'name = "medium6"').replace("max_cycles = 600", "max_cycles = 20")
                    + "\n[channel]\ncapacity = 3\n", encoding="utf-8")
    result = run_episode(Job("qp_observer", str(path), 0))
    assert result.failed is None, result.failed
    assert result.metrics["collided"] == pytest.approx(5 * 20 / (6 * 20))  # five at the hub every step, over 6 arms' steps
    assert run_episode(Job("qp_observer", "star6", 0, max_cycles=20)).metrics["collided"] == 0.0


def test_the_medium_family_draws_a_capacity_below_the_graph_s_degree():
    from coop_marl.task.family import load_family
    from coop_marl.task.scenario import split_names

    fam = load_family("medium")
    assert len(fam.test) >= 24 and fam.train_from > max(fam.test) and not set(fam.test) & set(fam.train(500))
    draws = [load_scenario_named(n) for n in split_names("medium:test")]
    assert len({s.digest() for s, _ in draws}) == len(draws)
    assert all({"family", "medium", "test", "hard"} <= set(s.tags) for s, _ in draws)
    for s, degrees in draws:
        assert s.channel.capacity in (1, 2, 3) and s.neighbor_slots == 6 and 5 <= s.num_arms <= 8
        assert max(degrees) > s.channel.capacity  # some receiver is crowded on every draw
        assert 3 <= max(degrees) <= 6
        assert all(e.kind == "channel" and e.channel.capacity in (1, 2, 3) for e in s.events)
    crowded = [sum(d > s.channel.capacity for d in degrees) / len(degrees) for s, degrees in draws]
    assert np.mean(crowded) > 0.5  # most receivers, over the split
    assert any(s.events for s, _ in draws) and not all(s.events for s, _ in draws)


def load_scenario_named(name):
    s = coop_marl.load_scenario(name)
    env = coop_marl.parallel_env(s)
    degrees = [d for _, d in env.topology.graph.degree]
    env.close()
    return s, degrees


def test_sending_every_step_on_a_complete_graph_of_capacity_one_hears_nothing_after_the_handshake():
    env = coop_marl.parallel_env("medium:1", max_cycles=30)  # 5 arms, complete graph, capacity 1
    assert env.scenario.topology.kind == "complete" and env.scenario.channel.capacity == 1
    pol = policies.make("qp_observer", env)
    obs, _ = env.reset(seed=0)
    while env.agents:
        obs, _, _, _, infos = env.step(pol(obs))
        assert all(i["messages_collided"] == 4 for i in infos.values())
    assert all(a == 30 for a in env.local_view("arm_2").neighbor_ages.values())
