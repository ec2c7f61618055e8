"""Fuzzing the doors a user feeds (Hypothesis): scenario mappings and TOML files, checkpoint
files, command-line arguments. Each door either accepts its input or refuses it with the
package's error and a message; no other exception type gets out, and a checkpoint file is
refused before anything is allocated beyond what the file holds. The slow suite runs 10,000
inputs per door (``FUZZ_EXAMPLES``)."""

from __future__ import annotations

import copy
import json
import math
import os
import string
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from coop_marl.errors import PolicyError, ScenarioError
from coop_marl.task.scenario import Scenario, load_scenario

EXAMPLES = int(os.environ.get("FUZZ_EXAMPLES", "10000"))
# (no "explain" phase: its line tracing over thousands of examples costs gigabytes)
FUZZ = settings(max_examples=EXAMPLES, deadline=None, database=None, derandomize=True,
                phases=[Phase.explicit, Phase.reuse, Phase.generate, Phase.shrink],
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much])

pytestmark = pytest.mark.slow

# --- scenario mappings --------------------------------------------------------------------------
BASES = [json.loads(json.dumps(load_scenario(n).to_dict())) for n in ("ring4", "faults8", "obstacles6", "grid9", "panda4", "mismatch4")]
for b in BASES:
    b.pop("source", None)

junk = st.one_of(
    st.none(), st.booleans(), st.integers(-10**12, 10**12), st.integers(-3, 40),
    st.floats(allow_nan=True, allow_infinity=True), st.floats(-5, 5),
    st.text(string.printable, max_size=12), st.sampled_from(["ring", "line", "circle", "static", "sphere", "box", "leave", "join",
                                                             "dynamic", "kinematic", "team", "log", "iiwa", "panda", "edges"]),
    st.lists(st.integers(-3, 12), max_size=5), st.lists(st.floats(-3, 3), max_size=4),
    st.lists(st.lists(st.integers(-2, 12), max_size=3), max_size=4), st.dictionaries(st.text(max_size=6), st.integers(), max_size=3),
)


def _paths(d, prefix=()):
    """Every path into a nested mapping/list (the places a mutation can land)."""
    out = [prefix] if prefix else []
    if isinstance(d, dict):
        for k, v in d.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            out += _paths(v, prefix + (i,))
    return out


@st.composite
def scenario_dicts(draw):
    d = copy.deepcopy(draw(st.sampled_from(BASES)))
    for _ in range(draw(st.integers(1, 4))):
        paths = _paths(d)
        path = draw(st.sampled_from(paths))
        parent = d
        for p in path[:-1]:
            parent = parent[p]
        action = draw(st.sampled_from(["set", "set", "set", "delete", "unknown"]))
        if action == "set":
            parent[path[-1]] = draw(junk)
        elif action == "delete" and isinstance(parent, dict):
            del parent[path[-1]]
        elif isinstance(parent, dict):
            parent[draw(st.text(string.ascii_lowercase, min_size=1, max_size=8))] = draw(junk)
    return d


# the fuzzer draws keys that a drawn kind does not read: their ScenarioWarning ("does nothing for") is the answer expected
@pytest.mark.filterwarnings("ignore:scenario .* does nothing for:coop_marl.errors.ScenarioWarning")
@FUZZ
@given(scenario_dicts())
def test_a_scenario_mapping_is_accepted_or_refused_with_a_scenario_error(data):
    try:
        s = Scenario.from_dict(data)
    except ScenarioError as e:
        assert str(e)
        return
    assert isinstance(s, Scenario)


@FUZZ
@given(st.one_of(
    st.text(max_size=300),
    scenario_dicts().map(lambda d: _to_toml(d)),
    st.tuples(scenario_dicts().map(lambda d: _to_toml(d)), st.integers(0, 400), st.text(max_size=5)).map(lambda t: t[0][: t[1]] + t[2]),
))
def test_a_scenario_file_is_accepted_or_refused_with_a_scenario_error(text):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fuzz.toml"
        path.write_text(text, encoding="utf-8", errors="surrogatepass") if _encodable(text) else path.write_bytes(text.encode("utf-8", "replace"))
        try:
            load_scenario(str(path))
        except ScenarioError as e:
            assert str(e)


def _encodable(text: str) -> bool:
    try:
        text.encode("utf-8")
        return True
    except UnicodeEncodeError:
        return False


def _toml_value(v) -> str:
    if v is None:
        return '"null"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return "nan" if isinstance(v, float) and math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v if not isinstance(x, dict)) + "]"
    return "{" + ", ".join(f"{json.dumps(str(k))} = {_toml_value(x)}" for k, x in v.items()) + "}"


