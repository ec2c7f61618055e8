"""Learned policies: the shared safety projection, the wrappers, SB3 training and loading."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

import coop_marl
from coop_marl import policies
from coop_marl.control.projection import Projection
from coop_marl.control.solver import QPProblem, solve
from coop_marl.control.terms import joint_box, obstacle_inequality
from coop_marl.learning.wrappers import ResidualWrapper, SafetyWrapper

pytest.importorskip("stable_baselines3")
ROOT = Path(__file__).resolve().parents[2]
OBSTACLES = dict(
    obstacles=[{"shape": "sphere", "size": [0.08], "position": [0.0, 0.0, 0.55], "motion": "circle", "radius": 0.5, "period": 5.0}],
)


def _baseline(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "baselines" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up while the file executes
    spec.loader.exec_module(module)
    return module


def test_projection_is_the_closest_feasible_command():
    env = coop_marl.parallel_env("ring4", **OBSTACLES)
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    proj = Projection(env.scenario.gains)
    g = env.scenario.gains
    checked = 0
    for _ in range(40):
        env.step({a: rng.uniform(-0.4, 0.4, 7) for a in env.agents})
        for agent in env.agents:
            view = env.local_view(agent)
            u_d = rng.uniform(-3, 3, 7)
            res = proj(view, u_d)
            box, rows = joint_box(view, g.kappa1, g.epsilon), obstacle_inequality(view, g.kappa2, g.d_safe, g.d_influence)
            assert np.all(res.u >= box.lower) and np.all(res.u <= box.upper)
            if len(rows):
                assert np.all(rows.G @ res.u <= rows.h + 1e-7)
                ref = solve(QPProblem(np.eye(7), -u_d, None, None, rows.G, rows.h, box.lower, box.upper), "quadprog")
                np.testing.assert_allclose(res.u, ref.x, atol=1e-6)
                checked += 1
            assert res.correction == pytest.approx(np.linalg.norm(res.u - u_d))
            inside = proj(view, res.u)
            assert not inside.moved and np.array_equal(inside.u, res.u)
    assert checked > 0  # the obstacle did come near


def test_a_command_on_the_edge_of_the_tolerance_band_is_feasible_and_one_beyond_it_is_not():
    from coop_marl.control.projection import feasible

    lower, upper, tol = np.array([-1.0, -2.0]), np.array([1.0, 2.0]), 1e-9
    G, h = np.array([[1.0, 1.0]]), np.array([2.5])
    for u in (lower - tol, upper + tol - np.array([0.0, 0.5]), np.array([0.5, 2.0 + tol])):
        assert feasible(u, lower, upper, np.zeros((0, 2)), np.zeros(0), tol), u  # the band is closed
    assert feasible(np.array([0.5, 2.0]), lower, upper, G, h + tol, tol)  # a row met with equality
    for u in (np.array([-1.0 - 3 * tol, 0.0]), np.array([0.0, 2.0 + 3 * tol])):
        assert not feasible(u, lower, upper, np.zeros((0, 2)), np.zeros(0), tol), u
    assert not feasible(np.array([0.9, 1.9]), lower, upper, G, h, tol)  # 2.8 > 2.5


def _joint_trajectory(env, policy, seed):
    """Joint angles of every arm after each step of one episode under ``policy``."""
    obs, _ = env.reset(seed=seed)
    policy.reset(seed)
    out = []
    while env.agents:
        obs, *_ = env.step(policy(obs))
        out.append(env.world.q.copy())
    return np.array(out)


@pytest.mark.parametrize("base", ["qp", "qp_observer"])
def test_zero_residual_reproduces_the_qp_exactly(base):
    raw = coop_marl.parallel_env("ring4", **OBSTACLES, max_cycles=120)
    ref = _joint_trajectory(raw, policies.make(base, raw), seed=3)
    wrapped = ResidualWrapper(coop_marl.parallel_env("ring4", **OBSTACLES, max_cycles=120), base=base)
    obs, _ = wrapped.reset(seed=3)
    got = []
    while wrapped.agents:
        obs, _, _, _, infos = wrapped.step({a: np.zeros(7) for a in wrapped.agents})
        got.append(wrapped.unwrapped.world.q.copy())
        assert all(i["projection_correction"] == 0.0 for i in infos.values())
    np.testing.assert_array_equal(np.array(got), ref)


def test_the_residual_map_is_the_base_command_plus_the_scaled_clipped_action_through_the_projection():
    env = ResidualWrapper(coop_marl.parallel_env("ring4", **OBSTACLES, max_cycles=30), scale=0.3)
    raw, adapter = env.unwrapped, env.adapter
    vmax, tail, project = raw.robot.velocity_array, env.obs_layout["base_command"], Projection(raw.scenario.gains)
    obs, _ = env.reset(seed=1)
    rng = np.random.default_rng(0)
    moved = 0
    while env.agents:
        base = {a: adapter.base_command[a].copy() for a in env.agents}
        for a in env.agents:  # the observation ends with u_base / θ̇_max
            np.testing.assert_array_equal(obs[a][tail], (base[a] / vmax).astype(np.float32))
        act = {a: rng.uniform(-1.5, 1.5, 7) for a in env.agents}  # beyond ±1 on purpose: clipped
        want = {a: project(raw.local_view(a), base[a] + 0.3 * np.clip(act[a], -1.0, 1.0) * vmax) for a in env.agents}
        obs, _, _, _, infos = env.step(act)
        for a, res in want.items():  # kinematic: the world moved each arm by exactly its command
            np.testing.assert_allclose(raw.world.dq[raw.agent_index[a]], res.u, rtol=0, atol=1e-12)
            assert infos[a]["projection_correction"] == pytest.approx(res.correction, abs=1e-12)
            moved += res.moved
    assert moved > 0  # some commands were projected


def test_a_null_space_residual_leaves_the_tool_where_the_qp_sends_it():
    env = ResidualWrapper(coop_marl.parallel_env("ring4", **OBSTACLES), base="qp_observer", scale=0.3, space="null")
    raw, vmax, project = env.unwrapped, env.unwrapped.robot.velocity_array, Projection(env.unwrapped.scenario.gains)
    obs, _ = env.reset(seed=2)
    rng = np.random.default_rng(3)
    checked = 0
    while env.agents:
        J = raw.system.snapshot.measured.jacobian.copy()
        base = np.array([env.adapter.base_command[a] for a in env.agents])
        act = {a: rng.uniform(-1, 1, 7) for a in env.agents}
        r = 0.3 * np.array([act[a] for a in env.agents]) * vmax
        N = np.eye(7) - np.einsum("kji,kjl->kil", J, np.linalg.solve(np.einsum("kij,klj->kil", J, J), J))  # I − J⁺J, J⁺ = Jᵀ(JJᵀ)⁻¹
        want = [project(raw.local_view(a), base[k] + N[k] @ r[k]) for k, a in enumerate(env.agents)]
        obs, _, _, _, infos = env.step(act)
        for k, res in enumerate(want):
            np.testing.assert_allclose(raw.world.dq[k], res.u, rtol=0, atol=1e-10)
            if not res.moved:  # Π kept it: the residual adds no tool velocity
                np.testing.assert_allclose(J[k] @ (res.u - base[k]), 0.0, atol=1e-12)
                checked += 1
    assert checked > 1000

    def final_error(env, act) -> float:  # ring4's final error [m] under a residual drawn by ``act``
        env.reset(seed=2)
        while env.agents:
            _, _, _, _, infos = env.step({a: act() for a in env.agents})
        return float(np.mean([i["tracking_error"] for i in infos.values()]))

    plain = {space: ResidualWrapper(coop_marl.parallel_env("ring4"), base="qp_observer", scale=0.2, space=space)
             for space in ("joint", "null")}
    alone = final_error(plain["null"], lambda: np.zeros(7))
    null, joint_space = (final_error(plain[s], lambda: rng.uniform(-1, 1, 7)) for s in ("null", "joint"))
    # a random residual at full reach costs the QP under 0.05 mm of final error in the null space, millimetres in the joint space
    assert alone < 1e-5 and null < alone + 5e-5 and joint_space > 1e-3, (alone, null, joint_space)
    with pytest.raises(ValueError, match=r"residual space = 'task'; expected one of \['joint', 'null'\]"):
        ResidualWrapper(coop_marl.parallel_env("ring4"), space="task")
    with pytest.raises(ValueError, match=r"residual space 'null' on base 'zero' could never move the tool"):
        ResidualWrapper(coop_marl.parallel_env("ring4"), base="zero", space="null")


@pytest.mark.slow
def test_a_null_space_run_records_its_space_and_its_policy_acts_in_it(tmp_path):
    from coop_marl.learning.train import RunSpec, train

    spec = RunSpec.make("residual_ppo_observer", ["ring4"], total_steps=256, n_steps=32, batch_size=64, n_epochs=1, num_envs=1,
                        residual_space="null", learning_rate=0.05)
    run = train(spec, tmp_path, progress=False)
    env = coop_marl.parallel_env("ring4", max_cycles=5)
    policy = policies.make("residual_ppo_observer", env, path=str(run))
    assert policy.adapter.space == "null" and policy.config["residual_space"] == "null"
    joint = RunSpec.make("residual_ppo_observer", ["ring4"], total_steps=256, n_steps=32, batch_size=64, n_epochs=1, num_envs=1,
                         residual_space="joint")
    assert policies.make("residual_ppo_observer", env, path=str(train(joint, tmp_path / "j", progress=False))).adapter.space == "joint"
    with pytest.raises(coop_marl.CoopMarlError, match=r"ppo: residual_space = 'null', but a policy from scratch acts in the joint"):
        RunSpec.make("ppo", ["ring4"], residual_space="null")


@pytest.mark.parametrize("kind", ["random", "max", "min", "alternating"])
@pytest.mark.parametrize("wrap", ["safety", "residual"])
def test_projection_keeps_any_action_safe(kind, wrap):
    raw = coop_marl.parallel_env("ring4", **OBSTACLES, max_cycles=150, init={"q_noise": 0.4})
    env = SafetyWrapper(raw) if wrap == "safety" else ResidualWrapper(raw, scale=1.0)
    rng = np.random.default_rng(1)
    obs, _ = env.reset(seed=2)
    vmax = raw.robot.velocity_array
    hi = vmax if wrap == "safety" else np.ones(7)
    d_safe, dmin, corrected = raw.scenario.gains.d_safe, np.inf, 0.0
    for t in range(150):
        if kind == "random":
            act = {a: rng.uniform(-hi, hi) for a in env.agents}
        elif kind == "alternating":
            act = {a: hi * (1 if (t // 10) % 2 else -1) for a in env.agents}
        else:
            act = {a: hi * (1 if kind == "max" else -1) for a in env.agents}
        obs, _, _, _, infos = env.step(act)
        for i in infos.values():
            assert not i["joint_limit_violation"] and not i["velocity_limit_violation"]
            dmin = min(dmin, i["min_obstacle_distance"])
            corrected += i["projection_correction"]
    assert dmin >= d_safe - 1e-3
    assert corrected > 0  # the projection did work


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    from coop_marl.learning.train import RunSpec, train

    runs = {}
    for mode, algorithm in (("residual", "residual_ppo"), ("scratch", "ppo")):
        spec = RunSpec.make(algorithm, ["ring4"], total_steps=1024, n_steps=64, batch_size=128, n_epochs=1, num_envs=2)
        runs[mode] = train(spec, out, progress=False)
    return runs


def test_training_writes_checkpoints(trained):
    for run in trained.values():
        for f in ("policy.json", "policy.safetensors", "model.zip", "config.json", "curve.csv", "curve.png"):
            assert (run / f).is_file(), f
    assert trained["residual"].name == "residual_ppo_ring4_s0" and trained["scratch"].name == "ppo_ring4_s0"


@pytest.mark.parametrize("name, mode", [("residual_ppo", "residual"), ("ppo", "scratch")])
def test_loaded_policies_act_on_a_fresh_env(trained, name, mode):
    env = coop_marl.parallel_env("ring4", max_cycles=30)
    policy = policies.make(name, env, path=str(trained[mode]))
    obs, _ = env.reset(seed=5)
    policy.reset(5)
    while env.agents:
        actions = policy(obs)
        assert set(actions) == set(env.agents)
        obs, _, _, _, infos = env.step(actions)
        assert all("projection_correction" in i for i in infos.values())
        assert not any(i["velocity_limit_violation"] or i["joint_limit_violation"] for i in infos.values())


@pytest.mark.parametrize("base", ["qp", "qp_observer"])
def test_untrained_residual_model_acts_as_its_base(tmp_path, base):
    """The zero-initialised last layer: deterministic residual = 0, so the run starts as its QP."""
    from stable_baselines3 import PPO

    from coop_marl.learning.envs import make_vec_env
    from coop_marl.learning.train import save_checkpoint, zero_last_layer

    vec = make_vec_env("ring4", "residual", 1, base=base)
    model = PPO("MlpPolicy", vec, n_steps=16, batch_size=16, seed=0, device="cpu")
    zero_last_layer(model)
    save_checkpoint(model, tmp_path, {"mode": "residual", "base": base, "scale": 0.2, "scenario": "ring4", "robot": "iiwa",
                                      "neighbor_slots": 6})
    env = coop_marl.parallel_env("ring4", max_cycles=40)
    name = {"qp": "residual_ppo", "qp_observer": "residual_ppo_observer"}[base]
    from coop_marl.errors import TransferWarning

    with pytest.warns(TransferWarning, match="its training envelope is unknown"):  # (a checkpoint saved without its scenarios' envelope)
        learned = policies.make(name, env, path=str(tmp_path))
    a = _joint_trajectory(env, learned, seed=0)
    ref_env = coop_marl.parallel_env("ring4", max_cycles=40)
    b = _joint_trajectory(ref_env, policies.make(base, ref_env), seed=0)
    np.testing.assert_array_equal(a, b)


def test_checkpoint_errors(trained, tmp_path):
    with pytest.raises(policies.PolicyError, match="observes 6 neighbour slots; this env .* has 8: make it with neighbor_slots=6"):
        policies.make("residual_ppo", coop_marl.parallel_env("ring4", neighbor_slots=8), path=str(trained["residual"]))
    with pytest.raises(policies.PolicyError, match="trained on the iiwa .* this env \\(panda4-v0\\) has the panda"):
        policies.make("residual_ppo", coop_marl.parallel_env("panda4"), path=str(trained["residual"]))
    env = coop_marl.parallel_env("ring4")
    with pytest.raises(coop_marl.CoopMarlError, match="does not exist"):
        policies.make("residual_ppo", env, path=str(tmp_path / "nothing"))
    with pytest.raises(policies.PolicyError, match="is a 'scratch' run; expected 'residual': evaluate it as ppo=.*ppo_ring4_s0$"):
        policies.make("residual_ppo", env, path=str(trained["scratch"]))
    with pytest.raises(policies.PolicyError, match="is a 'residual' run; expected 'scratch': evaluate it as residual_ppo="):
        policies.make("ppo", env, path=str(trained["residual"]))
    with pytest.raises(policies.PolicyError, match="needs its checkpoint"):
        policies.make("rllib", env)


# --- checkpoints are data (coop_marl.learning.checkpoint) ------------------------------------------
class _SideEffect:
    """Unpickling this creates ``path``: what a hostile checkpoint would do instead."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _hostile_sb3_zip(run: Path, out: Path, marker: Path) -> Path:
    """A copy of a real SB3 zip whose ``data`` field and ``policy.pth`` member carry pickles
    that create ``marker`` when unpickled."""
    import base64
    import io
    import json
    import pickle
    import zipfile

    import torch

    src = zipfile.ZipFile(run / "model.zip")
    hostile = out / "model.zip"
    with zipfile.ZipFile(hostile, "w") as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "data":
                fields = json.loads(data)
                payload = base64.b64encode(pickle.dumps(_SideEffect(marker))).decode()
                fields["learning_rate"] = {":type:": "<class 'function'>", ":serialized:": payload}
                data = json.dumps(fields).encode()
            if item.filename == "policy.pth":
                buf = io.BytesIO()
                torch.save({"weights": _SideEffect(marker)}, buf)
                data = buf.getvalue()
            dst.writestr(item, data)
    (out / "config.json").write_text((run / "config.json").read_text())
    return hostile


