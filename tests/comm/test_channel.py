"""The message channel per link (docs/network.md): delay and jitter, loss, rate limit,
quantisation, message ages, the load as sent, channel events, replay and the digest."""

from __future__ import annotations

import numpy as np
import pytest

import coop_marl
from coop_marl import policies
from coop_marl.comm.channel import MESSAGE_BYTES
from coop_marl.comm.protocol import EventTriggered, Protocol, Requested, Silent
from coop_marl.errors import PolicyError, ScenarioError


def sent_by_step(env, steps, policy="qp_observer", seed=0):
    """Roll ``steps`` steps; return every step's messages as sent (N, 12) and the snapshots."""
    pol = policies.make(policy, env)
    obs, _ = env.reset(seed=seed)
    snaps = [env.system.snapshot]
    for _ in range(steps):
        obs, *_ = env.step(pol(obs))
        snaps.append(env.system.snapshot)
    return snaps


def message_of(snap):
    n = len(snap.measured_delta)
    return np.concatenate([snap.measured_delta, snap.estimate.reshape(n, 9)], axis=1)


def test_the_ideal_channel_hands_every_neighbour_this_steps_message():
    env = coop_marl.parallel_env("star6")
    for snap in sent_by_step(env, 20):
        tables = env.system.comm
        mask = tables.slot_mask
        np.testing.assert_array_equal(snap.heard[mask], message_of(snap)[tables.slots][mask])
        assert not snap.age[mask].any()


def test_a_fixed_delay_hands_over_the_message_of_d_steps_ago_and_its_age():
    d = 4
    env = coop_marl.parallel_env("ring4", channel={"delay": d})
    snaps = sent_by_step(env, 15)
    tables = env.system.comm
    for t, snap in enumerate(snaps):
        then = snaps[max(0, t - d)]
        np.testing.assert_array_equal(snap.heard, message_of(then)[tables.slots] * tables.slot_mask[:, :, None])
        assert np.all(snap.age[tables.slot_mask] == min(t, d))
        view = env.local_view("arm_1") if t == len(snaps) - 1 else None
    assert view.neighbor_ages == {"arm_0": d, "arm_2": d}


def test_jitter_keeps_ages_inside_delay_plus_jitter_and_never_goes_back():
    d, j = 3, 4
    env = coop_marl.parallel_env("ring4", channel={"delay": d, "jitter": j})
    snaps = sent_by_step(env, 200)
    ages = np.array([s.age[env.system.comm.slot_mask] for s in snaps[d + j:]])
    assert ages.min() >= d and ages.max() <= d + j
    assert len(np.unique(ages)) > 2  # the lateness really varies
    sent_step = np.array([[t] for t in range(d + j, len(snaps))]) - ages
    assert np.all(np.diff(sent_step, axis=0) >= 0)  # a newer message is never replaced by an older one


def test_loss_drops_the_configured_share_and_ages_grow_geometrically():
    loss = 0.4
    env = coop_marl.parallel_env("grid9", channel={"loss": loss})
    snaps = sent_by_step(env, 400)
    mask = env.system.comm.slot_mask
    ages = np.concatenate([s.age[mask] for s in snaps[50:]])
    # age k means k lost messages in a row after a delivered one: P(age = 0) = 1 − loss
    assert abs(np.mean(ages == 0) - (1 - loss)) < 0.03
    assert abs(np.mean(ages == 1) - loss * (1 - loss)) < 0.03
    # ... and what an arm holds is the message sent `age` steps ago on that link
    t = len(snaps) - 1
    snap, tables = snaps[t], env.system.comm
    for i, k in zip(*np.nonzero(mask)):
        j, a = tables.slots[i, k], snap.age[i, k]
        np.testing.assert_array_equal(snap.heard[i, k], message_of(snaps[t - a])[j])