def _to_toml(d: dict) -> str:
    """A mapping as TOML (None as the string "null": TOML has no null)."""
    top, tables = [], []
    for k, v in d.items():
        key = json.dumps(str(k))
        if isinstance(v, dict):
            tables.append(f"[{key}]\n" + "\n".join(f"{json.dumps(str(a))} = {_toml_value(b)}" for a, b in v.items()))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                tables.append(f"[[{key}]]\n" + "\n".join(f"{json.dumps(str(a))} = {_toml_value(b)}" for a, b in x.items()))
        else:
            top.append(f"{key} = {_toml_value(v)}")
    return "\n".join(top) + "\n\n" + "\n\n".join(tables) + "\n"


def _without_none(v):
    if isinstance(v, dict):
        return {k: _without_none(x) for k, x in v.items() if x is not None}
    if isinstance(v, list):
        return [_without_none(x) for x in v]
    return v


def test_the_toml_writer_round_trips_a_bundled_scenario(tmp_path):
    (tmp_path / "f.toml").write_text(_to_toml(_without_none(BASES[1])))
    assert load_scenario(str(tmp_path / "f.toml")).digest() == load_scenario("faults8").digest()


# --- checkpoint files ---------------------------------------------------------------------------
def _good_checkpoint(folder: Path):
    from safetensors.numpy import save_file

    from coop_marl.learning import zoo

    src = zoo.find("residual_ppo", "iiwa")
    meta = json.loads((src / "policy.json").read_text())
    meta["architecture"]["hidden"] = [4, 3]
    meta["observation_dim"], meta["action_dim"] = 5, 2
    rng = np.random.default_rng(0)
    shapes = {"hidden.0.weight": (4, 5), "hidden.0.bias": (4,), "hidden.1.weight": (3, 4), "hidden.1.bias": (3,),
              "action.weight": (2, 3), "action.bias": (2,), "log_std": (2,)}
    tensors = {k: rng.normal(size=s).astype(np.float32) for k, s in shapes.items()}
    folder.mkdir(parents=True, exist_ok=True)
    save_file(tensors, str(folder / "policy.safetensors"))
    (folder / "policy.json").write_text(json.dumps(meta))
    return meta, (folder / "policy.safetensors").read_bytes()


GOOD_DIR = Path(tempfile.mkdtemp(prefix="coop_marl_fuzz_ckpt_"))
GOOD_META, GOOD_WEIGHTS = _good_checkpoint(GOOD_DIR / "good")


@st.composite
def weights_files(draw):
    b = bytearray(GOOD_WEIGHTS)
    kind = draw(st.sampled_from(["truncate", "flip", "header", "length", "append", "random"]))
    n = int.from_bytes(b[:8], "little")
    if kind == "truncate":
        return bytes(b[: draw(st.integers(0, len(b) - 1))])
    if kind == "flip":
        for _ in range(draw(st.integers(1, 8))):
            i = draw(st.integers(0, len(b) - 1))
            b[i] = draw(st.integers(0, 255))
        return bytes(b)
    if kind == "header":  # a rewritten header: other dtypes, shapes, offsets
        header = json.loads(b[8:8 + n])
        name = draw(st.sampled_from(sorted(k for k in header if k != "__metadata__")))
        field = draw(st.sampled_from(["dtype", "shape", "data_offsets", "drop", "extra"]))
        if field == "dtype":
            header[name]["dtype"] = draw(st.sampled_from(["F64", "F16", "I32", "BOOL", "U8", "X"]))
        elif field == "shape":
            header[name]["shape"] = draw(st.lists(st.integers(0, 10**9), max_size=3))
        elif field == "data_offsets":
            header[name]["data_offsets"] = draw(st.lists(st.integers(-5, 10**12), min_size=0, max_size=3))
        elif field == "drop":
            del header[name]
        else:
            header["big"] = {"dtype": "F32", "shape": [10**6, 10**6], "data_offsets": [0, 4 * 10**12]}
        raw = json.dumps(header).encode()
        return len(raw).to_bytes(8, "little") + raw + bytes(b[8 + n:])
    if kind == "length":
        return draw(st.integers(0, 2**64 - 1)).to_bytes(8, "little") + bytes(b[8:])
    if kind == "append":
        return bytes(b) + draw(st.binary(min_size=1, max_size=64))
    return draw(st.binary(max_size=200))


