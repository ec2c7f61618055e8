"""A learned policy's training envelope: the conditions of the scenarios it was trained on, and
where an env lies outside them (:class:`~coop_marl.errors.TransferWarning` from
``policies.make``).

The envelope is recorded in every checkpoint trained by this version (``provenance.envelope``);
for an older one it is rebuilt from the scenarios its provenance names, when this install has
them with the same content (``scenario_digests``).
"""

from __future__ import annotations

from typing import Any

from ..task.scenario import Scenario
from .algorithms.base import training_scenario

__all__ = ["NOT_CONDITIONS", "envelope_of", "gaps", "recorded_envelope"]

#: the scenario tags that name no condition of their own: the suite's bookkeeping and tiers, and
#: a family draw's split tags (its family's name is a condition)
NOT_CONDITIONS = ("benchmark", "quick", "large", "challenge", "nominal", "family", "test", "train", "none")


def _degree(s: Scenario) -> int:
    from ..task.topology import build_graph

    t = s.topology
    return build_graph(t.kind, s.num_arms, edges=t.edges, rows=t.rows, p=t.p, seed=t.seed, hub=t.hub).max_degree


def _conditions(s: Scenario) -> set[str]:
    out = {t for t in s.tags if t not in NOT_CONDITIONS}
    if s.obstacles:
        out.add("obstacles")
    if any(ev.kind in ("leave", "join") for ev in s.events):
        out.add("faults")
    from ..task.scenario import ChannelSpec

    if s.channel != ChannelSpec() or any(ev.kind in ("delay", "noise", "channel", "link_down") for ev in s.events):
        out.add("channel")
    return out


def envelope_of(scenarios: list[Scenario]) -> dict[str, Any]:
    """The envelope of a training set: largest graph degree, arm counts, physics, conditions."""
    return {"max_degree": max(_degree(s) for s in scenarios), "num_arms": [min(s.num_arms for s in scenarios), max(s.num_arms for s in scenarios)],
            "physics": sorted({s.physics for s in scenarios}), "conditions": sorted(set().union(*(_conditions(s) for s in scenarios)))}


def recorded_envelope(meta: dict) -> dict[str, Any] | None:
    """A checkpoint's envelope: the one it records, else the one of the scenarios it names if
    they are here with the content it was trained on; None when neither."""
    prov = meta.get("provenance", {})
    if isinstance(prov.get("envelope"), dict):
        return prov["envelope"]
    from ..task.scenario import load_scenario

    names, digests = prov.get("trained_on") or [], prov.get("scenario_digests") or []
    try:
        loaded = [load_scenario(n) for n in names]
    except Exception:  # a scenario this install does not have
        return None
    loaded = [training_scenario(s, prov.get("hyperparams") or {}) for s in loaded]  # the digests are of the run's reward
    if not loaded or [s.digest() for s in loaded] != list(digests):
        return None
    return envelope_of(loaded)


def gaps(envelope: dict[str, Any] | None, scenario: Scenario) -> list[str]:
    """Where ``scenario`` lies outside ``envelope``, in words (empty: inside it)."""
    if envelope is None:
        return ["its training envelope is unknown (its training scenarios are not in this install)"]
    out = []
    degree = _degree(scenario)
    if degree > envelope["max_degree"]:
        out.append(f"graph degree {degree} (trained up to {envelope['max_degree']})")
    lo, hi = envelope["num_arms"]
    if not lo <= scenario.num_arms <= hi:
        out.append(f"{scenario.num_arms} arms (trained on {lo}–{hi})")
    if scenario.physics not in envelope["physics"]:
        out.append(f"{scenario.physics} physics (trained on {', '.join(envelope['physics'])})")
    new = sorted(_conditions(scenario) - set(envelope["conditions"]))
    if new:
        out.append(f"conditions {new} it never trained on")
    return out