def test_a_rate_limit_sends_once_every_period_and_the_load_counts_it():
    period = 5
    env = coop_marl.parallel_env("ring4", channel={"period": period})
    pol = policies.make("qp_observer", env)
    obs, _ = env.reset(seed=0)
    sent, links, bytes_, steps = 0, 0, 0, 0
    for _ in range(100):
        obs, _, _, _, infos = env.step(pol(obs))
        sent += sum(i["messages_sent"] for i in infos.values())
        links += sum(i["link_messages"] for i in infos.values())
        bytes_ += sum(i["bytes_sent"] for i in infos.values())
        steps += len(infos)
        assert env.system.snapshot.age.max() < period
    assert sent == 4 * (100 // period)
    assert links == 2 * sent and bytes_ == links * MESSAGE_BYTES  # a ring: two links per arm
    assert env.system.channel.link_messages.sum() == links  # the per-link count is the same load


def test_quantisation_rounds_what_is_sent_to_the_quantum():
    q = 1e-3
    env = coop_marl.parallel_env("ring4", channel={"quantum": q})
    snaps = sent_by_step(env, 10)
    snap = snaps[-1]
    mask = env.system.comm.slot_mask
    held = snap.heard[mask]
    np.testing.assert_allclose(held / q, np.round(held / q), atol=1e-9)
    exact = message_of(snap)[env.system.comm.slots][mask]
    assert np.abs(held - exact).max() <= q / 2 + 1e-12 and np.abs(held - exact).max() > 0


def test_the_channel_draws_from_the_episode_seed_and_replays():
    def pattern(seed):
        env = coop_marl.parallel_env("ring4", channel={"loss": 0.5, "jitter": 3})
        return np.array([s.age for s in sent_by_step(env, 60, seed=seed)])

    assert np.array_equal(pattern(3), pattern(3))
    assert not np.array_equal(pattern(3), pattern(4))


def test_save_and_restore_continue_a_lossy_channel_bit_for_bit():
    env = coop_marl.parallel_env("ring4", channel={"loss": 0.3, "delay": 2, "jitter": 2, "period": 2})
    pol = policies.make("qp_aware", env)
    obs, _ = env.reset(seed=1)
    for _ in range(30):
        obs, *_ = env.step(pol(obs))
    token, start = env.save_state(), obs

    def roll(obs):
        out = []
        for _ in range(30):
            obs, *_ = env.step(pol(obs))
            out.append((env.system.snapshot.heard.copy(), env.system.snapshot.age.copy()))
        return out

    first = roll(start)
    env.restore_state(token)
    again = roll(start)
    assert all(np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) for a, b in zip(first, again))


def test_a_channel_event_changes_the_links_mid_episode():
    env = coop_marl.parallel_env("ring4", events=[{"kind": "channel", "step": 50, "channel": {"period": 10}}])
    pol = policies.make("qp_observer", env)
    obs, _ = env.reset(seed=0)
    per_step = []
    for _ in range(100):
        obs, _, _, _, infos = env.step(pol(obs))
        per_step.append(sum(i["messages_sent"] for i in infos.values()))
    assert per_step[:49] == [4] * 49
    assert sum(per_step[50:]) == 4 * 5  # one message every 10 steps from step 50 on
    assert env.schedule.link.period == 10


def test_a_delay_event_is_the_channels_delay():
    env = coop_marl.parallel_env("ring4", events=[{"kind": "delay", "step": 5, "delay": 3}])
    sent_by_step(env, 20)
    assert env.schedule.link.delay == 3 and env.system.snapshot.age.max() == 3


@pytest.mark.parametrize("channel, fragment", [
    ({"loss": 1.0}, "loss = 1.0 must be a probability in [0, 1)"),
    ({"period": 0}, "period = 0 must be >= 1"),
    ({"jitter": -1}, "jitter = -1 must be in"),
    ({"delay": 5000}, "delay = 5000 must be in 0..1000"),
    ({"quantum": -0.1}, "quantum = -0.1 must be >= 0"),
    ({"lag": 3}, "unknown key 'lag' in scenario.channel"),
])
def test_a_bad_channel_is_refused_with_the_key_and_the_range(channel, fragment):
    with pytest.raises(ScenarioError) as e:
        coop_marl.load_scenario("ring4", channel=channel)
    assert fragment in str(e.value)


def test_a_channel_event_needs_its_table():
    with pytest.raises(ScenarioError, match="a channel event needs a channel table"):
        coop_marl.load_scenario("ring4", events=[{"kind": "channel", "step": 3}])
    with pytest.raises(ScenarioError, match="only a channel event has one"):
        coop_marl.load_scenario("ring4", events=[{"kind": "delay", "step": 3, "delay": 1, "channel": {}}])


def test_the_ideal_channel_leaves_the_digest_as_it_was_and_a_real_one_changes_it():
    ring4 = coop_marl.load_scenario("ring4")
    assert coop_marl.load_scenario("ring4", channel={}).digest() == ring4.digest()
    assert "channel" not in ring4.to_dict()
    lossy = coop_marl.load_scenario("ring4", channel={"loss": 0.1})
    assert lossy.digest() != ring4.digest()
    assert coop_marl.Scenario.from_dict(lossy.to_dict()) == lossy


