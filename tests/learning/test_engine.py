"""The vector engine: a vector env's copies stepped as one VectorSystem give the per-copy envs'
transitions bit for bit (observations, rewards, dones, infos, terminal observations, resets)."""

from __future__ import annotations

import numpy as np
import pytest

import coop_marl
from coop_marl.engine import VectorSystem
from coop_marl.errors import CoopMarlError
from coop_marl.learning.batched import BatchedCopies
from coop_marl.learning.vector import _Copies
from coop_marl.task.scenario import load_scenario

pytest.importorskip("stable_baselines3")

#: every kind of event early in the episode: links, noise, delay, leave, join, the informed set
EVENTS = [{"kind": "link_down", "step": 3, "edge": [2, 3]}, {"kind": "noise", "step": 5, "sigma": 0.0002},
          {"kind": "leave", "step": 6, "arm": 5}, {"kind": "noise", "step": 8, "sigma": 0.0},
          {"kind": "delay", "step": 9, "delay": 2}, {"kind": "join", "step": 12, "arm": 7},
          {"kind": "delay", "step": 14, "delay": 0}, {"kind": "informed", "step": 16, "informed": [4]},
          {"kind": "link_up", "step": 18, "edge": [2, 3]}]


def _roll(engine: str, scenario, copies: int, steps: int, seed: int = 3, **kw):
    vec = coop_marl.vector_env(scenario, copies, kw.pop("mode", "residual"), seed=seed, engine=engine, **kw)
    assert isinstance(vec._local, BatchedCopies if engine == "system" else _Copies)
    out = [(vec.reset(), None, None, None)]
    rng = np.random.default_rng(0)
    for _ in range(steps):
        a = rng.uniform(-0.5, 0.5, (vec.num_envs, *vec.action_space.shape)).astype(np.float32)
        out.append(vec.step(a))
    # each copy's channel load since its reset (the ideal channel's steps are written down when read)
    systems = vec._local.envs if engine == "system" else [e.system for e in vec._local.envs]
    out.append(([s.channel.link_messages.copy() for s in systems], None, None, None))
    vec.close()
    return out


def _timeless(info: dict) -> dict:
    """An info but for wall times (the QP's solve time, the Monitor record's "t")."""
    return {k: ({**v, "t": None} if k == "episode" else v) for k, v in info.items() if k != "qp_solve_time"}


def _same(a, b) -> None:
    (load_a, *_), (load_b, *_) = a.pop(), b.pop()
    for c, (p, q) in enumerate(zip(load_a, load_b)):
        assert np.array_equal(p, q), f"copy {c}: the messages each link carried differ: {p.tolist()} against {q.tolist()}"
    for t, (x, y) in enumerate(zip(a, b)):
        for name, u, v in zip(("observations", "rewards", "dones"), x[:3], y[:3]):
            if u is not None:
                assert np.array_equal(u, v), f"step {t}: the {name} differ at {np.argwhere(u != v)[:3].tolist()}"
        if x[3] is None:
            continue
        for k, (p, q) in enumerate(zip(x[3], y[3])):
            p, q = _timeless(p), _timeless(q)
            assert p.keys() == q.keys(), f"step {t}, sub-env {k}: info keys {sorted(p.keys() ^ q.keys())}"
            for key in p:
                assert np.array_equal(np.asarray(p[key]), np.asarray(q[key])), f"step {t}, sub-env {k}: info {key!r}"


@pytest.mark.parametrize("scenario, kw, steps", [
    ("ring4", {"max_cycles": 15}, 40),  # resets: truncation, terminal observations, the copies' RNGs going on
    ("faults8", {"events": EVENTS, "max_cycles": 25}, 30),  # every event kind; arms that leave and join
    ("lossy6", {"send": True, "max_cycles": 20}, 25),  # a lossy, late channel, the arms deciding when to send
    ("obstacles6", {"base": "qp_observer", "critic_state": True, "action_penalty": 0.1}, 25),  # closest points
    ("mismatch4", {"max_cycles": 10, "mode": "scratch"}, 15),  # dynamic physics, sensor noise, from scratch
    (["ring4", "mismatch4"], {"max_cycles": 9}, 12),  # a mix: kinematic and dynamic copies in one system
    ([load_scenario("ring4", max_cycles=5), load_scenario("obstacles6", max_cycles=8, num_arms=4, topology="ring")], {}, 20),
    # copies that reset at different steps while the others go on
    ("channel:train@iiwa", {"base": "qp_observer", "max_cycles": 8}, 18),  # a train split: a new draw at every reset
    ([load_scenario("star6", channel={"capacity": 2}, max_cycles=12), load_scenario("star6", max_cycles=9)], {}, 20),
    # a shared medium whose hub hears at most 2 of its 5 leaves (beside an ideal copy), and one set by an event
    ("star6", {"base": "qp_observer", "max_cycles": 14, "events": [{"kind": "channel", "step": 4, "channel": {"capacity": 1}},
                                                                   {"kind": "channel", "step": 9, "channel": {}}]}, 16),
])
def test_the_system_engine_gives_the_per_copy_transitions_bit_for_bit(scenario, kw, steps):
    _same(_roll("copies", scenario, 3, steps, **dict(kw)), _roll("system", scenario, 3, steps, **dict(kw)))


