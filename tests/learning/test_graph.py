"""The graph policy: permutation- and padding-invariant over neighbours, any degree and any number of arms."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import coop_marl
from coop_marl import policies
from coop_marl.errors import TransferWarning
from coop_marl.learning import checkpoint
from coop_marl.learning import train as tr

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from coop_marl.learning.graph import GraphActor, structure  # noqa: E402

DEGREE8 = dict(num_arms=9, topology="complete", neighbor_slots=8)


def _observations(env, steps: int = 3) -> np.ndarray:
    """Every arm's observation after a few QP steps (neighbours apart, messages heard)."""
    obs, _ = env.reset(seed=0)
    qp = policies.make("qp", env)
    for _ in range(steps):
        obs, *_ = env.step(qp(obs))
    return np.array([obs[a] for a in env.agents])


def _actor(layout, seed: int = 0) -> GraphActor:
    torch.manual_seed(seed)
    return GraphActor(layout, [16, 16], [32], 7)


def _permute_slots(batch: np.ndarray, layout, order: np.ndarray) -> np.ndarray:
    """The observations with neighbour slot k's blocks (and mask entry) moved to slot order[k]."""
    out, slots = batch.copy(), structure(layout).slots
    for name, s in layout.items():
        if name.startswith("neighbor_"):
            blocks = batch[:, s].reshape(len(batch), slots, -1)
            moved = np.empty_like(blocks)
            moved[:, order] = blocks
            out[:, s] = moved.reshape(len(batch), -1)
    return out


def _act(actor, batch):
    with torch.no_grad():
        return actor(torch.as_tensor(batch)).numpy()


def test_the_action_is_the_same_for_any_order_of_the_neighbour_slots():
    env = coop_marl.parallel_env("ring4", max_cycles=50, **DEGREE8)
    lay = env.unwrapped.obs_layout
    batch = _observations(env)
    assert np.all(batch[:, lay["neighbor_mask"]] == 1)  # degree 8: every slot used
    actor = _actor(lay)
    rng = np.random.default_rng(0)
    for _ in range(3):
        order = rng.permutation(8)
        moved = _permute_slots(batch, lay, order)
        assert not np.array_equal(moved, batch)
        np.testing.assert_allclose(_act(actor, moved), _act(actor, batch), rtol=1e-5, atol=1e-6)
    # and the neighbours matter: one neighbour's message moved changes the action
    other = batch.copy()
    other[:, lay["neighbor_delta"].start] += 0.05
    assert np.abs(_act(actor, other) - _act(actor, batch)).max() > 1e-4


def test_a_half_empty_observation_permuted_with_its_mask_acts_the_same():
    env = coop_marl.parallel_env("ring4", max_cycles=50, neighbor_slots=6)  # degree 2 in 6 slots: 4 empty
    lay = env.unwrapped.obs_layout
    batch = _observations(env)
    actor = _actor(lay)
    order = np.array([5, 3, 0, 1, 4, 2])
    moved = _permute_slots(batch, lay, order)
    assert not np.array_equal(moved[:, lay["neighbor_mask"]], batch[:, lay["neighbor_mask"]])
    np.testing.assert_allclose(_act(actor, moved), _act(actor, batch), rtol=1e-5, atol=1e-6)