def test_policies_that_use_no_messages_send_none_and_the_central_one_reaches_everyone():
    for name, links in (("zero", 0), ("random", 0), ("qp_central", 5)):
        env = coop_marl.parallel_env("star6")
        pol = policies.make(name, env)
        obs, _ = env.reset(seed=0)
        obs, _, _, _, infos = env.step(pol(obs))
        obs, _, _, _, infos = env.step(pol(obs))
        assert all(i["link_messages"] == links for i in infos.values()), name
        assert all(i["messages_sent"] == (links > 0) for i in infos.values()), name


def test_event_triggered_sending_waits_while_the_prediction_holds():
    """A message moving exactly as its last one predicted is not sent; one that moved more than
    the threshold is."""
    env = coop_marl.parallel_env("ring4")
    env.reset(seed=0)
    ch = env.system.channel
    dt = ch.dt
    last = np.zeros((4, 12))
    last[:, 6:9] = [0.01, 0.0, 0.0]  # v̂: 1 cm/s along x, no acceleration
    ch.last_sent[:] = last
    ch.last_rate[:] = [0.01, 0.0, 0.0]
    ch.last_step[:] = 10
    ch.box_step[:] = 10  # every receiver got it
    now = last.copy()
    now[:, 0:3] += 5 * dt * np.array([0.01, 0.0, 0.0])  # δ and r̂ five steps on, as predicted
    now[:, 3:6] += 5 * dt * np.array([0.01, 0.0, 0.0])
    rule = EventTriggered(threshold=1e-5, horizon=0.0, boost=0.0)
    assert not rule.wants(ch, 15, now).any()
    now[2, 1] += 2e-5  # arm 2's δ moved 0.02 mm off the prediction
    assert rule.wants(ch, 15, now).tolist() == [False, False, True, False]
    now[1, 6] += 1e-5  # arm 1's v̂ changed by 0.01 mm/s: counts over a 10 s horizon
    assert rule.wants(ch, 15, now).tolist() == [False, False, True, False]
    assert EventTriggered(threshold=1e-5, horizon=10.0, boost=0.0).wants(ch, 15, now).tolist() == [False, True, True, False]
    # the threshold starts boost + 1 times higher and decays with time constant `decay`
    lenient = EventTriggered(threshold=1e-6, horizon=0.0, boost=100.0, decay=1.0)
    assert not lenient.wants(ch, 15, now).any()
    ch.last_step[:] = ch.box_step[:] = 10 + int(10 / dt)  # the same message ten seconds into the episode
    assert lenient.wants(ch, 15 + int(10 / dt), now).tolist() == [False, False, True, False]


def test_event_triggered_qp_sends_less_and_still_tracks():
    def run(name):
        env = coop_marl.parallel_env("ring4", max_cycles=300)
        pol = policies.make(name, env)
        obs, _ = env.reset(seed=0)
        sent = steps = 0
        while env.agents:
            obs, _, _, _, infos = env.step(pol(obs))
            sent += sum(i["messages_sent"] for i in infos.values())
            steps += len(infos)
        return sent / steps, np.mean([i["tracking_error"] for i in infos.values()])

    every, event = run("qp_aware"), run("qp_event")
    assert every[0] == 1.0 and event[0] < 0.6
    assert event[1] < 1e-4  # 0.1 mm after 6 s


def test_protocols_are_checked():
    env = coop_marl.parallel_env("ring4")
    with pytest.raises(PolicyError, match="takes a coop_marl.comm.Protocol"):
        env.use_protocol("silent")
    with pytest.raises(PolicyError, match="pass observer=True too"):
        policies.make("qp", env, predict=True)
    with pytest.raises(ValueError, match="decay = 0"):
        EventTriggered(decay=0.0)
    env.use_protocol(Protocol(send=Silent()))
    assert isinstance(env.protocol.send, Silent)
    env.use_protocol(Protocol(send=Requested(), predict=True))
    assert env.protocol.predict


