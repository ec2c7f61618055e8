"""Training the learned baselines: what ``coop-marl train`` and the baseline scripts run.

    coop-marl train --scenarios ring4 star6 --algorithms residual_ppo ppo --seeds 0 1
    coop-marl train --scenarios ring4 star6 grid9 --mix           # one generalist over the three

Algorithms are the records of :mod:`coop_marl.learning.algorithms` (``residual_ppo`` learns a
correction on the patent's QP, ``residual_ppo_observer`` on the QP with the reference observer,
``ppo`` acts alone, …); all act through the same safety projection
(:mod:`coop_marl.learning.wrappers`). Hyper-parameters come
from ``hyperparams.toml`` beside this module (per algorithm, overridden per run label; see its
header). A run folder ``<out>/<algorithm>_<label>_s<seed>/`` (made portable: :attr:`RunSpec.name`) holds the data-only checkpoint
(``policy.json``, ``policy.safetensors``) that evaluation reads, SB3's ``model.zip`` and
``config.json`` for resuming, ``curve.csv`` (the learning curve) and ``curve.png``. A run is
saved every ``save_every`` agent-steps; started again, it resumes from its last save (this
unpickles its own ``model.zip``) and skips when it is complete.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from ..argtypes import portable_name
from ..errors import CoopMarlError, nearest
from ..task.scenario import Scenario, load_scenario
from . import algorithms, checkpoint
from .algorithms.base import CHOICES, INERT, ZERO_OK, training_scenario
from .randomise import training_draws

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["HYPERPARAMS", "RunSpec", "default_learn_threads", "actor_parameters", "evaluate_episode", "evaluate_run", "hold_actor",
           "hyperparameters", "plot_curves", "read_curve", "read_evals", "rollout_clock", "run_summary", "run_task", "training_scenario", "TrainTask",
           "run_folder", "run_label", "save_checkpoint", "train", "unchecked_distributions", "zero_last_layer"]

HYPERPARAMS = Path(__file__).with_name("hyperparams.toml")
#: what may change when a run resumes (the rest is the run's own)
RESUMABLE = ("total_steps", "save_every", "workers")
CURVE_FIELDS = ("agent_steps", "episodes", "return_mean", "seconds")
#: the bytes of a run folder's name: its files' paths stay inside the 260 characters Windows
#: allows by default for an ``--out`` of up to about 100 characters
RUN_NAME_BYTES = 128


def hyperparameters(algorithm: str, label: str, path: str | Path | None = None) -> tuple[int, dict[str, Any]]:
    """(file version, values) for ``algorithm`` on run ``label``: ``[algorithm]`` updated by
    ``[algorithm.<label>]``."""
    keys = algorithms.get(algorithm).all_keys
    path = Path(path) if path is not None else HYPERPARAMS
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise CoopMarlError(f"hyper-parameter file {str(path)!r}: {e}") from None
    table = data.get(algorithm)
    if not isinstance(table, dict):
        raise CoopMarlError(f"hyper-parameter file {str(path)!r} has no [{algorithm}] table")
    values = {k: v for k, v in table.items() if not isinstance(v, dict)}
    override = table.get(label, {})
    values.update(override if isinstance(override, dict) else {})
    return int(data.get("version", 0)), check_values(values, f"{path} [{algorithm}]", keys)


def check_values(values: dict[str, Any], where: str, keys: dict[str, type]) -> dict[str, Any]:
    """Every key of ``keys`` there and no other, of its type, positive where a count (or >= 0,
    :data:`~coop_marl.learning.algorithms.base.ZERO_OK`), one of its choices where a string; returns ``values``."""
    unknown = sorted(set(values) - set(keys))
    if unknown:
        said = ", ".join(f"{k!r}{nearest(k, keys)}" for k in unknown)
        raise CoopMarlError(f"{where}: unknown hyper-parameter{'s' if len(unknown) > 1 else ''} {said}; valid keys are "
                            f"{sorted(keys)}")
    missing = sorted(set(keys) - set(values))
    if missing:
        raise CoopMarlError(f"{where}: missing hyper-parameter(s) {missing}")
    for key, kind in keys.items():
        v = values[key]
        ok = isinstance(v, kind) and not isinstance(v, bool) if kind is not float else isinstance(v, (int, float)) and not isinstance(v, bool)
        if kind is list:
            ok = isinstance(v, list) and len(v) > 0 and all(isinstance(h, int) and h > 0 for h in v)
        zero_ok = key in ZERO_OK
        if not ok or (kind is int and v < (0 if zero_ok else 1)):
            raise CoopMarlError(f"{where}: {key} = {v!r}; expected {'a list of positive widths' if kind is list else kind.__name__}"
                                f"{(' >= 0' if zero_ok else ' >= 1') if kind is int else ''}"
                                f"{' (0 steps the copies in the training process)' if key == 'workers' else ''}")
        if kind is str and v not in CHOICES.get(key, (v,)):
            raise CoopMarlError(f"{where}: {key} = {v!r}; expected one of {list(CHOICES[key])}")
        if key == "action_penalty" and not v >= 0:
            raise CoopMarlError(f"{where}: action_penalty = {v!r}; expected a number >= 0 (0: no penalty)")
    if "workers" in keys and "num_envs" in keys and values["workers"] > values["num_envs"]:
        raise CoopMarlError(f"{where}: workers = {values['workers']} is more than num_envs = {values['num_envs']}; expected at "
                            f"most one worker process per copy (0..{values['num_envs']}): lower workers or raise num_envs")
    return values


def representative(s) -> Scenario:
    """A scenario of a run's training set: itself, or a train split's first draw (its robot and
    observation width are every draw's)."""
    return s if isinstance(s, Scenario) else s.draw(0)


def run_label(scenarios: list[Scenario]) -> str:
    """A run's label: the scenario's name, or a mix's names joined by ``+``."""
    return "+".join(s.name for s in scenarios)


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One training run: an algorithm on one scenario (or a mix), one seed, its hyper-parameters."""

    algorithm: str
    scenarios: tuple[Scenario, ...]
    seed: int
    params: dict
    version: int

    @property
    def label(self) -> str:
        return run_label(list(self.scenarios))

    @property
    def name(self) -> str:
        """The run folder's name, ``<algorithm>_<label>_s<seed>`` as Windows, macOS and Linux all
        hold it (:func:`~coop_marl.argtypes.portable_name` of ``<algorithm>_<label>``, at most
        :data:`RUN_NAME_BYTES` bytes): ``ppo_ring4_s0`` as it is;
        ``ppo_nominal-train@iiwa~<digest>_s0`` for the label ``nominal:train@iiwa``. The run's
        ``config.json`` keeps the exact label and scenarios."""
        seed = f"_s{self.seed}"
        return portable_name(f"{self.algorithm}_{self.label}", RUN_NAME_BYTES - len(seed)) + seed

    @property
    def legacy_name(self) -> str:
        """The folder name earlier versions gave the run: the raw ``<algorithm>_<label>_s<seed>``."""
        return f"{self.algorithm}_{self.label}_s{self.seed}"

    @classmethod
    def make(cls, algorithm: str, scenarios: list[str | Scenario], seed: int = 0, hyperparams: str | Path | None = None,
             **overrides: Any) -> RunSpec:
        """The run of ``algorithm`` on ``scenarios`` (one, or a mix) with the file's values and
        ``overrides`` (any hyper-parameter key)."""
        from .randomise import is_split, parse_split
        from .vector import check_mix

        loaded = tuple(parse_split(s) if is_split(s) else load_scenario(s) for s in scenarios)
        if not loaded:
            raise CoopMarlError("a training run needs at least one scenario")
        check_mix([representative(s) for s in loaded])  # before any run starts: one robot, one observation width
        version, params = hyperparameters(algorithm, run_label(list(loaded)), hyperparams)
        params = check_values({**params, **overrides}, f"hyper-parameter overrides of {algorithm}", algorithms.get(algorithm).all_keys)
        if algorithms.get(algorithm).mode == "scratch" and params["residual_space"] != "joint":
            raise CoopMarlError(f"{algorithm}: residual_space = {params['residual_space']!r}, but a policy from scratch acts in "
                                "the joint space (in the null space it could never move the tool); set residual_space = 'joint'")
        return cls(algorithm, tuple(training_scenario(s, params) for s in loaded), int(seed), params, version)


def run_folder(out: str | Path, spec: RunSpec) -> Path:
    """The folder of ``spec``'s run in ``out``: ``<out>/<spec.name>``, or the folder an earlier
    version wrote under the raw name (:attr:`RunSpec.legacy_name`) when only that one holds a run,
    so an old run is resumed (and its checkpoint found) where it is."""
    new = Path(out) / spec.name
    if spec.legacy_name == spec.name or new.exists():
        return new
    old = Path(out) / spec.legacy_name
    try:
        if (old / "config.json").is_file():
            return old
    except (OSError, ValueError):  # a name this system cannot hold (a ':' on Windows, too long)
        pass
    return new


def default_learn_threads() -> int:
    """Torch threads for learning: the cores this process may run on (``taskset`` and cpusets
    count), at most 4. Trainings side by side should share the cores out (``--learn-threads``):
    torch threads that wait on a busy core slow the epochs down many times over
    (``docs/learning.md`` has the measurement)."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(4, cores))


@contextlib.contextmanager
def unchecked_distributions():
    """Within it, torch's distributions skip their argument checks: SB3 builds a Normal at
    every forward pass, and the checks were a tenth of a collection step's forward pass here
    (the numbers are the same; the default is restored on exit)."""
    import torch

    before = torch.distributions.Distribution._validate_args
    torch.distributions.Distribution.set_default_validate_args(False)
    try:
        yield
    finally:
        torch.distributions.Distribution.set_default_validate_args(before)


def rollout_clock(learn_threads: int | None = None):
    """An SB3 callback adding up the wall time spent collecting rollouts (the rest of
    ``learn()`` is learning): ``clock.collecting`` [s]; ``clock.first_start``: the
    ``time.perf_counter()`` when the first rollout began (after ``learn()``'s one-time set-up,
    the first reset of every copy). Needs the ``rl`` extra.

    ``learn_threads``: torch threads while learning (PPO's epochs over the rollout), one while
    collecting (a forward pass over a few dozen observations is slower on two threads than on
    one, and the env's worker processes want the other cores then); None leaves torch alone.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    class RolloutClock(BaseCallback):
        def __init__(self):
            super().__init__()
            self.collecting, self._t, self.first_start = 0.0, 0.0, None

        def _on_rollout_start(self) -> None:
            if learn_threads is not None:
                import torch

                torch.set_num_threads(1)
            self._t = time.perf_counter()
            if self.first_start is None:
                self.first_start = self._t

        def _on_rollout_end(self) -> None:
            self.collecting += time.perf_counter() - self._t
            if learn_threads is not None:
                import torch

                torch.set_num_threads(learn_threads)

        def _on_step(self) -> bool:
            return True

    return RolloutClock()


def zero_last_layer(model) -> None:
    """Make the policy's mean action exactly zero: a residual run starts as the QP."""
    import torch

    with torch.no_grad():
        model.policy.action_net.weight.zero_()
        model.policy.action_net.bias.zero_()


def save_checkpoint(model, out: Path, config: dict, export=checkpoint.export_sb3) -> Path:
    """The run folder ``out``: the data-only checkpoint that evaluation reads (``policy.json``,
    ``policy.safetensors``, written by ``export``; :mod:`coop_marl.learning.checkpoint`), and for
    resuming training SB3's ``model.zip`` with ``config.json``. Returns ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    model.save(out / "model.zip")
    (out / "config.json").write_text(json.dumps(config, indent=1), encoding="utf-8")
    export(model, out, config)
    return out


def actor_parameters(policy) -> list:
    """The actor's parameters of an SB3 actor-critic policy (its own features extractor when not
    shared, its hidden layers, action head and log-std): what :func:`hold_actor` freezes."""
    own = [] if policy.share_features_extractor else [*policy.pi_features_extractor.parameters()]  # a graph policy's encoder
    return [*own, *policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters(), policy.log_std]


def hold_actor(policy, held: bool) -> None:
    """Freeze (``held``) or free the actor: a frozen one gets no gradient, so the optimiser's
    steps move only the critic (the critic warm-up of residual RL)."""
    for prm in actor_parameters(policy):
        prm.requires_grad_(not held)


#: the reset seed of the evaluation episodes in the learning curve (not a leaderboard seed)
EVAL_SEED = 1_000
EVAL_FIELDS = ("agent_steps", "scenario", "team_return", "final_error_mm", "mean_error_mm", "failed")


def evaluate_episode(algorithm: str, scenario: Scenario, run: Path, seed: int = EVAL_SEED) -> dict[str, Any]:
    """One deterministic episode of the checkpoint in ``run`` on ``scenario`` (reset ``seed``):
    its team return (the sum over steps of the live arms' mean reward), final error [mm] (the
    mean over the arms in the system at the end) and mean error [mm] (the live arms' mean,
    averaged over the steps), as the leaderboard measures them; ``failed`` the error's text."""
    import numpy as np

    from ..env import parallel_env
    from .learned import LearnedPolicy

    env = None
    try:
        env = parallel_env(scenario)
        spec = algorithms.get(algorithm)
        policy = LearnedPolicy(env, run, expect_mode=spec.mode, expect_base=spec.base)
        obs, infos = env.reset(seed=seed)
        policy.reset(seed)
        last, total, errors = dict(infos), 0.0, []
        while env.agents:
            obs, rewards, _, _, infos = env.step(policy(obs))
            total += float(np.mean(list(rewards.values())))
            errors.append(float(np.mean([i["tracking_error"] for i in infos.values()])))
            last.update(infos)
        active = [a for a, on in zip(env.possible_agents, env.schedule.active) if on]
        return {"team_return": total, "final_error_mm": 1e3 * float(np.mean([last[a]["tracking_error"] for a in active])),
                "mean_error_mm": 1e3 * float(np.mean(errors)), "failed": ""}
    except Exception as e:  # an evaluation never stops the training; the curve says what failed
        return {"team_return": float("nan"), "final_error_mm": float("nan"), "mean_error_mm": float("nan"),
                "failed": f"{type(e).__name__}: {e}"}
    finally:
        if env is not None:
            env.close()


