"""Scale-out on Ray: RLlib PPO training and restoring, the Ray leaderboard backend."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray", reason="the 'ray' extra is not installed (pip install 'coop-marl[ray]')")
pytest.importorskip("ray.rllib", reason="RLlib is not installed (pip install 'coop-marl[ray]')")

import coop_marl  # noqa: E402
from coop_marl import policies  # noqa: E402
from coop_marl.cli import main as cli  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def _rllib_ppo():
    spec = importlib.util.spec_from_file_location("rllib_ppo", ROOT / "baselines" / "rllib_ppo.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["rllib_ppo"] = module
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_rllib_trains_on_ray_and_the_checkpoint_restores(tmp_path):
    rp = _rllib_ppo()
    args = rp.Args(scenario="ring4", iterations=1, batch_size=400, minibatch_size=100, epochs=1, env_runners=1, out=str(tmp_path))
    run = rp.train(args)
    assert (run / "coop_marl.json").is_file()
    env = coop_marl.parallel_env("ring4", max_cycles=20)
    with pytest.raises(policies.PolicyError, match="is a pickle"):
        policies.make("rllib", env, path=str(run))  # RLlib modules unpickle: only when trusted
    policy = policies.make("rllib", env, path=str(run), trust=True)
    obs, _ = env.reset(seed=0)
    policy.reset(0)
    while env.agents:
        obs, _, _, _, infos = env.step(policy(obs))
        assert all(np.isfinite(o).all() for o in obs.values())
        assert not any(i["velocity_limit_violation"] or i["joint_limit_violation"] for i in infos.values())


@pytest.mark.slow
def test_ray_backend_reproduces_the_local_leaderboard(tmp_path):
    args = ["leaderboard", "--quick", "--scenarios", "ring4", "panda4", "--no-progress"]
    assert cli(args + ["--out", str(tmp_path / "local")]) == 0
    assert cli(args + ["--out", str(tmp_path / "ray"), "--backend", "ray"]) == 0

    def values(folder):
        recs = json.loads((tmp_path / folder / "results.json").read_text())["records"]
        return {(r["policy"], r["scenario"], r["seed"], r["metric"]): r["value"] for r in recs if r["metric"] != "controller_us"}

    assert values("ray") == values("local")
    table = lambda f: [line for line in (tmp_path / f / "leaderboard.md").read_text().splitlines() if "µs" not in line]
    from coop_marl.benchmark.metrics import METRICS

    timed = 4 + list(METRICS).index("controller_us")  # the controller's wall time, after rank, policy, trained on, score
    strip = lambda rows: [" | ".join(c for k, c in enumerate(r.split(" | ")) if k != timed) for r in rows]
    assert strip(table("ray")) == strip(table("local"))


@pytest.mark.slow
def test_an_episode_whose_ray_worker_dies_is_run_again(tmp_path):
    """A worker killed (SIGKILL) in the middle of an episode: Ray runs the task again, and the
    board's records are those of the local backend."""
    import os
    import signal
    import threading
    import time

    args = ["leaderboard", "--scenarios", "ring4", "--policies", "qp", "qp_observer", "--seeds", "0", "1", "2",
            "--max-cycles", "250", "--no-progress"]
    assert cli(args + ["--out", str(tmp_path / "local")]) == 0
    killed: list[int] = []

    def kill_one_worker():
        deadline = time.monotonic() + 120
        while not killed and time.monotonic() < deadline:
            for proc in Path("/proc").iterdir():
                try:
                    title = (proc / "cmdline").read_bytes().replace(b"\0", b" ")
                except OSError:
                    continue
                if proc.name.isdigit() and b"ray::run_episode" in title:
                    os.kill(int(proc.name), signal.SIGKILL)
                    killed.append(int(proc.name))
                    return
            time.sleep(0.02)

    watcher = threading.Thread(target=kill_one_worker)
    watcher.start()
    code = cli(args + ["--out", str(tmp_path / "ray"), "--backend", "ray"])
    watcher.join()
    assert killed, "no Ray worker was seen running an episode"
    assert code == 0

    def values(folder):
        recs = json.loads((tmp_path / folder / "results.json").read_text())["records"]
        return {(r["policy"], r["scenario"], r["seed"], r["metric"]): r["value"] for r in recs if r["metric"] != "controller_us"}

    assert values("ray") == values("local")


@pytest.mark.slow
def test_a_campaign_on_ray_trains_each_run_as_a_task_and_learns_what_it_learns_here(tmp_path):
    from safetensors.numpy import load_file

    args = ["train", "--scenarios", "ring4", "--algorithms", "residual_ppo", "--seeds", "0", "1", "--steps", "128",
            "--set", "n_steps=32", "batch_size=64", "n_epochs=1", "num_envs=1", "workers=0", "save_every=128", "critic_warmup=0",
            "--learn-threads", "1", "--no-progress"]
    assert cli([*args, "--out", str(tmp_path / "local")]) == 0
    assert cli([*args, "--out", str(tmp_path / "ray"), "--backend", "ray"]) == 0
    names = sorted(p.name for p in (tmp_path / "local").iterdir() if p.is_dir())
    assert names == ["residual_ppo_ring4_s0", "residual_ppo_ring4_s1"]
    assert sorted(p.name for p in (tmp_path / "ray").iterdir() if p.is_dir()) == names
    for name in names:
        here, there = (load_file(str(tmp_path / f / name / "policy.safetensors")) for f in ("local", "ray"))
        assert all(np.array_equal(here[k], there[k]) for k in here), name  # the same run, wherever it ran
        assert (tmp_path / "ray" / name / "eval.csv").is_file()
    assert cli(["train", "--address", "auto", "--out", str(tmp_path / "x")]) == 2