def test_the_send_action_mode_sends_what_the_policy_decides_and_shows_the_ages():
    from pettingzoo.test import parallel_api_test

    parallel_api_test(coop_marl.parallel_env("ring4", action_mode="send"), num_cycles=20)
    env = coop_marl.parallel_env("ring4", action_mode="send")
    lay = env.obs_layout
    assert env.action_space("arm_0").shape == (8,) and env.action_space("arm_0").high[-1] == 1.0
    obs, _ = env.reset(seed=0)
    talkers = {"arm_0", "arm_2"}  # arms 1 and 3 never send
    for _ in range(5):
        acts = {a: np.append(np.zeros(7), 1.0 if a in talkers else -1.0) for a in env.agents}
        obs, _, _, _, infos = env.step(acts)
        assert {a for a, i in infos.items() if i["messages_sent"]} == talkers
    # arm_0 hears arms 1 and 3 (silent since the handshake at step 0) and arm_2 hears them too
    assert obs["arm_0"][lay["neighbor_age"]][:2].tolist() == [5.0, 5.0]
    assert obs["arm_1"][lay["neighbor_age"]][:2].tolist() == [0.0, 0.0]  # arms 0 and 2 sent this step
    assert obs["arm_1"][lay["since_sent"]].tolist() == [5.0] and obs["arm_0"][lay["since_sent"]].tolist() == [0.0]
    assert env.local_view("arm_0").neighbor_ages == {"arm_1": 5, "arm_3": 5}
    with pytest.raises(coop_marl.errors.ActionError, match=r"with action_mode='send' an action is 7 joint velocities"):
        env.step(policies.make("qp", env)(obs))
    slots = env.num_slots
    assert coop_marl.parallel_env("ring4").obs_dim == env.obs_dim - slots - 2  # the default layout has no age or drift columns


def test_an_unknown_action_mode_is_refused():
    with pytest.raises(ScenarioError, match="action_mode = 'talk' is not supported; expected one of"):
        coop_marl.parallel_env("ring4", action_mode="talk")


def test_the_send_mode_observes_its_message_s_drift_from_the_receivers_prediction():
    """``message_drift`` is log10(1 + e / 10 µm), e the event rule's prediction error of the arm's
    message now: 0 on a step the arm sent, the channel's prediction error when it did not."""
    env = coop_marl.parallel_env("ring4", action_mode="send")
    lay = env.obs_layout
    obs, _ = env.reset(seed=0)
    for t in range(30):
        acts = {a: np.append(np.zeros(7), 1.0 if (a == "arm_0" or t % 10 == 0) else -1.0) for a in env.agents}
        obs, *_ = env.step(acts)
    sys_ = env.system
    snap = sys_.snapshot
    message = message_of(snap)
    err = sys_.channel.prediction_error(sys_.steps, message, EventTriggered.horizon)
    drift = np.array([obs[a][lay["message_drift"]][0] for a in env.possible_agents])
    assert drift[0] == 0.0  # arm_0 sent this step
    np.testing.assert_allclose(drift[1:], np.log10(1 + err[1:] / 1e-5), rtol=1e-5)
    assert (drift[1:] > 0).all()  # the formation converges: the silent arms' messages have moved


def test_message_cost_is_taken_per_message_sent_and_a_zero_cost_keeps_every_digest():
    from coop_marl.task.scenario import list_scenarios, load_scenario

    def rewards(cost, mode="individual"):
        env = coop_marl.parallel_env("ring4", action_mode="send", reward={"message_cost": cost, "mode": mode})
        env.reset(seed=0)
        out = []
        for t in range(6):
            acts = {a: np.append(np.zeros(7), 1.0 if a in ("arm_0", "arm_1") and t % 2 else -1.0) for a in env.agents}
            _, r, _, _, infos = env.step(acts)
            out.append(([r[a] for a in env.possible_agents], [infos[a]["messages_sent"] for a in env.possible_agents]))
        return np.array([o[0] for o in out]), np.array([o[1] for o in out])

    free, sent = rewards(0.0)
    priced, sent_again = rewards(0.25)
    assert sent.sum() == 6 and (sent == sent_again).all()  # arms 0 and 1 on steps 1, 3, 5
    np.testing.assert_allclose(free - priced, 0.25 * sent, atol=1e-12)
    team_free, _ = rewards(0.0, "team")
    team, _ = rewards(0.25, "team")
    np.testing.assert_allclose(team_free - team, 0.25 * sent.mean(axis=1, keepdims=True) * np.ones((1, 4)), atol=1e-12)
    for name in list_scenarios():
        s = load_scenario(name)
        assert s.digest() == s.with_overrides(message_cost=0.0).digest()
        assert s.digest() != s.with_overrides(message_cost=1e-3).digest()
        assert "message_cost" not in s.to_dict()["reward"]
    with pytest.raises(ScenarioError, match=r"reward.message_cost = -0.1 must be a finite number >= 0"):
        load_scenario("ring4", message_cost=-0.1)