def test_more_empty_slots_act_the_same_with_the_same_weights():
    acts = []
    state = None
    for slots in (2, 6, 11):
        env = coop_marl.parallel_env("ring4", max_cycles=50, neighbor_slots=slots)
        lay = env.unwrapped.obs_layout
        actor = _actor(lay)
        if state is None:
            state = actor.state_dict()
        assert set(actor.state_dict()) == set(state)  # no weight, and no saved buffer, depends on the slot count
        actor.load_state_dict(state)
        acts.append(_act(actor, _observations(env)))
    np.testing.assert_allclose(acts[1], acts[0], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(acts[2], acts[0], rtol=1e-5, atol=1e-6)


def test_a_slot_without_a_neighbour_is_ignored_whatever_it_holds():
    env = coop_marl.parallel_env("ring4", max_cycles=50, neighbor_slots=6)
    lay = env.unwrapped.obs_layout
    batch = _observations(env)
    empty = np.flatnonzero(batch[0, lay["neighbor_mask"]] == 0)
    assert len(empty)
    junk = batch.copy()
    for name in ("neighbor_delta", "neighbor_estimate", "neighbor_estimate_velocity"):
        start = lay[name].start
        for k in empty:
            junk[0, start + 3 * k : start + 3 * k + 3] = 7.0
    actor = _actor(lay)
    np.testing.assert_allclose(_act(actor, junk), _act(actor, batch), rtol=1e-6, atol=1e-7)


@pytest.fixture(scope="module")
def graph_run(tmp_path_factory):
    spec = tr.RunSpec.make("residual_ppo_graph", ["ring4"], total_steps=256, n_steps=64, batch_size=64, n_epochs=2, num_envs=1,
                           critic_warmup=0, learning_rate=0.01)
    return tr.train(spec, tmp_path_factory.mktemp("graph"), progress=False)


def _play(env, policy, steps: int) -> None:
    obs, _ = env.reset(seed=0)
    policy.reset(0)
    for _ in range(steps):
        acts = policy(obs)
        assert sorted(acts) == sorted(env.agents) and all(np.all(np.isfinite(a)) for a in acts.values())
        obs, *_ = env.step(acts)


def test_a_trained_graph_checkpoint_is_data_and_its_actor_is_the_trained_one(graph_run):
    ckpt = checkpoint.read(graph_run)
    arch = ckpt.meta["architecture"]
    assert arch["kind"] == "graph" and ckpt.meta["neighbor_slots"] == 6 and ckpt.meta["provenance"]["algorithm"] == "residual_ppo_graph"
    assert ckpt.tensors["encoder.0.weight"].shape == (64, 10)  # mask + 3 vectors of 3 per slot: no slot count in any shape
    model = tr.algorithms.get("residual_ppo_graph").load(graph_run / "model.zip", None, "cpu")
    vec = coop_marl.vector_env("ring4", 1, "residual", base="qp_observer", seed=3)
    batch = vec.reset()
    vec.close()
    with torch.no_grad():
        mean = model.policy.get_distribution(torch.as_tensor(batch)).distribution.mean.numpy()
    assert np.abs(mean).max() > 1e-6  # it has learned something: the comparison is not of zeros
    np.testing.assert_allclose(ckpt.actor()(batch), np.clip(mean, -1, 1), rtol=1e-5, atol=1e-6)


def test_a_graph_checkpoint_acts_on_degree_8_and_on_100_arms_where_the_mlp_refuses(graph_run, tmp_path):
    env = coop_marl.parallel_env("ring4", max_cycles=5)
    policy = policies.make("residual_ppo_graph", env, path=str(graph_run))
    assert policy.transfer == []
    _play(env, policy, 3)
    for env in (coop_marl.parallel_env("ring4", max_cycles=5, **DEGREE8), coop_marl.parallel_env("ring100", max_cycles=5)):
        with pytest.warns(TransferWarning):  # outside its training envelope: said, not refused
            policy = policies.make("residual_ppo_graph", env, path=str(graph_run))
        _play(env, policy, 3)
    # the MLP over the same 6 slots refuses the degree-8 env with its message
    from stable_baselines3 import PPO

    from coop_marl.learning.envs import make_vec_env

    model = PPO("MlpPolicy", make_vec_env("ring4", "residual", 1, base="qp_observer"), n_steps=16, batch_size=16, seed=0, device="cpu")
    tr.save_checkpoint(model, tmp_path, {"mode": "residual", "base": "qp_observer", "scale": 0.2, "scenario": "ring4", "robot": "iiwa",
                                         "neighbor_slots": 6})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TransferWarning)
        with pytest.raises(policies.PolicyError, match="observes 6 neighbour slots; this env .* has 8: make it with neighbor_slots=6"):
            policies.make("residual_ppo_observer", coop_marl.parallel_env("ring4", **DEGREE8), path=str(tmp_path))


def test_a_graph_checkpoint_refuses_other_fields_and_a_tampered_layout(graph_run, tmp_path):
    import json
    import shutil

    with pytest.raises(policies.PolicyError, match="trained on the iiwa"):
        policies.make("residual_ppo_graph", coop_marl.parallel_env("panda4"), path=str(graph_run))
    bad = tmp_path / "bad"
    shutil.copytree(graph_run, bad)
    meta = json.loads((bad / "policy.json").read_text())
    meta["layout"]["neighbor_mask"][1] += 1
    (bad / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(policies.PolicyError, match="field 'layout'"):
        checkpoint.read(bad)


def test_mappo_trains_the_graph_policy_with_a_central_critic_and_its_actor_reads_the_arm_alone(tmp_path):
    spec = tr.RunSpec.make("residual_mappo_graph", ["ring4"], total_steps=128, n_steps=32, batch_size=64, n_epochs=1, num_envs=1,
                           critic_warmup=0, learning_rate=0.01)
    run = tr.train(spec, tmp_path, progress=False)
    ckpt = checkpoint.read(run)
    model = tr.algorithms.get("residual_mappo_graph").load(run / "model.zip", None, "cpu")
    d = ckpt.observation_dim
    assert ckpt.meta["architecture"]["kind"] == "graph" and model.observation_space.shape == (3 * d,)
    vec = coop_marl.vector_env("ring4", 1, "residual", base="qp_observer", critic_state=True, seed=0)
    full = vec.reset()
    vec.close()
    noise = np.random.default_rng(0).normal(size=(len(full), 2 * d)).astype(np.float32)
    for team in (full[:, d:], noise):  # whatever the team columns hold, the actor's mean is the checkpoint's
        with torch.no_grad():
            mean = model.policy.get_distribution(torch.as_tensor(np.hstack([full[:, :d], team]))).distribution.mean.numpy()
        np.testing.assert_allclose(np.clip(mean, -1, 1), ckpt.actor()(full[:, :d]), rtol=1e-5, atol=1e-6)
    env = coop_marl.parallel_env("ring4", max_cycles=5, **DEGREE8)
    with pytest.warns(TransferWarning):
        policy = policies.make("residual_mappo_graph", env, path=str(run))
    _play(env, policy, 2)
