"""Scheduled events (``docs/scenarios.md``, beyond the patent): arms leave and join, links drop and return,
the informed set changes, messages get noisy or delayed, the links' channel changes.

:class:`EventSchedule` holds the communication state that events change. The env asks it
which arms are active, the current weight matrix A and informed set, and the message noise
and delay; the scenario loader calls :meth:`EventSchedule.check` so that a schedule that
would disconnect the remaining arms is refused before any episode runs.
"""

from __future__ import annotations

import dataclasses
from collections import defaultdict

import networkx as nx
import numpy as np

from ..errors import ScenarioError
from ..specs import EventSpec
from .topology import Topology, build_graph

__all__ = ["EventSchedule"]


class EventSchedule:
    """The event schedule of a scenario and the communication state it produces."""

    def __init__(self, scenario, topology: Topology | None = None):
        self.scenario = scenario
        t = scenario.topology
        self.topology = topology or build_graph(
            t.kind, scenario.num_arms, edges=t.edges, rows=t.rows, p=t.p, seed=t.seed, hub=t.hub
        )
        self.by_step: dict[int, list[tuple[int, EventSpec]]] = defaultdict(list)
        for k, ev in enumerate(scenario.events):
            self.by_step[ev.at_step(scenario.dt)].append((k, ev))
        first = {}
        for _, ev in sorted(((e.at_step(scenario.dt), e) for e in scenario.events if e.arm is not None), key=lambda p: p[0]):
            first.setdefault(ev.arm, ev.kind)
        self.absent_at_start = frozenset(a for a, kind in first.items() if kind == "join")
        self.reset()

    def reset(self) -> None:
        """Back to the state at step 0."""
        n = self.scenario.num_arms
        self.active = np.ones(n, dtype=bool)
        self.active[list(self.absent_at_start)] = False
        self.ever_left: set[int] = set()
        self.down: set[tuple[int, int]] = set()
        self.informed = tuple(self.scenario.informed)
        self.sigma = 0.0
        #: every link's channel in force (the scenario's, as ``delay`` and ``channel`` events change it)
        self.link = self.scenario.channel

    # --- state queries ------------------------------------------------------------------------
    def adjacency(self) -> np.ndarray:
        """Current weight matrix A (N×N): A_ii = 1, 1 between active, linked neighbours."""
        A = self.topology.adjacency.astype(float)
        for i, j in self.down:
            A[i, j] = A[j, i] = 0.0
        inactive = ~self.active
        A[inactive, :] = 0.0
        A[:, inactive] = 0.0
        np.fill_diagonal(A, 1.0)
        return A

    def neighbors(self) -> list[tuple[int, ...]]:
        """Every arm's current neighbours, sorted: its graph neighbours that are active and linked
        (none for an inactive arm); :meth:`adjacency` as lists, without an N×N table."""
        active, down, graph = self.active, self.down, self.topology.graph
        out = []
        for i in range(self.scenario.num_arms):
            if not active[i]:
                out.append(())
                continue
            out.append(tuple(sorted(j for j in graph.adj[i] if active[j] and (min(i, j), max(i, j)) not in down)))
        return out

    def rho(self) -> np.ndarray:
        rho = np.zeros(self.scenario.num_arms, dtype=int)
        rho[list(self.informed)] = 1
        return rho * self.active

    # --- changes --------------------------------------------------------------------------------
    def fire(self, step: int) -> list[EventSpec]:
        """Apply the events scheduled at ``step``; return them."""
        fired = [ev for _, ev in self.by_step.get(step, ())]
        for ev in fired:
            self._apply(ev)
        return fired

    def _apply(self, ev: EventSpec) -> None:
        if ev.kind == "leave":
            self.active[ev.arm] = False
            self.ever_left.add(ev.arm)
        elif ev.kind == "join":
            self.active[ev.arm] = True
        elif ev.kind == "link_down":
            self.down.add(tuple(sorted(ev.edge)))
        elif ev.kind == "link_up":
            self.down.discard(tuple(sorted(ev.edge)))
        elif ev.kind == "informed":
            self.informed = tuple(ev.informed)
        elif ev.kind == "noise":
            self.sigma = ev.sigma
        elif ev.kind == "delay":
            self.link = dataclasses.replace(self.link, delay=ev.delay)
        elif ev.kind == "channel":
            self.link = ev.channel

    @property
    def delay(self) -> int:
        """The channel's delay in force [steps]."""
        return self.link.delay

    def channels(self):
        """Every channel the schedule can put in force: the scenario's and each event's."""
        self.reset()
        try:
            out = [self.link]
            for step in sorted(self.by_step):
                for _, ev in self.by_step[step]:
                    self._apply(ev)
                    out.append(self.link)
            return out
        finally:
            self.reset()

    def communication_states(self, lists: bool = False):
        """Yield ``(when, A, rho)`` for the start and after every step that has events
        (``lists``: :meth:`neighbors` in place of A, no N×N table)."""
        graph = self.neighbors if lists else self.adjacency
        self.reset()
        try:
            yield "at the start", graph(), self.rho()
            for step in sorted(self.by_step):
                for _, ev in self.by_step[step]:
                    self._apply(ev)
                yield f"after step {step}", graph(), self.rho()
        finally:
            self.reset()

    def check(self) -> None:
        """Simulate the whole schedule; raise ScenarioError at the first event that breaks it."""
        self.reset()
        n = self.scenario.num_arms
        edges = set(self.topology.edges)
        self._check_state("at the start")
        for step in sorted(self.by_step):
            for k, ev in self.by_step[step]:
                where = f"events[{k}] ({ev.describe()}, step {step})"
                if ev.kind == "join":
                    if ev.arm in self.ever_left:
                        raise ScenarioError(
                            f"{where}: arm_{ev.arm} left earlier; a PettingZoo agent cannot come back "
                            "once done. Let another arm join, or start this one absent"
                        )
                    if self.active[ev.arm]:
                        raise ScenarioError(f"{where}: arm_{ev.arm} is already in the system")
                if ev.kind == "leave" and not self.active[ev.arm]:
                    raise ScenarioError(f"{where}: arm_{ev.arm} is not in the system")
                if ev.kind in ("link_down", "link_up"):
                    e = tuple(sorted(int(v) for v in ev.edge))
                    if e not in edges:
                        raise ScenarioError(
                            f"{where}: {list(e)} is not a link of the {self.topology.name!r} topology; "
                            f"its links are {sorted(edges)}"
                        )
                if ev.kind == "informed":
                    bad = [i for i in ev.informed if not 0 <= i < n]
                    if not ev.informed or bad:
                        raise ScenarioError(f"{where}: informed = {list(ev.informed)} must be arm indices in 0..{n - 1}")
                self._apply(ev)
            self._check_state(f"after step {step}")
        self.reset()

    def _check_state(self, when: str) -> None:
        active = [i for i in range(self.scenario.num_arms) if self.active[i]]
        if not active:
            raise ScenarioError(f"the event schedule leaves no arm in the system {when}")
        g = nx.Graph()
        g.add_nodes_from(active)
        g.add_edges_from((i, j) for i, nb in enumerate(self.neighbors()) for j in nb if i < j)
        if not nx.is_connected(g):
            comps = sorted((sorted(c) for c in nx.connected_components(g)), key=len)
            raise ScenarioError(
                f"the event schedule disconnects the remaining arms {when}: groups {comps}; "
                "the consensus needs a connected graph (keep a link, or drop fewer)"
            )
        if not any(self.active[i] for i in self.informed):
            raise ScenarioError(
                f"no arm in the system receives the reference {when} (informed {list(self.informed)}); "
                "add an 'informed' event"
            )
