"""The term interface: registration, configuration from the gains, and how the controller stacks
terms of each kind."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import coop_marl
from coop_marl.control.controller import DistributedQP, stack
from coop_marl.control.terms import TERMS, Box, Equality, Objective, Term, Variant, configured_terms
from coop_marl.specs import GainSpec


class _Fixed(Term):
    """A term returning given matrices (not registered: no ``name`` in its own body)."""

    def __init__(self, kind, part):
        self.kind, self.part = kind, part

    def __call__(self, view):
        return self.part


@pytest.fixture(scope="module")
def view():
    env = coop_marl.parallel_env("ring4", max_cycles=2)
    env.reset(seed=1)
    yield env.local_view("arm_2")
    env.close()


def test_the_default_terms_are_the_patents_four_and_the_observer_swaps_the_equality():
    names = lambda v: [t.name for t in configured_terms(GainSpec(), v)]
    assert names(Variant()) == ["consensus", "joint_box", "manipulability", "obstacles"]
    assert names(Variant(observer=True)) == ["observer_consensus", "joint_box", "manipulability", "obstacles"]
    assert [t.name for t in configured_terms(GainSpec(), safety_only=True)] == ["joint_box", "obstacles"]
    assert set(TERMS) >= {"consensus", "observer_consensus", "joint_box", "manipulability", "obstacles"}


def test_stacking_adds_objectives_stacks_rows_and_intersects_boxes(view):
    m = len(view.q)
    rng = np.random.default_rng(0)
    P1, P2, q1, q2 = np.eye(m), 2 * np.eye(m), rng.normal(size=m), rng.normal(size=m)
    C1, C2, d1, d2 = rng.normal(size=(1, m)), rng.normal(size=(2, m)), rng.normal(size=1), rng.normal(size=2)
    lo1, hi1 = -np.ones(m), np.ones(m)
    lo2, hi2 = -0.5 * np.ones(m), 2 * np.ones(m)
    t = stack((_Fixed("objective", Objective(P1, q1)), _Fixed("objective", Objective(P2, q2)),
               _Fixed("equality", Equality(C1, d1)), _Fixed("equality", Equality(C2, d2)),
               _Fixed("box", Box(lo1, hi1)), _Fixed("box", Box(lo2, hi2))), view)
    np.testing.assert_array_equal(t.objective.P, P1 + P2)
    np.testing.assert_array_equal(t.objective.q, q1 + q2)
    np.testing.assert_array_equal(t.equality.C, np.vstack([C1, C2]))
    np.testing.assert_array_equal(t.equality.d, np.concatenate([d1, d2]))
    np.testing.assert_array_equal(t.box.lower, lo2)  # the tighter of each bound
    np.testing.assert_array_equal(t.box.upper, hi1)
    assert t.inequality.G.shape == (0, m)


def test_without_an_objective_or_a_box_the_qp_is_the_minimum_norm_inside_the_velocity_limits(view):
    t = stack((), view)
    np.testing.assert_array_equal(t.objective.P, np.eye(len(view.q)))
    np.testing.assert_array_equal(t.objective.q, 0.0)
    assert t.equality is None
    np.testing.assert_array_equal(t.box.upper, view.velocity_limits)
    np.testing.assert_array_equal(t.box.lower, -view.velocity_limits)
    x, report = DistributedQP(GainSpec(), terms=()).command(view)
    np.testing.assert_allclose(x, 0.0, atol=1e-12)
    assert report.status == "optimal"


def test_an_extra_equality_is_met_beside_the_consensus(view):
    m = len(view.q)
    pin = _Fixed("equality", Equality(np.eye(m)[:1], np.array([0.01])))  # θ̇_0 = 0.01 rad/s
    terms = configured_terms(view.gains) + (pin,)
    x, report = DistributedQP(view.gains, terms=terms).command(view)
    assert report.status == "optimal"
    assert x[0] == pytest.approx(0.01, abs=1e-9)
    stacked = stack(terms, view)
    np.testing.assert_allclose(stacked.equality.C @ x, stacked.equality.d, atol=1e-9)


def test_a_term_of_an_unknown_kind_is_refused_when_defined():
    with pytest.raises(TypeError, match="kind 'cost'"):
        type("Bad", (Term,), {"name": "bad", "kind": "cost"})
    assert "bad" not in TERMS


def test_a_term_is_switched_off_by_its_gains():
    class Posture(Term):
        name, kind = "posture_test", "objective"

        @classmethod
        def configure(cls, gains, variant):
            return cls() if getattr(gains, "w_posture", 0.0) > 0 else None

    try:
        @dataclasses.dataclass(frozen=True)
        class G(GainSpec):
            w_posture: float = 0.0

        assert "posture_test" not in [t.name for t in configured_terms(G())]
        assert "posture_test" in [t.name for t in configured_terms(G(w_posture=1.0))]
    finally:
        TERMS.pop("posture_test")


def test_the_one_of_each_kind_path_stacks_what_the_general_one_does(view):
    from coop_marl.control.projection import Projection

    qp = DistributedQP(view.gains)
    assert qp._one_each is not None
    fast, general = qp.stacked(view), stack(qp.terms, view)
    for a, b in ((fast.objective.P, general.objective.P), (fast.objective.q, general.objective.q), (fast.equality.C, general.equality.C),
                 (fast.equality.d, general.equality.d), (fast.inequality.G, general.inequality.G), (fast.inequality.h, general.inequality.h),
                 (fast.box.lower, general.box.lower), (fast.box.upper, general.box.upper)):
        np.testing.assert_array_equal(a, b)
    pi = Projection(view.gains)
    assert pi._pair is not None and [t.kind for t in pi._pair] == ["inequality", "box"]
    u = 3.0 * view.velocity_limits
    np.testing.assert_array_equal(pi(view, u).u, np.minimum(u, stack(pi.terms, view).box.upper))