def evaluate_run(run: Path, spec: RunSpec, agent_steps: int) -> list[dict]:
    """:func:`evaluate_episode` of the saved checkpoint in ``run`` on each training scenario,
    appended to ``run/eval.csv``: the learning curve's evaluation points. Returns the rows."""
    import warnings

    from ..errors import TransferWarning

    rows = []
    with warnings.catch_warnings():  # its own training scenarios: inside its envelope by construction
        warnings.simplefilter("ignore", TransferWarning)
        for sc in spec.scenarios:  # a train split: its first draw stands for it
            rows.append({"agent_steps": agent_steps, "scenario": sc.name, **evaluate_episode(spec.algorithm, representative(sc), run)})
    path = run / "eval.csv"
    new = not path.is_file()
    with path.open("a", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, EVAL_FIELDS)
        if new:
            w.writeheader()
        w.writerows(rows)
    return rows


def _callbacks(run: Path, spec: RunSpec, save, learn_threads: int | None = None):
    """SB3 callbacks: the rollout clock, the learning curve (``curve.csv``, appended), saving
    (and evaluating, through ``save``), the critic warm-up."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Warmup(BaseCallback):
        """The actor held for the first ``critic_warmup`` agent-steps; decided before each update."""

        def _on_training_start(self) -> None:
            self._on_rollout_end()

        def _on_rollout_end(self) -> None:
            hold_actor(self.model.policy, self.num_timesteps < spec.params["critic_warmup"])

        def _on_step(self) -> bool:
            return True

    class Curve(BaseCallback):
        def __init__(self):
            super().__init__()
            self.returns: list[float] = []
            self.t0 = time.perf_counter()
            self.next_save = 0

        def _on_training_start(self) -> None:
            self.next_save = self.num_timesteps + spec.params["save_every"]

        def _on_step(self) -> bool:
            self.returns.extend(i["episode"]["r"] for i in self.locals["infos"] if "episode" in i)
            return True

        def _on_rollout_end(self) -> None:
            path = run / "curve.csv"
            new = not path.is_file()
            with path.open("a", newline="", encoding="utf-8") as f:
                w = csv.writer(f)
                if new:
                    w.writerow(CURVE_FIELDS)
                mean = sum(self.returns) / len(self.returns) if self.returns else float("nan")
                w.writerow([self.num_timesteps, len(self.returns), f"{mean:.6g}", f"{time.perf_counter() - self.t0:.3f}"])
            self.returns = []
            if self.next_save <= self.num_timesteps < spec.params["total_steps"]:  # the last save follows learn()
                save(self.model)
                self.next_save = self.num_timesteps + spec.params["save_every"]

    return [rollout_clock(learn_threads), Curve(), Warmup()]


def train(spec: RunSpec, out: str | Path = "runs", *, resume: bool = True, progress: bool = True,
          learn_threads: int | None = None, device: str = "cpu", tensorboard: str | Path | None = None) -> Path:
    """Train ``spec`` into ``<out>/<spec.name>`` (:func:`run_folder`: an earlier version's folder
    of the run under its raw name is resumed where it is), resuming a saved run unless
    ``resume=False``; returns the run folder. Rollouts are collected with one torch thread and learned from with
    ``learn_threads`` (default: :func:`default_learn_threads`;
    see :func:`rollout_clock`). ``tensorboard``: a folder where SB3's own logger writes the run's
    TensorBoard event files, under ``<tensorboard>/<the run folder's name>`` (a resumed run adds to them)."""
    import torch
    from stable_baselines3.common.logger import Logger

    from ..sim.robots import get_robot
    from .vector import neighbor_slots, vector_env

    if learn_threads is not None and (isinstance(learn_threads, bool) or not isinstance(learn_threads, int) or learn_threads < 1):
        raise ValueError(f"learn_threads = {learn_threads!r}: expected a whole number >= 1 (torch threads while learning), or None")
    learn_threads = learn_threads or default_learn_threads()
    torch.set_num_threads(1)
    p = spec.params
    algorithm = algorithms.get(spec.algorithm)
    mode, base = algorithm.mode, algorithm.base
    run = run_folder(out, spec)
    digests = [s.digest() for s in spec.scenarios]
    previous = _previous(run, spec, digests) if resume else None
    if previous is not None and previous["agent_steps"] >= p["total_steps"]:
        return run  # complete
    if not resume and run.exists():
        for f in ("model.zip", "curve.csv", "config.json"):
            (run / f).unlink(missing_ok=True)
    vec = vector_env(list(spec.scenarios), p["num_envs"], mode, scale=p["scale"], base=base if mode in ("residual", "gate") else None,
                     workers=p["workers"], seed=spec.seed + (previous["agent_steps"] if previous else 0),
                     action_penalty=p["action_penalty"], critic_state=algorithm.critic_state,
                     space=p["residual_space"] if mode == "residual" else "joint")
    first = representative(spec.scenarios[0])
    robot, slots = get_robot(first.robot).name, neighbor_slots(first)
    if previous is not None:
        model = algorithm.load(run / "model.zip", vec, device)  # our own run: trusted
    else:
        model = algorithm.build(vec, p, spec.seed, device)
        if mode in ("residual", "gate"):
            zero_last_layer(model)  # the run starts as its QP (a gate: as the rule as written)
    run.mkdir(parents=True, exist_ok=True)
    before = previous or {"agent_steps": 0, "train_seconds": 0.0, "collection_seconds": 0.0}
    from .envelope import envelope_of

    training_envelope = envelope_of([d for s in spec.scenarios for d in training_draws(s, p["num_envs"])])
    t0, start_steps = time.perf_counter(), int(model.num_timesteps)

    def config(model) -> dict:
        return _run_record(spec, algorithm, vec, model, robot, slots, digests, training_envelope, before,
                           time.perf_counter() - t0, clock.collecting, int(model.num_timesteps) - start_steps)

    def save(model) -> None:
        save_checkpoint(model, run, config(model), algorithm.export)
        evaluate_run(run, spec, int(model.num_timesteps))

    callbacks = _callbacks(run, spec, save, learn_threads)
    clock = callbacks[0]
    # SB3 trains whole rollouts (n_steps of every copy's arms): the budget left, rounded up to them, is
    # what learn() runs and what its progress bar counts to (not the budget as given, which it overruns)
    remaining = whole_rollouts(p["total_steps"] - int(model.num_timesteps), int(model.n_steps * vec.num_envs))
    if tensorboard is not None:  # SB3's own logger, writing TensorBoard event files into DIR/<run>
        from stable_baselines3.common.logger import configure

        model.set_logger(configure(str(Path(tensorboard) / run.name), ["tensorboard"]))
    else:  # SB3's own logger (verbose=0) would make an empty folder in the temp dir at every learn()
        model.set_logger(Logger(folder=None, output_formats=[]))
    with unchecked_distributions():
        model.learn(total_timesteps=remaining, progress_bar=progress, callback=callbacks,
                    reset_num_timesteps=previous is None)
    hold_actor(model.policy, False)
    save(model)
    vec.close()
    plot_curves([run], run / "curve.png")
    return run


