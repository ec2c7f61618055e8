"""What goes into and comes out of an env step per agent (``docs/environment.md``).

The checks of a step's actions: a dict agent → joint velocities, the same with a send decision
(``action_mode="send"``), or one array of the live agents' rows. Each returns the (N, m) commands,
clipped to the velocity limits, and which arms were clipped; bad input is an
:class:`~coop_marl.errors.ActionError` that names the agent and the value, before the world
changes."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import ActionError
from ..sim import kernels

__all__ = ["AgentRows", "check_dict", "check_rows", "check_send"]


class AgentRows:
    """The agents of an env by row: every possible agent's index, and the live ones of this step."""

    def __init__(self, possible: list[str]):
        self.possible = list(possible)
        self.index = {a: i for i, a in enumerate(self.possible)}
        self.every = np.arange(len(self.possible))
        self.set_live(self.possible)

    def set_live(self, agents: list[str]) -> None:
        self.live = agents
        self.live_set = set(agents)
        self.live_index = np.array([self.index[a] for a in agents], dtype=np.int64)
        self.live_index.flags.writeable = False
        self.mask = np.zeros(len(self.possible), dtype=bool)
        self.mask[self.live_index] = True


def check_dict(actions: Any, rows: AgentRows, vmax: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """A dict agent → joint velocities [rad/s], one for every live agent."""
    if not isinstance(actions, dict):
        raise ActionError(f"actions must be a dict agent → joint velocities; got {type(actions).__name__}")
    n, m = len(rows.possible), len(vmax)
    if actions.keys() != rows.live_set:  # the common case: exactly the live agents
        unknown = [a for a in actions if a not in rows.index]
        if unknown:
            raise ActionError(f"actions for unknown agents {unknown}; agents are {rows.possible}")
        missing = [a for a in rows.live if a not in actions]
        if missing:
            raise ActionError(f"no action for live agents {missing}; give every agent in env.agents an action (zeros to hold still)")
    u, over = np.zeros((n, m)), np.zeros(n, dtype=bool)
    try:  # fast path: one array for all live agents
        stacked = np.array([actions[a] for a in rows.live])
    except (TypeError, ValueError):
        stacked = None
    if (stacked is not None and stacked.dtype.kind in "iuf" and stacked.shape == (len(rows.live), m)
            and kernels.clip_commands(stacked.astype(float, copy=False), rows.live_index, vmax, tol, u, over)):
        return u, over
    for agent in rows.live:
        a = actions[agent]
        try:
            raw = np.asarray(a)
        except (TypeError, ValueError):
            raw = np.asarray(None)
        if raw.dtype.kind not in "iuf":
            raise ActionError(f"action of {agent} is not a real number array: {a!r} (dtype {raw.dtype}); "
                              f"expected {m} joint velocities [rad/s] as floats")
        arr = raw.astype(float)
        if arr.shape != (m,):
            raise ActionError(f"action of {agent} has shape {arr.shape}; expected ({m},) joint velocities [rad/s]")
        if not np.all(np.isfinite(arr)):
            raise ActionError(f"action of {agent} is not finite: {arr.tolist()}; the world was not changed")
        u[rows.index[agent]] = arr
    kernels.clip_commands(u.copy(), rows.every, vmax, tol, u, over)
    return u, over


def check_send(actions: Any, rows: AgentRows, vmax: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``action_mode="send"``: the last entry of each action is the send decision (> 0 sends); the
    rest are the joint velocities, checked as by :func:`check_dict`. Also returns the (N,) sends."""
    if not isinstance(actions, dict):
        raise ActionError(f"actions must be a dict agent → joint velocities and a send decision; got {type(actions).__name__}")
    m = len(vmax)
    velocities, requested = {}, np.zeros(len(rows.possible), dtype=bool)
    for agent, a in actions.items():
        arr = np.asarray(a) if not isinstance(a, (str, bytes)) else np.asarray(None)
        if arr.dtype.kind not in "iuf" or arr.shape != (m + 1,):
            raise ActionError(f"action of {agent} is {a!r}; with action_mode='send' an action is {m} joint velocities [rad/s] and "
                              f"a send decision, shape ({m + 1},) (the last entry > 0 sends this step's message)")
        if not np.isfinite(arr[m]):
            raise ActionError(f"action of {agent}: the send decision {arr[m]!r} is not finite")
        velocities[agent] = arr[:m]
        if agent in rows.index:
            requested[rows.index[agent]] = arr[m] > 0
    u, over = check_dict(velocities, rows, vmax, tol)
    return u, over, requested


def check_rows(actions: Any, rows: AgentRows, vmax: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """One array of the live agents' actions, in their order (:func:`check_dict` without the dict)."""
    n, m, k = len(rows.possible), len(vmax), len(rows.live)
    try:
        arr = np.asarray(actions, dtype=float)
    except (TypeError, ValueError):
        raise ActionError(f"actions must be real numbers, one row of {m} joint velocities [rad/s] per live agent; got "
                          f"{actions!r}") from None
    if arr.shape != (k, m):
        raise ActionError(f"actions have shape {arr.shape}; expected ({k}, {m}): one row of joint velocities [rad/s] "
                          "for each agent of env.agents, in that order")
    u, over = np.zeros((n, m)), np.zeros(n, dtype=bool)
    if not kernels.clip_commands(arr, rows.live_index, vmax, tol, u, over):
        r = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
        raise ActionError(f"action of {rows.live[r]} is not finite: {arr[r].tolist()}; the world was not changed")
    return u, over