@FUZZ
@given(weights_files(), st.sampled_from(["same", "wider", "narrower"]))
def test_a_checkpoint_file_is_refused_with_a_policy_error_before_any_large_allocation(data, arch):
    import safetensors.numpy as stn

    from coop_marl.learning import checkpoint

    meta = copy.deepcopy(GOOD_META)
    if arch == "wider":
        meta["architecture"]["hidden"] = [4, 10**7]  # declares more than any file here holds
    elif arch == "narrower":
        meta["architecture"]["hidden"] = [4]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "policy.json").write_text(json.dumps(meta))
        (folder / "policy.safetensors").write_bytes(data)
        loaded = []
        real = stn.load_file
        stn.load_file = lambda p, *a, **kw: loaded.append(p) or real(p, *a, **kw)
        try:
            ckpt = checkpoint.read(folder)
        except PolicyError as e:
            assert str(e)
            ckpt = None
        finally:
            stn.load_file = real
    if ckpt is not None:  # only a file whose header matches the architecture exactly gets loaded
        assert sum(t.nbytes for t in ckpt.tensors.values()) <= len(data)
    elif loaded:  # the header passed, so the tensors it declares fit in the file
        n = int.from_bytes(data[:8], "little")
        header = json.loads(data[8:8 + n])
        declared = sum(4 * math.prod(v["shape"]) for k, v in header.items() if k != "__metadata__")
        assert declared <= len(data)


def test_the_good_checkpoint_reads():
    from coop_marl.learning import checkpoint

    assert checkpoint.read(GOOD_DIR / "good").tensors["log_std"].shape == (2,)


# --- command-line arguments ---------------------------------------------------------------------
# (flag, good values, bad values): every generated command holds at least one bad value, so it
# must be refused before any work
OPTIONS = {
    "leaderboard": [
        ("--seeds", ["0", "1 2"], ["-1", "x", "1.5", "0 0", ""]),
        ("--jobs", ["1", "2"], ["0", "-3", "two", "1e3"]),
        ("--episodes", ["1"], ["0", "-1", "nan"]),
        ("--max-cycles", ["5"], ["0", "-5", "abc"]),
        ("--scenarios", ["ring4"], ["nope", "missing.toml", "bad.toml"]),
        ("--policies", ["qp", "qp zero"], ["", "nonsense", "qp=path", "residual_ppo=missing_run"]),
        ("--rank-by", ["team_return", "final_error_mm"], ["links", "bogus", ""]),
        ("--address", [], ["auto"]),
        ("--out", [], ["a_file"]),
    ],
    "render": [
        ("--out", ["x.gif"], ["x.avi", "x", "nowhere/x.gif", "a_file/x.gif"]),
        ("--steps", ["3"], ["0", "-1", "x"]),
        ("--every", ["1"], ["0", "y"]),
        ("--seed", ["0"], ["-1", "s"]),
        ("--scenario", ["ring4"], ["nope", "bad.toml"]),
    ],
    "train": [
        ("--algorithms", ["ppo"], ["sac", ""]),
        ("--seeds", ["0"], ["-1", "a"]),
        ("--steps", ["10"], ["0", "x"]),
        ("--set", ["n_steps=8"], ["lr=1", "n_steps=abc", "n_steps=0", "net_arch=[0]", "gamma=oops"]),
        ("--hyperparams", [], ["missing.toml", "bad.toml"]),
        ("--learn-threads", ["1"], ["0", "-2", "z"]),
        ("--scenarios", ["ring4"], ["nope", "bad.toml"]),
    ],
    "demo": [
        ("--steps", ["2"], ["0", "-1", "q"]),
        ("--seed", ["1"], ["-1", "k"]),
        ("--scenario", ["ring4"], ["nope", "bad.toml"]),
    ],
}


@st.composite
def bad_commands(draw):
    command = draw(st.sampled_from(sorted(OPTIONS)))
    table = OPTIONS[command]
    bad_flag = draw(st.sampled_from(table))
    chosen = [(bad_flag, draw(st.sampled_from(bad_flag[2])))]
    for opt in draw(st.lists(st.sampled_from(table), max_size=3, unique_by=lambda o: o[0])):
        if opt[0] != bad_flag[0]:
            values = opt[1] or opt[2]
            chosen.append((opt, draw(st.sampled_from(values))))
    argv = [command]
    for (flag, _, _), value in draw(st.permutations(chosen)):
        argv += [flag, *value.split()] if value else [flag]
    return argv


@FUZZ
@given(bad_commands())
def test_a_bad_command_is_one_line_on_stderr_exit_2_and_nothing_written(argv):
    import contextlib
    import io

    from coop_marl.cli import main

    with tempfile.TemporaryDirectory() as tmp:
        cwd = os.getcwd()
        os.chdir(tmp)
        try:
            Path("a_file").write_text("")
            Path("bad.toml").write_text('name = "b"\nnum_arms = "six"\n')
            before = sorted(os.listdir("."))
            out, err = io.StringIO(), io.StringIO()
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                try:
                    code = main(argv + ([] if "--out" in argv or argv[0] in ("demo", "render") else ["--out", "out"]))
                except SystemExit as e:
                    code = e.code
            after = sorted(os.listdir("."))
        finally:
            os.chdir(cwd)
    lines = err.getvalue().strip().splitlines()
    assert code == 2, (argv, err.getvalue())
    assert out.getvalue() == "" and len(lines) == 1 and "Traceback" not in lines[0], (argv, err.getvalue())
    assert after == before, (argv, after)