def _run_record(spec: RunSpec, algorithm, vec, model, robot: str, slots: int, digests: list[str], envelope: dict, before: dict,
                elapsed: float, collecting: float, steps: int) -> dict:
    """A run's ``config.json``: what it trained, on what and with which settings, and its clocks so
    far (``before``: a resumed run's; ``elapsed`` [s] of this session, ``collecting`` [s] of it
    spent collecting, ``steps`` agent-steps trained in it)."""
    from ..version import __version__

    p, mode = spec.params, algorithm.mode
    return {
        "package_version": __version__, "algorithm": spec.algorithm, "mode": mode, "base": algorithm.base,
        "scale": p["scale"] if mode in ("residual", "gate") else 1.0, "residual_space": p["residual_space"], "robot": robot,
        "neighbor_slots": slots, "scenario": spec.label, "trained_on": [s.name for s in spec.scenarios], "scenario_digests": digests,
        "envelope": envelope,
        "seed": spec.seed, "hyperparams_version": spec.version, "hyperparams": p,
        "spaces": {"observation": list(vec.observation_space.shape), "action": list(vec.action_space.shape)},
        "agent_steps": int(model.num_timesteps),
        # SB3 trains whole rollouts: n_steps of every copy's arms, so a budget rounds up to a multiple
        "rollout_agent_steps": int(model.n_steps * vec.num_envs),
        "train_seconds": before["train_seconds"] + elapsed,
        "collection_seconds": before["collection_seconds"] + collecting,
        "agent_steps_per_second": steps / max(elapsed, 1e-9),
        "collection_agent_steps_per_second": steps / max(collecting, 1e-9),
        "learning_share": 1.0 - collecting / max(elapsed, 1e-9),
    }


