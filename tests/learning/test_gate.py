"""Learning when to talk: the residual's send entry, the learned gate on qp_event's threshold, the
vector env's and the fixed-agent form's send modes (docs/network.md)."""

from __future__ import annotations

import numpy as np
import pytest

import coop_marl
from coop_marl import policies
from coop_marl.errors import PolicyError
from coop_marl.learning.wrappers import AllArms, GateWrapper, ResidualWrapper


def _roll(env, act, steps):
    """(messages by step and arm, mean error by step) of ``steps`` steps of ``act(obs)``."""
    obs, _ = env.reset(seed=0)
    sent, err = [], []
    for _ in range(steps):
        obs, _, _, _, infos = env.step(act(obs))
        sent.append([infos[a]["messages_sent"] for a in env.possible_agents])
        err.append(np.mean([infos[a]["tracking_error"] for a in env.possible_agents]))
    return np.array(sent), np.array(err)


def test_a_gate_at_zero_is_qp_event_and_its_action_moves_each_arm_s_threshold_by_decades():
    plain = coop_marl.parallel_env("star6", channel={"loss": 0.2})
    qp_event = policies.make("qp_event", plain)
    sent, err = _roll(plain, qp_event, 150)
    gated = GateWrapper(coop_marl.parallel_env("star6", channel={"loss": 0.2}), reach=1.0)
    assert gated.action_space("arm_0").shape == (1,)
    lay = gated.obs_layout
    assert gated.observation_space("arm_0").shape[0] == lay["threshold_drift"].stop == lay["message_drift"].stop + 1
    sent0, err0 = _roll(gated, lambda obs: {a: np.zeros(1) for a in obs}, 150)
    obs, *_ = gated.step({a: np.zeros(1) for a in gated.agents})
    sys_, rule = gated.unwrapped.system, gated.unwrapped.protocol.send
    want = np.log10(1 + sys_.drift(rule.horizon) / rule.limit(sys_.steps, sys_.scenario.dt))
    np.testing.assert_allclose([obs[a][lay["threshold_drift"]][0] for a in gated.possible_agents], want, rtol=1e-5)
    assert want.max() > 0 and want.min() == 0  # some arm drifted, some sent this step
    assert (sent0 == sent).all() and np.array_equal(err0, err)  # the rule as written, bit for bit
    sooner, _ = _roll(gated, lambda obs: {a: np.ones(1) for a in obs}, 150)
    later, _ = _roll(gated, lambda obs: {a: -np.ones(1) for a in obs}, 150)
    assert later.sum() < sent.sum() < sooner.sum()
    gated.reset(seed=0)
    gated.step({a: np.full(1, 0.5 if a == "arm_1" else -2.0) for a in gated.agents})  # clipped to [-1, 1]
    np.testing.assert_allclose(gated.unwrapped.system.channel.gate, [10.0, 10 ** -0.5, 10.0, 10.0, 10.0, 10.0])


def test_a_gate_needs_an_event_triggered_base():
    with pytest.raises(ValueError, match="moves an event-triggered rule's threshold; its base sends by 'every step'"):
        GateWrapper(coop_marl.parallel_env("ring4"), base="qp_aware")
    with pytest.raises(ValueError, match=r"reach = 3.0 must be in \(0, 2\]"):
        GateWrapper(coop_marl.parallel_env("ring4"), reach=3.0)


def test_the_residual_s_send_entry_decides_who_sends_and_leaves_the_command_alone():
    wrapped = ResidualWrapper(coop_marl.parallel_env("ring4"), base="qp_aware", send=True)
    m = 7
    assert wrapped.action_space("arm_0").shape == (m + 1,)
    lay = wrapped.obs_layout
    talkers = ("arm_0", "arm_3")
    obs, _ = wrapped.reset(seed=0)
    commands = []
    for _ in range(8):
        base = wrapped.adapter.base_command
        obs, _, _, _, infos = wrapped.step({a: np.append(np.zeros(m), 1.0 if a in talkers else -1.0) for a in wrapped.agents})
        commands.append(base)
        assert {a for a, i in infos.items() if i["messages_sent"]} == set(talkers)
    assert obs["arm_1"][lay["since_sent"]].tolist() == [8.0] and obs["arm_0"][lay["since_sent"]].tolist() == [0.0]
    assert obs["arm_0"][lay["neighbor_age"]][:2].tolist() == [8.0, 0.0]  # arm_0 hears arm_1 (silent) and arm_3
    # every arm sending: the residual's send mode is qp_aware's run (a zero residual is its command)
    every = ResidualWrapper(coop_marl.parallel_env("ring4"), base="qp_aware", send=True)
    sent, err = _roll(every, lambda obs: {a: np.append(np.zeros(m), 1.0) for a in obs}, 60)
    plain = coop_marl.parallel_env("ring4")
    _, err_aware = _roll(plain, policies.make("qp_aware", plain), 60)
    assert sent.all()
    np.testing.assert_allclose(err, err_aware, rtol=1e-9, atol=1e-15)
    with pytest.raises(PolicyError, match="a residual with send=True decides sending itself: make the env with action_mode='velocity'"):
        ResidualWrapper(coop_marl.parallel_env("ring4", action_mode="send"), send=True)