def test_a_copy_on_a_crowded_medium_leaves_the_ideal_fast_path():
    sys_ = VectorSystem([load_scenario("star6", channel={"capacity": 2}), load_scenario("star6", channel={"capacity": 5}),
                         load_scenario("star6")])
    rngs = [np.random.default_rng(k) for k in range(3)]
    sys_.reset_copies([0, 1, 2], rngs)
    assert sys_.messages.ideal_now == [False, True, True]  # capacity 5 >= the hub's 5 links: nothing can collide
    sys_.advance(np.zeros((18, sys_.robot.dof)), rngs)
    assert sys_.snapshot.collided.tolist() == [5] + [0] * 17  # the hub of copy 0, its leaves and the other copies
    sys_.close()


def test_a_copy_that_collides_ends_its_arms_lives_as_its_own_env_does():
    falling = {"shape": "sphere", "size": [0.15], "position": [0.579, 0.1, 2.0], "motion": "path",
               "points": [[0.579, 0.1, 2.0], [0.579, 0.1, -0.5]], "speed": 4.0}  # faster than any arm can give way
    kw = {"terminate_on_collision": True, "max_cycles": 30, "obstacles": [falling]}
    a, b = _roll("copies", "crossing4", 2, 30, **kw), _roll("system", "crossing4", 2, 30, **kw)
    _same(a, b)
    assert any(d.any() and not d.all() for _, _, d, _ in a[1:])  # some arm's life ended early (the case is exercised)


def test_auto_takes_the_system_where_it_serves_and_the_copies_elsewhere():
    for kw, engine in (({"mode": "residual"}, BatchedCopies), ({"mode": "scratch", "send": True}, BatchedCopies),
                       ({"mode": "residual", "base": "qp_aware"}, _Copies), ({"mode": "gate"}, _Copies),
                       ({"mode": "safety"}, _Copies), ({"mode": "residual", "space": "null"}, _Copies)):
        vec = coop_marl.vector_env("ring4", 2, **kw)
        assert isinstance(vec._local, engine), kw
        vec.close()
    with pytest.raises(CoopMarlError, match="engine = 'system' cannot step these copies: base 'qp_aware'"):
        coop_marl.vector_env("ring4", 2, "residual", base="qp_aware", engine="system")
    with pytest.raises(CoopMarlError, match="engine = 'fast'; expected one of"):
        coop_marl.vector_env("ring4", 2, engine="fast")


def test_copies_that_differ_in_gains_are_refused_by_name():
    with pytest.raises(CoopMarlError, match="'ring4' has another gains than"):
        VectorSystem([load_scenario("ring4", c0=2.0), load_scenario("ring4")])


def test_the_system_holds_each_copy_s_arms_in_its_own_block():
    sys_ = VectorSystem([load_scenario("ring4"), load_scenario("star6")])
    assert sys_.offsets.tolist() == [0, 4, 10] and sys_.copy_of.tolist() == [0] * 4 + [1] * 6
    rngs = [np.random.default_rng(1), np.random.default_rng(2)]
    sys_.reset_copies([0, 1], rngs)
    used = sys_.slots[sys_.slot_mask]
    owners = np.repeat(np.arange(10), sys_.slot_mask.sum(axis=1))
    assert np.array_equal(sys_.copy_of[used], sys_.copy_of[owners])  # every neighbour slot names an arm of its own copy
    u = np.zeros((10, sys_.robot.dof))
    sys_.advance(u, rngs)
    sys_.sync_copies()
    for c, own in enumerate(sys_.copies):  # each copy's view is what its own system senses from the same state
        view = own.snapshot
        alone = own.observe("hold", rngs[c])
        assert np.array_equal(alone.tracking_error, view.tracking_error) and np.array_equal(alone.reference, view.reference)
    sys_.close()


@pytest.mark.parametrize("engine", ["system", "copies"])
def test_a_redrawn_copy_moves_its_world_instead_of_building_one(engine):
    """A train split's copy takes its next draw in the world it had (kinematic: arms moved,
    obstacles made anew), in both engines; the new draw's bases are where the world has them."""
    vec = coop_marl.vector_env("channel:train@iiwa", 2, "residual", base="qp_observer", seed=1, max_cycles=4, engine=engine)
    systems = (lambda: vec._local.system.copies) if engine == "system" else (lambda: [e.unwrapped.system for e in vec._local.envs])
    vec.reset()
    worlds = [s.world for s in systems()]
    names = [s.scenario.name for s in systems()]
    zeros = np.zeros((vec.num_envs, *vec.action_space.shape), dtype=np.float32)
    for _ in range(5):  # past the first episode's end: every copy redrawn
        vec.step(zeros)
    after = systems()
    assert [s.scenario.name for s in after] != names  # new draws
    assert all(s.world is w and not w.closed for s, w in zip(after, worlds))  # in the worlds they had
    for s in after:
        assert np.array_equal(s.world.bases, s.bases)
    vec.close()
    assert all(w.closed for w in worlds)