def whole_rollouts(steps: int, rollout: int) -> int:
    """``steps`` agent-steps rounded up to whole rollouts of ``rollout`` agent-steps: what SB3's
    ``learn(total_timesteps=steps)`` runs (it collects whole rollouts until it has ``steps``)."""
    return -(-steps // rollout) * rollout


@dataclasses.dataclass(frozen=True)
class TrainTask:
    """One run of a campaign as a task for another process (a Ray worker): :func:`run_task`."""

    spec: RunSpec
    out: str
    resume: bool = True
    learn_threads: int | None = None
    tensorboard: str | None = None


def run_task(task: TrainTask) -> str:
    """Train ``task`` where it runs (its copies in that process: a Ray task owns one core);
    returns the run folder."""
    spec = dataclasses.replace(task.spec, params={**task.spec.params, "workers": 0})
    return str(train(spec, task.out, resume=task.resume, progress=False, learn_threads=task.learn_threads or 1,
                     tensorboard=task.tensorboard))


def _previous(run: Path, spec: RunSpec, digests: list[str]) -> dict | None:
    """The saved state of an earlier run of ``spec`` in ``run``, or None to start afresh."""
    cfg = run / "config.json"
    if not (cfg.is_file() and (run / "model.zip").is_file()):
        return None
    saved = json.loads(cfg.read_text(encoding="utf-8"))
    if saved.get("scenario_digests") != digests or saved.get("algorithm") != spec.algorithm:
        raise CoopMarlError(
            f"run {str(run)!r} was trained on other scenario content or another algorithm (digests "
            f"{saved.get('scenario_digests')} against {digests} now); pass --restart to train it afresh, or --out "
            "another folder"
        )
    then = {**INERT, **saved["hyperparams"]}  # a run from before a key existed had its inert value
    changed = {k: (then.get(k), v) for k, v in spec.params.items() if k not in RESUMABLE and then.get(k) != v}
    if changed:
        raise CoopMarlError(
            f"run {str(run)!r} was trained with other hyper-parameters ({', '.join(f'{k}: {a!r} then, {b!r} now' for k, (a, b) in changed.items())}); "
            "a resumed run keeps its own: pass --restart to train afresh with the new ones, or --out another folder"
        )
    return saved


def read_curve(run: str | Path) -> dict[str, list[float]]:
    """A run's ``curve.csv`` as columns (:data:`CURVE_FIELDS`)."""
    path = Path(run) / "curve.csv"
    if not path.is_file():
        raise CoopMarlError(f"{str(path)!r} not found: not a run folder of coop-marl train")
    with path.open(encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    return {k: [float(r[k]) for r in rows] for k in CURVE_FIELDS}


def run_summary(run: str | Path) -> str:
    """What a finished run trained, in words: its agent-steps against its budget (rounded up to
    whole rollouts), its time and throughput, and the curve's points without a finished episode
    (``return_mean`` nan there: no training episode ended in that rollout)."""
    c = json.loads((Path(run) / "config.json").read_text(encoding="utf-8"))
    budget, steps, rollout = c["hyperparams"]["total_steps"], c["agent_steps"], c.get("rollout_agent_steps")
    line = f"{run}: {steps} agent-steps"
    if steps != budget:
        line += f" (budget {budget}, rounded up to whole rollouts of {rollout} agent-steps)" if rollout else f" (budget {budget})"
    line += f", {c['train_seconds']:.0f} s, {c['agent_steps_per_second']:.0f} agent-steps/s ({c['learning_share']:.0%} learning)"
    curve = read_curve(run)
    empty = sum(1 for n in curve["episodes"] if n == 0)
    if empty:
        line += (f"; {empty} of {len(curve['episodes'])} curve points have no finished training episode (return_mean nan"
                 f"{': no episode ended in training' if empty == len(curve['episodes']) else ''})")
    return line


def read_evals(run: str | Path) -> list[dict[str, Any]]:
    """A run's ``eval.csv`` (:data:`EVAL_FIELDS`), numbers as numbers; [] before its first save."""
    path = Path(run) / "eval.csv"
    if not path.is_file():
        return []
    with path.open(encoding="utf-8") as f:
        return [{"agent_steps": int(r["agent_steps"]), "scenario": r["scenario"], "team_return": float(r["team_return"]),
                 "final_error_mm": float(r["final_error_mm"]), "mean_error_mm": float(r["mean_error_mm"]), "failed": r["failed"]}
                for r in csv.DictReader(f)]


def plot_curves(runs: list[Path], out: str | Path) -> Path:
    """Learning curves, one column per run label, one line per run: the mean arm's training
    episode return against agent-steps (top; a point is a rollout in which episodes ended) and
    the evaluation points of ``eval.csv``, the geometric mean of the final error [mm] over the
    training scenarios (bottom, log scale); written to ``out`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    groups: dict[str, list[tuple[str, dict, list[dict]]]] = {}
    for run in runs:
        cfg = json.loads((Path(run) / "config.json").read_text(encoding="utf-8"))
        groups.setdefault(cfg["scenario"], []).append((f"{cfg['algorithm']} s{cfg['seed']}", read_curve(run), read_evals(run)))
    fig, axes = plt.subplots(2, len(groups), figsize=(5.5 * len(groups), 7), squeeze=False)
    for k, (label, lines) in enumerate(groups.items()):
        top, bottom = axes[0][k], axes[1][k]
        for name, curve, evals in lines:  # rollouts in which no episode ended have no point
            pts = [(x, y) for x, y in zip(curve["agent_steps"], curve["return_mean"]) if y == y]
            line, = top.plot([x for x, _ in pts], [y for _, y in pts], label=name)
            steps = sorted({e["agent_steps"] for e in evals})
            geo = [float(np.exp(np.mean([np.log(max(e["final_error_mm"], 1e-9)) for e in evals if e["agent_steps"] == x])))
                   for x in steps]
            bottom.semilogy(steps, geo, marker="o", markersize=3, color=line.get_color(), label=name)
        short = label if len(label) < 48 else f"{label.count('+') + 1} scenarios"
        top.set_title(f"trained on {short}")
        top.set_xlabel("agent-steps")
        top.set_ylabel("mean episode return per arm (training reward)")
        top.legend(fontsize=6)
        bottom.set_xlabel("agent-steps")
        bottom.set_ylabel("evaluation final error [mm], geometric mean")
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return Path(out)