def test_the_learned_gate_on_an_env_in_send_mode_is_a_policy_error_that_calls_it_the_gate():
    env = coop_marl.parallel_env("ring4", action_mode="send")
    with pytest.raises(PolicyError, match=r"env action_mode = 'send' .*but the learned send gate decides sending itself, by "
                                          r"its threshold: make the env with action_mode='velocity'") as got:
        policies.make("gate_mappo", env)
    assert "residual" not in str(got.value)


def test_the_fixed_agent_form_and_the_benchmarl_config_carry_the_send_mode():
    from coop_marl.learning.vector import make_copy
    from coop_marl.task.scenario import load_scenario

    env = AllArms(make_copy(load_scenario("faults8"), "raw", send=True))
    obs, _ = env.reset(seed=0)
    assert env.action_space("arm_0").shape == (8,) and len(obs) == 8
    _, _, _, _, infos = env.step({a: np.append(np.zeros(7), 1.0 if a == "arm_2" else -1.0) for a in env.agents})
    assert [a for a, i in infos.items() if i["active"] and i["messages_sent"]] == ["arm_2"]
    gate = AllArms(make_copy(load_scenario("ring4"), "gate", 1.0))
    assert gate.action_space("arm_0").shape == (1,)
    with pytest.raises(coop_marl.errors.CoopMarlError, match="mode 'gate' decides sending by its gate already"):
        make_copy(load_scenario("ring4"), "gate", 1.0, send=True)


pytest.importorskip("stable_baselines3")


@pytest.mark.parametrize("mode, kw, width", [("gate", {}, 1), ("residual", {"send": True, "base": "qp_aware"}, 8),
                                             ("scratch", {"send": True}, 8)])
def test_the_vector_env_s_send_modes(mode, kw, width):
    vec = coop_marl.vector_env("ring4", 2, mode, seed=0, **kw)
    try:
        assert vec.action_space.shape == (width,)
        vec.reset()
        a = np.zeros((8, width))
        if width > 1:
            a[:, -1] = [1, -1, -1, -1, -1, -1, -1, 1]  # copy 0's arm 0 and copy 1's arm 3 send
        _, _, _, infos = vec.step(a)
        if width > 1:
            assert [i["messages_sent"] for i in infos] == [1, 0, 0, 0, 0, 0, 0, 1]
        config = vec.policy_config()
        assert config["mode"] == mode and config.get("send", False) == (mode != "gate")
        assert config["base"] == {"gate": "qp_event", "residual": "qp_aware", "scratch": "zero"}[mode]
    finally:
        vec.close()
    with pytest.raises(coop_marl.errors.CoopMarlError, match="send = True is for modes 'residual' and 'scratch'"):
        coop_marl.vector_env("ring4", 1, "safety", send=True)


def test_a_learned_gate_trains_and_acts_through_its_gate_as_in_training(tmp_path):
    from coop_marl.learning import algorithms
    from coop_marl.learning import train as tr

    spec = tr.RunSpec.make("gate_mappo", ["ring4"], seed=0, total_steps=256, n_steps=32, batch_size=64, num_envs=2,
                           save_every=10_000, message_cost=0.01)
    assert spec.scenarios[0].reward.message_cost == 0.01 and spec.scenarios[0].reward.mode == "team"
    run = tr.train(spec, tmp_path, progress=False)
    model = algorithms.get("gate_mappo").load(run / "model.zip", None, "cpu")
    env = coop_marl.parallel_env("ring4", max_cycles=5)
    policy = policies.make("gate_mappo", env, path=str(run))
    assert policy.config["mode"] == "gate" and policy.config["base"] == "qp_event"
    obs, _ = env.reset(seed=0)
    policy.reset(seed=0)
    ext = policy.adapter.augment(obs)
    batch = np.stack([ext[a] for a in env.agents])
    a = model.predict(np.concatenate([batch, np.zeros((4, 2 * batch.shape[1]), np.float32)], axis=1), deterministic=True)[0]
    np.testing.assert_allclose(policy._predict(batch), a, atol=1e-6)
    acts = policy(obs)
    np.testing.assert_allclose(env.system.channel.gate, 10.0 ** -np.clip(a[:, 0], -1, 1), rtol=1e-6)
    base = policy.adapter.base_command
    assert all(np.array_equal(acts[x], base[x]) for x in env.agents)  # the gate leaves the command alone