def test_a_quantum_is_a_dead_band_of_the_event_rule():
    """On a quantised channel the rule does not count the first quantum of each coordinate's
    difference: rounding alone moves a value that far."""
    env = coop_marl.parallel_env("ring4")
    env.reset(seed=0)
    ch = env.system.channel
    ch.last_sent[:] = 0.0
    ch.last_rate[:] = 0.0
    ch.last_step[:] = 10
    now = np.zeros((4, 12))
    now[0, 0] = 3e-5  # δ off by 0.03 mm
    now[1, 3] = 1e-5  # r̂ off by 0.01 mm
    now[2, 6] = 4e-6  # v̂ off by 4 µm/s (over a 10 s horizon: 0.04 mm)
    np.testing.assert_allclose(ch.prediction_error(10, now, 10.0), [3e-5, 1e-5, 4e-5, 0.0], atol=1e-15)
    np.testing.assert_allclose(ch.prediction_error(10, now, 10.0, deadband=2e-5), [1e-5, 0.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(ch.prediction_error(10, now, 10.0, deadband=1e-6), [2.9e-5, 9e-6, 3e-5, 0.0], atol=1e-15)


def test_an_unheard_message_is_one_some_receiver_lacks_once_it_had_time_to_arrive():
    env = coop_marl.parallel_env("ring4", channel={"delay": 2, "jitter": 1})
    env.reset(seed=0)
    ch = env.system.channel
    ch.link = env.scenario.channel
    ch.last_step[:] = 20
    ch.box_step[:] = 20  # every receiver holds every arm's last message
    assert not ch.unheard(30).any()
    e = int(np.flatnonzero((ch.link_ends[:, 0] == 1) & (ch.link_ends[:, 1] == 2))[0])  # arm 1's copy of arm 2's
    ch.box_step[e] = 17
    assert not ch.unheard(23).any()  # 3 steps: still within the delay and jitter
    assert ch.unheard(24).tolist() == [False, False, True, False]
    rule = EventTriggered(threshold=1.0, horizon=0.0, boost=0.0)  # no drift could reach 1 m
    assert rule.wants(ch, 24, np.zeros((4, 12))).tolist() == [False, False, True, False]
    assert not EventTriggered(threshold=1.0, horizon=0.0, boost=0.0, retransmit=False).wants(ch, 24, np.zeros((4, 12))).any()


POOR = {"jitter": 3, "loss": 0.2, "quantum": 1e-4}


def _load_over(name, scenario, seed=0, **kw):
    """(messages per agent-step in each quarter of the episode, final error [m]) of ``name``."""
    env = coop_marl.parallel_env(scenario, **kw)
    pol = policies.make(name, env) if not isinstance(name, tuple) else policies.make(name[0], env, **name[1])
    obs, _ = env.reset(seed=seed)
    per_step = []
    while env.agents:
        obs, _, _, _, infos = env.step(pol(obs))
        per_step.append(np.mean([i["messages_sent"] for i in infos.values()]))
    quarters = np.array_split(np.array(per_step), 4)
    return [float(q.mean()) for q in quarters], float(np.mean([i["tracking_error"] for i in infos.values()]))


def test_qp_event_on_a_jittered_lossy_quantised_channel_stays_event_triggered_all_episode():
    load, err = _load_over("qp_event", "star6", max_cycles=800, channel=POOR)
    assert max(load) <= 0.5, load  # every quarter, not only the start
    # without the dead band every step's rounding is an event: it sends on (nearly) every step
    from coop_marl.comm import channel as channel_module

    plain = channel_module.Channel.prediction_error
    try:
        channel_module.Channel.prediction_error = lambda self, t, m, h=0.0, deadband=0.0: plain(self, t, m, h)
        load_plain, _ = _load_over("qp_event", "star6", max_cycles=800, channel=POOR)
    finally:
        channel_module.Channel.prediction_error = plain
    assert load_plain[-1] > 0.9 and load[-1] < load_plain[-1] / 2
    assert err < 1e-3


def test_qp_event_resends_what_was_lost_and_tracks_as_sending_every_step_does():
    _, every = _load_over("qp_aware", "lossy6", max_cycles=600)
    load, event = _load_over("qp_event", "lossy6", max_cycles=600)
    load_blind, blind = _load_over(("qp_event", {"retransmit": False}), "lossy6", max_cycles=600)
    assert np.mean(load) > np.mean(load_blind)
    assert event < blind / 10 and event < 2 * every, (every, event, blind)


def test_a_board_episode_takes_the_policy_s_options():
    from coop_marl.benchmark.rollout import Job, run_episode

    job = Job("qp_event", "ring4", 0, max_cycles=120)
    default, lenient = run_episode(job), run_episode(job, {"threshold": 1e-3})
    assert default.failed is None and lenient.failed is None
    assert lenient.metrics["messages"] < default.metrics["messages"]
    assert run_episode(job, {"treshold": 1e-3}).failed.startswith("PolicyError: unknown qp_event keyword 'treshold'")
