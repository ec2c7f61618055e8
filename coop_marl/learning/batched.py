"""The vector env's engine over one :class:`~coop_marl.engine.VectorSystem`: the copies of a
:func:`~coop_marl.learning.vector.vector_env` stepped as one system, without a PettingZoo env or
its dicts inside (``docs/learning.md``, "The vector engine").

:class:`BatchedCopies` is :class:`~coop_marl.learning.vector._Copies`' interface and its
transitions, bit for bit: the residual map and Π, the env's checks and clipping, the step, the
rewards, the terminations, the infos, the base QP's command for the next observation, an arm's
life as an SB3 episode, and the resets. It serves the modes ``"residual"`` (on ``qp`` or
``qp_observer``, in the joint space) and ``"scratch"``, with or without the send entry;
:func:`batched_unsupported` says why it cannot serve the others, which the per-copy engine steps.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

from ..comm.protocol import Protocol, Requested
from ..control import native
from ..control.batch import BatchProjection, BatchQP, batch_unavailable
from ..control.projection import FEASIBLE_TOL
from ..control.solver import DEFAULT_SOLVER
from ..control.terms import Variant, configured_terms
from ..engine import VectorSystem, engine_unsupported
from ..errors import ActionError
from ..sim import kernels
from ..system import TOL
from ..task.rewards import action_penalty
from ..task.scenario import Scenario
from ..views import observation
from ..views.episodes import EpisodeBook
from ..views.step import INFO_KEYS, StepRecord
from .lives import CopyLives

__all__ = ["BatchedCopies", "batched_unsupported"]

#: the residual bases the engine runs (the QP in its patent or observer form)
BASES = {"qp": False, "qp_observer": True}


def batched_unsupported(scenarios: list, mode: str, base: str | None, space: str) -> str:
    """Why the copies cannot be stepped by :class:`BatchedCopies` ('' when they can)."""
    if mode not in ("residual", "scratch"):
        return f"mode {mode!r}: the engine serves 'residual' and 'scratch'"
    if mode == "residual" and (base or "qp") not in BASES:
        return f"base {base!r}: the engine runs the QP bases {sorted(BASES)}"
    if space != "joint":
        return "a null-space residual: the engine adds the residual in the joint space"
    drawn = [s[0].draw(s[1]) if isinstance(s, tuple) else s for s in scenarios]
    why = engine_unsupported(drawn)
    if why:
        return why
    first = drawn[0]
    if mode == "residual":
        terms = configured_terms(first.gains, Variant(BASES[base or "qp"], first.reference.feedforward, False))
        reason = batch_unavailable(terms, DEFAULT_SOLVER, None, {})
        if reason:
            return reason
    return "" if native.NATIVE is not None else native.UNAVAILABLE  # (Π's compiled pass)


class BatchedCopies(CopyLives):
    """Copies stepped as one :class:`~coop_marl.engine.VectorSystem` in this process (the
    interface of :class:`~coop_marl.learning.vector._Copies`). Sub-env ``offsets[c] + i`` is arm i
    of copy c."""

    def __init__(self, scenarios: list, mode: str, scale: float, base: str | None, action_penalty: float = 0.0,
                 critic_state: bool = False, space: str = "joint", send: bool = False):
        # a copy is a Scenario, or (TrainSplit, copy index): drawn anew at every reset (coop_marl.learning.randomise)
        self.sources = [(s[0], s[1], s[0].draw(s[1]).num_arms, 0) if isinstance(s, tuple) else None for s in scenarios]
        drawn: list[Scenario] = [s[0].draw(s[1]) if isinstance(s, tuple) else s for s in scenarios]
        self.system = sys_ = VectorSystem(drawn)
        self.mode, self.send = mode, bool(send)
        self.scale = float(scale) if mode == "residual" else 1.0
        first = drawn[0]
        self.qp = None
        protocol = Protocol(send=Requested()) if send else Protocol()
        for c in sys_.copies:
            c.channel.protocol = protocol
        if mode == "residual":
            observer = BASES[base or "qp"]
            self.qp = BatchQP(first.gains, observer, first.reference.feedforward, False)
        self.projection = BatchProjection(first.gains, FEASIBLE_TOL)
        self.vmax = sys_.vmax
        m = self.m = sys_.robot.dof
        self.obs_dim = sys_.obs_dim
        # the spaces of ResidualAdapter: the env's observation, u_base / θ̇max, the send mode's columns
        lo, hi = observation.bounds(sys_.obs_layout, sys_.obs_dim)
        low, high = [lo, -np.ones(m, np.float32)], [hi, np.ones(m, np.float32)]
        if send:
            k = sys_.num_slots
            low.append(np.zeros(k + 2, np.float32))
            high.append(np.full(k + 2, np.inf, np.float32))
        self.start_lives(spaces.Box(np.concatenate(low), np.concatenate(high), dtype=np.float32), list(sys_.sizes), critic_state)
        self.act_space = spaces.Box(-1.0, 1.0, (m + self.send,), dtype=np.float32)
        self.action_penalty = float(action_penalty)
        self.book = EpisodeBook(self.sizes, [0] * len(self.sizes), [False] * len(self.sizes))  # the copies' agents (the env's)
        self.rngs = [seeding.np_random(None)[0] for _ in drawn]
        self._pending: list | None = None  # the base QP's info of every arm for the next step (its annotations)
        self._base_rows = np.zeros((self.total, m))
        self._qp_arms: list[int] = []  # the arms the base QP's infos of the next step are for
        self._copy_constants()

    def _copy_constants(self) -> None:
        """Per copy, what ends its arms' lives: the time limit, and whether a collision does."""
        scen = [own.scenario for own in self.system.copies]
        self.book.rules([s.max_cycles for s in scen], [s.terminate_on_collision for s in scen])

    @property
    def live(self) -> np.ndarray:
        """(N,) bool: the arms in their copy's agents (the env's agents)."""
        return self.book.live

    #: added to a redrawn copy's reset seed (the vector env's seed)
    _seed_offset = 0

    @property
    def envs(self) -> list:
        """Every copy's system (:class:`~coop_marl.system.ArmSystem`), as ``_Copies.envs`` lists its envs."""
        self.system.sync_copies()
        return self.system.copies

    # --- episodes --------------------------------------------------------------------------------
    def reset(self, seeds: list[int | None]) -> np.ndarray:
        if seeds and seeds[0] is not None:
            self._seed_offset = int(seeds[0])
        for c, seed in enumerate(seeds):
            if seed is not None:
                self.rngs[c] = seeding.np_random(int(seed))[0]
        every = list(range(len(self.sizes)))
        self.system.reset_copies(every, self.rngs)
        self._started(every)
        rows = self._rows(self.system.observations())
        return self._with_team(rows)

    def _started(self, which) -> None:
        """Copies ``which`` start an episode: their agents the arms active from the start, the lives reset."""
        for c in which:
            lo, hi = self.offsets[c], self.offsets[c + 1]
            active = self.system.copies[c].schedule.active
            self.book.start(c, active)
            self.alive[lo:hi] = active
            self._return[lo:hi] = 0.0
            self._length[lo:hi] = 0

    def _rows(self, obs: np.ndarray) -> np.ndarray:
        """[obs | u_base / θ̇max (| the send mode's columns)] of every live arm after the base QP of
        this snapshot (zeros for the others), the QP's infos kept for the next step."""
        sys_, m = self.system, self.m
        arms = np.flatnonzero(self.live)
        out = np.zeros((self.total, self.actor_dim), dtype=np.float32)
        if self.qp is not None:
            u, status, slack, seconds = self.qp(sys_, arms)
            share = seconds / max(len(arms), 1)
            self._pending = (status.tolist(), slack.tolist(), share)
            self._qp_arms = arms.tolist()
        else:
            u = np.zeros((self.total, m))
            self._pending = None
        self._base_rows = u
        width = self.obs_dim
        out[:, :width] = obs[:, :width]
        out[:, width : width + m] = u / self.vmax
        if self.send:
            out[:, width + m :] = sys_.talk_rows()
        out[~self.live] = 0.0
        return out

    def step(self, actions: np.ndarray):
        sys_, total = self.system, self.total
        actions = np.asarray(actions).reshape(total, -1)
        arms = np.flatnonzero(self.live)
        applied, joint_violation, vel_violation, fired, correction, pstatus = self._command(actions, arms)
        collision = sys_.snapshot.min_distance <= 0.0
        got = sys_.rewards(applied, joint_violation, vel_violation, self.live)
        if self.action_penalty:
            got = got - action_penalty(self.action_penalty, actions)
        obs = sys_.observations()
        infos = self._infos(arms, joint_violation, vel_violation, collision, correction, pstatus)
        # the copies' agents after the step: who left, joined, ended; the episodes that are over
        out = self.book.step(sys_.steps, fired, collision)
        reported = out.reported
        ended = np.zeros(total, dtype=bool) if out.terminated is None else out.terminated & reported
        out_of_time = np.repeat(out.out_of_time, self.sizes) if out.out_of_time.any() else np.zeros(total, dtype=bool)
        # every reported arm's reward, return and info
        rewards = np.zeros(total, dtype=np.float32)
        if reported.all():  # the common step: every sub-env's arm in its copy
            rewards[:] = got
            self._return += got
            self._length += 1
            out_infos = infos
        else:
            rows_rep = np.flatnonzero(reported)
            rewards[rows_rep] = got[rows_rep]
            self._return[rows_rep] += got[rows_rep]
            self._length[rows_rep] += 1
            out_infos = [{} for _ in range(total)]
            for k in rows_rep.tolist():
                out_infos[k] = infos[k]
        # observations: the base QP for the copies that go on, zeros in its columns for the others
        obs_out = self._rows(obs)
        if out.over or ended.any():  # the arms whose episode ends keep their observation, u_base zeros (the QP ran without them)
            done_rows = np.flatnonzero(reported & ~self.live)
            obs_out[done_rows, : self.obs_dim] = obs[done_rows, : self.obs_dim]
            if self.send:
                talk = sys_.talk_rows()
                goes_on = np.repeat([c not in out.over for c in range(len(self.sizes))], self.sizes)
                keep = np.flatnonzero(ended & goes_on)  # a copy that goes on writes its talk columns for them
                obs_out[keep, self.obs_dim + self.m :] = talk[keep]
        dones = self._lives_after(out, ended, out_of_time, obs_out, out_infos)
        return self._with_team(obs_out), rewards, dones, out_infos

    def _command(self, actions: np.ndarray, arms: np.ndarray) -> tuple:
        """The live arms' actions through the send decision, the residual map and Π
        (ResidualAdapter.annotated_commands), then the env's checks (clip, report), and the
        system's step: (commands as applied, joint and velocity violations, fired events, Π's
        corrections and statuses)."""
        sys_, m, total = self.system, self.m, self.total
        a = np.asarray(actions, dtype=float)
        if self.send:
            bad = arms[~np.isfinite(a[arms, m])]
            if len(bad):
                raise ActionError(self._naming(int(bad[0]), f"the send decision {a[bad[0], m]!r} is not finite"))
            for c, own in enumerate(sys_.copies):
                lo, hi = self.offsets[c], self.offsets[c + 1]
                own.channel.requested = (a[lo:hi, m] > 0) & self.live[lo:hi]
            a = a[:, :m]
        done = self.projection.residual(sys_, arms, np.ascontiguousarray(a[arms]), self._base_rows[arms], self.scale, self.vmax)
        if done is None:
            bad = arms[~np.isfinite(a[arms]).all(axis=1)]
            raise ActionError(self._naming(int(bad[0]), f"the action {a[bad[0]].tolist()} is not finite; the world was not changed"))
        projected, _, correction, pstatus = done
        u, vel_violation = np.zeros((total, m)), np.zeros(total, dtype=bool)
        kernels.clip_commands(projected, arms, self.vmax, TOL, u, vel_violation)
        applied, joint_violation, fired = sys_.advance(u, self.rngs)
        return applied, joint_violation, vel_violation, fired, correction, pstatus

    def _lives_after(self, out, ended: np.ndarray, out_of_time: np.ndarray, obs_out: np.ndarray, infos: list[dict]) -> np.ndarray:
        """SB3's dones of the step (:class:`~coop_marl.views.episodes.StepOutcome` ``out``): the lives
        that end (their terminal observations and Monitor records into ``infos``), the dead
        stretches that end, and the copies whose episode is over reset (their first observations
        into ``obs_out``)."""
        sys_ = self.system
        dones = np.zeros(self.total, dtype=bool)
        for k in out.joined:  # it joined: its dead stretch ends here
            if not self.alive[k]:
                dones[k] = True
                infos[k]["terminal_observation"] = self._dead
                self.alive[k] = True
        team: dict[int, np.ndarray] = {}
        copy_of = sys_.copy_of
        for k in np.flatnonzero(out.reported & (ended | out_of_time)).tolist():  # (a copy's out of time: all its reported arms)
            c = int(copy_of[k])
            dones[k] = True
            last = obs_out[k].copy()
            if self.critic_state and c not in team:
                team[c] = self.team(c, obs_out)
            infos[k]["terminal_observation"] = last if not self.critic_state else np.concatenate([last, team[c]])
            infos[k]["TimeLimit.truncated"] = bool(out_of_time[k] and not ended[k])
            self._end_life(k, infos[k])
            self.alive[k] = False
            obs_out[k] = 0.0
        if not out.over:
            return dones
        for c in out.over:
            lo, hi = self.offsets[c], self.offsets[c + 1]
            for k in lo + np.flatnonzero(~dones[lo:hi]):
                dones[k] = True
                infos[k]["terminal_observation"] = self._dead
        for c in out.over:
            if self.sources[c] is not None:
                self._redraw(c)
        sys_.reset_copies(out.over, self.rngs)
        self._started(out.over)
        again = self._rows(sys_.observations())  # the QP over every live arm: the others' rows as before
        for c in out.over:
            lo, hi = self.offsets[c], self.offsets[c + 1]
            obs_out[lo:hi] = again[lo:hi]
        return dones

    def _infos(self, arms, joint_violation, vel_violation, collision, correction, pstatus) -> list[dict]:
        """Every arm's info of the step: the env's keys, the base QP's of the step before, the
        projection's (one dict per arm, made in one pass)."""
        snap, sys_ = self.system.snapshot, self.system
        columns = StepRecord.of(snap, sys_.scenario.gains.d_safe, joint_violation, vel_violation, collision).columns()
        total = self.total
        qp = self._pending is not None and len(self._qp_arms) == total and len(arms) == total
        if qp:  # the common step: every arm commanded by the QP before and projected now
            codes, slacks, share = self._pending
            return [  # (a dict display: several times faster than dict(zip(keys, row)) on 15 keys)
                {"tracking_error": e, "manipulability": mu, "min_obstacle_distance": d, "joint_limit_violation": j,
                 "velocity_limit_violation": v, "collision": c, "cost": x, "messages_sent": sn, "link_messages": lk,
                 "bytes_sent": b, "messages_collided": lc, "qp_status": qs, "qp_slack": sl, "qp_solve_time": share,
                 "projection_correction": pc, "projection_status": ps}
                for e, mu, d, j, v, c, x, sn, lk, b, lc, qs, sl, pc, ps in zip(*columns, codes, slacks, correction.tolist(),
                                                                              pstatus.tolist())
            ]
        infos = [dict(zip(INFO_KEYS, row)) for row in zip(*columns)]
        if self._pending is not None:
            codes, slacks, share = self._pending
            for k in self._qp_arms:
                infos[k].update(qp_status=codes[k], qp_slack=slacks[k], qp_solve_time=share)
        for k, c, s in zip(arms.tolist(), correction.tolist(), pstatus.tolist()):
            infos[k]["projection_correction"] = c
            infos[k]["projection_status"] = s
        return infos

    def _naming(self, k: int, what: str) -> str:
        c = int(self.system.copy_of[k])
        return f"vector_env.step: sub-env {k} (arm_{k - self.offsets[c]} of copy {c}): {what}"

    def _redraw(self, c: int) -> None:
        split, copy, arms, episode = self.sources[c]
        episode += 1
        self.sources[c] = (split, copy, arms, episode)
        self.system.replace(c, split.draw(copy, episode, arms))
        self._copy_constants()
        self.rngs[c] = seeding.np_random(split.seed(copy, episode) + self._seed_offset)[0]

    def scenarios_now(self) -> list[Scenario]:
        return [own.scenario for own in self.system.copies]

    def call(self, method: str, *args, **kwargs) -> list:
        return [getattr(own, method)(*args, **kwargs) for own in self.envs]

    def close(self) -> None:
        self.system.close()