def test_a_hostile_sb3_zip_is_refused_without_running_its_code(trained, tmp_path):
    marker = tmp_path / "pwned"
    folder = tmp_path / "hostile"
    folder.mkdir()
    hostile = _hostile_sb3_zip(trained["residual"], folder, marker)
    env = coop_marl.parallel_env("ring4", max_cycles=5)
    for path in (hostile, folder):
        with pytest.raises(policies.PolicyError, match=r"is a pickle: loading it runs whatever code.*coop-marl checkpoint convert"):
            policies.make("residual_ppo", env, path=str(path))
    assert not marker.exists()
    import subprocess

    out = tmp_path / "board"
    proc = subprocess.run([sys.executable, "-m", "coop_marl.cli", "leaderboard", "--scenarios", "ring4", "--seeds", "0",
                           "--policies", "qp", f"residual_ppo={hostile}", "--out", str(out), "--no-progress"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0 and "is a pickle" in proc.stderr and "--trust-checkpoint" in proc.stderr
    assert not marker.exists() and not (out / "results.json").exists()  # refused before any episode
    from coop_marl.benchmark.leaderboard import check_policies

    with pytest.raises(policies.PolicyError, match="is a pickle"):  # the library call refuses too unless told
        check_policies([("residual_ppo", str(hostile))], ["ring4"])
    assert not marker.exists()
    # The same file with the explicit trust flag is unpickled: that is what the flag means.
    try:
        policies.make("residual_ppo", env, path=str(hostile), trust=True)
    except Exception:  # whatever the payload breaks next: the side effect has happened
        pass
    assert marker.exists()


def test_a_weights_file_with_a_pickle_inside_is_refused(trained, tmp_path):
    import shutil

    import torch

    marker = tmp_path / "pwned"
    folder = tmp_path / "run"
    shutil.copytree(trained["residual"], folder)
    (folder / "model.zip").unlink()
    torch.save({"hidden.0.weight": _SideEffect(marker)}, folder / "policy.safetensors")
    env = coop_marl.parallel_env("ring4", max_cycles=5)
    with pytest.raises(policies.PolicyError, match=r"policy.safetensors: not a safetensors file"):
        policies.make("residual_ppo", env, path=str(folder))
    assert not marker.exists()


def _actions(env, policy, seed=2):
    obs, _ = env.reset(seed=seed)
    policy.reset(seed)
    out = []
    while env.agents:
        act = policy(obs)
        out.append(np.stack([act[a] for a in sorted(act)]))
        obs, *_ = env.step(act)
    return np.array(out)


@pytest.mark.parametrize("mode", ["residual", "scratch"])
def test_a_converted_checkpoint_acts_as_the_sb3_one(trained, tmp_path, mode):
    """The numpy actor of the data-only checkpoint computes SB3's torch actor to float32
    rounding; the checkpoint written by training and the converted one act bit for bit alike."""
    from coop_marl.learning.learned import convert_checkpoint

    name = "residual_ppo" if mode == "residual" else "ppo"
    run = trained[mode]
    converted = convert_checkpoint(run / "model.zip", tmp_path / "converted")
    runs = {"sb3 (trusted)": dict(path=str(run / "model.zip"), trust=True), "written by training": dict(path=str(run)),
            "converted": dict(path=str(converted))}
    got = {}
    for label, kw in runs.items():
        env = coop_marl.parallel_env("ring4", max_cycles=40)
        got[label] = _actions(env, policies.make(name, env, **kw))
    ref = got.pop("sb3 (trusted)")
    assert np.abs(ref).max() > 0
    for label, actions in got.items():
        np.testing.assert_allclose(actions, ref, atol=1e-5, err_msg=label)
    assert np.array_equal(got["written by training"], got["converted"])


def test_trust_checkpoint_reaches_the_learned_rows_only_and_every_row_plays(trained, tmp_path):
    """--trust-checkpoint is for the learned rows: the hand-written ones beside them take no
    checkpoint and play as without it (they used to fail on an unexpected ``trust``)."""
    from coop_marl.benchmark.leaderboard import run_leaderboard

    specs = ["qp", "zero", "random", f"residual_ppo={trained['residual'] / 'model.zip'}"]
    results = run_leaderboard(["ring4"], specs, [0], tmp_path / "board", max_cycles=20, progress=False, trust=True)
    assert sorted(r.job.policy for r in results) == ["qp", "random", "residual_ppo", "zero"]
    assert [r.failed for r in results] == [None] * 4 and all(r.metrics for r in results)
    page = (tmp_path / "board" / "index.html").read_text()  # the model.zip's provenance: its run's config.json
    row = page.split('<table class="sortable" id="provenance">')[1].split("</tr>")[1]
    assert "residual_ppo" in row and "<td>iiwa</td>" in row and "<td>ring4</td>" in row and "?" not in row


def test_converting_a_run_from_before_format_2_names_the_fix(trained, tmp_path):
    import json
    import shutil

    from coop_marl.learning.learned import convert_checkpoint

    old = tmp_path / "old"
    shutil.copytree(trained["residual"], old)
    cfg = json.loads((old / "config.json").read_text())
    del cfg["robot"], cfg["neighbor_slots"]
    (old / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(policies.PolicyError, match=r"no \['robot', 'neighbor_slots'\]: it predates format 2 .* retrain"):
        convert_checkpoint(old / "model.zip", tmp_path / "converted")


def test_a_checkpoint_is_validated_field_by_field(trained, tmp_path):
    import json
    import shutil

    from safetensors.numpy import load_file, save_file

    env = coop_marl.parallel_env("ring4", max_cycles=5)

    def broken(edit_meta=None, edit_tensors=None):
        folder = tmp_path / f"case{len(list(tmp_path.iterdir()))}"
        shutil.copytree(trained["residual"], folder)
        meta = json.loads((folder / "policy.json").read_text())
        tensors = load_file(str(folder / "policy.safetensors"))
        if edit_meta:
            edit_meta(meta)
        if edit_tensors:
            edit_tensors(tensors)
        (folder / "policy.json").write_text(json.dumps(meta))
        save_file(tensors, str(folder / "policy.safetensors"))
        return str(folder)

    cases = [
        (dict(edit_meta=lambda m: m.update(format="other/9")), r"policy.json: field 'format' is 'other/9'"),
        (dict(edit_meta=lambda m: m.update(mode="imitation")), r"policy.json: field 'mode' is 'imitation'"),
        (dict(edit_meta=lambda m: m.update(base="mpc")), r"policy.json: field 'base' is 'mpc'"),
        (dict(edit_meta=lambda m: m["architecture"].update(hidden=[64, 128])), r"tensor 'hidden.0.weight' has shape \(128, \d+\); the architecture .* needs \(64, \d+\)"),
        (dict(edit_meta=lambda m: m["architecture"].update(activation="gelu")), r"field 'architecture.activation' is 'gelu'"),
        (dict(edit_tensors=lambda t: t.update({"action.bias": np.full_like(t["action.bias"], np.nan)})), r"tensor 'action.bias' holds non-finite values"),
        (dict(edit_tensors=lambda t: t.pop("log_std")), r"missing \['log_std'\]"),
        (dict(edit_tensors=lambda t: t.update({"action.bias": t["action.bias"].astype(np.float64)})), r"tensor 'action.bias' has dtype float64"),
        (dict(edit_meta=lambda m: m.update(observation_dim=m["observation_dim"] + 1)), r"tensor 'hidden.0.weight' has shape"),
        (dict(edit_meta=lambda m: m.update(format="coop_marl.policy/1")), r"reads 'coop_marl.policy/2' \(observations as wide as .* retrain"),
        (dict(edit_meta=lambda m: m.pop("robot")), r"field 'robot' is None"),
        (dict(edit_meta=lambda m: m.update(neighbor_slots=0)), r"field 'neighbor_slots' is 0"),
        (dict(edit_meta=lambda m: m.update(residual_space="task")), r"field 'residual_space' is 'task'; expected 'joint' or 'null'"),
    ]
    for kw, message in cases:
        with pytest.raises(policies.PolicyError, match=message):
            policies.make("residual_ppo", env, path=broken(**kw))


def test_a_policy_from_scratch_keeps_the_arms_sending_though_its_zero_base_sends_nothing():
    """ppo acts on the 'zero' base, which alone installs a silent protocol; the learned policy
    reads its neighbours' messages, so the arms must keep sending (and it hears this step's)."""
    env = coop_marl.parallel_env("ring4", max_cycles=5)
    policy = policies.make("ppo", env)
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        obs, _, _, _, infos = env.step(policy(obs))
    assert all(i["messages_sent"] == 1 for i in infos.values())
    assert not env.system.snapshot.age[env.system.comm.slot_mask].any()
    silent = coop_marl.parallel_env("ring4", max_cycles=5)
    policies.make("zero", silent)
    silent.reset(seed=0)
    _, _, _, _, infos = silent.step({a: np.zeros(7) for a in silent.agents})
    assert all(i["messages_sent"] == 0 for i in infos.values())


def test_a_folder_without_model_zip_is_named_and_a_data_only_one_says_so(tmp_path):
    from coop_marl.learning.learned import load_config
    from coop_marl.learning.zoo import find

    with pytest.raises(coop_marl.CoopMarlError, match=r"folder '.*' has no model.zip; expected a run folder"):
        load_config(tmp_path)
    zoo = find("ppo", "iiwa")  # data-only: policy.json, no model.zip
    with pytest.raises(coop_marl.CoopMarlError, match=r"has no model.zip \(it holds policy.json: a data-only checkpoint"):
        load_config(zoo)
    with pytest.raises(coop_marl.CoopMarlError, match=r"'.*nothing.zip' not found: expected a run folder with model.zip"):
        load_config(tmp_path / "nothing.zip")


def test_a_learned_policy_takes_path_and_trust_and_names_a_misspelt_keyword():
    env = coop_marl.parallel_env("ring4")
    with pytest.raises(policies.PolicyError, match=r"policy 'residual_ppo' takes no keyword 'trusted' \(did you mean 'trust'\?\); it takes \['path', 'trust'\]"):
        policies.make("residual_ppo", env, trusted=True)
    with pytest.raises(policies.PolicyError, match=r"policy 'rllib' takes no keyword 'pth' \(did you mean 'path'\?\)"):
        policies.make("rllib", env, pth="x")
    assert policies.make("residual_ppo", env, trust=False).name == "residual_ppo"
