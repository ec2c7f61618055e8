"""Every cross-reference in the package's docstrings and docs points at something that exists:
``:mod:``/``:func:``/``:class:``/… roles naming ``coop_marl.…`` resolve to an object, and every
``docs/…`` page named anywhere in the package, the scenarios or the README is in the repository."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import numpy as np
import pytest

import coop_marl

ROOT = Path(coop_marl.__file__).resolve().parent.parent
ROLE = re.compile(r":(?:mod|func|class|data|meth|attr|exc):`~?(coop_marl(?:\.\w+)+)`")
DOC_PAGE = re.compile(r"docs/[\w-]+\.md")


def resolve(dotted: str):
    """The object a dotted path names: the longest importable module, then attributes."""
    parts = dotted.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ModuleNotFoundError:
            continue
        for attr in parts[k:]:
            obj = getattr(obj, attr)
        return obj
    raise ModuleNotFoundError(dotted)


def _references():
    for path in sorted((ROOT / "coop_marl").rglob("*.py")):
        for m in ROLE.finditer(path.read_text(encoding="utf-8")):
            yield f"{path.relative_to(ROOT)}: {m.group(1)}"


@pytest.mark.parametrize("ref", sorted(set(_references())))
def test_docstring_references_resolve(ref):
    resolve(ref.split(": ")[1])


def test_the_resolver_refuses_a_stale_path():
    with pytest.raises((ModuleNotFoundError, AttributeError)):
        resolve("coop_marl.robots.ROBOTS")
    assert resolve("coop_marl.sim.robots.ROBOTS") is coop_marl.sim.robots.ROBOTS


def test_every_docs_page_named_exists():
    files = [*(ROOT / "coop_marl").rglob("*.py"), *(ROOT / "envs").glob("*.toml"), *(ROOT / "docs").glob("*.md"), ROOT / "README.md",
             *(ROOT / "coop_marl").rglob("*.toml")]
    named = {(m.group(0), f.relative_to(ROOT)) for f in files for m in DOC_PAGE.finditer(f.read_text(encoding="utf-8"))}
    missing = sorted(f"{page} (in {where})" for page, where in named if not (ROOT / page).is_file())
    assert not missing, missing


def test_the_scenarios_page_lists_every_bundled_scenario():
    from coop_marl.task.scenario import list_scenarios

    page = (ROOT / "docs" / "scenarios.md").read_text(encoding="utf-8")
    assert [n for n in list_scenarios() if f"| `{n}` |" not in page] == []


def test_the_readme_quickstart_runs(capsys):
    import re

    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    code = re.search(r"## Quickstart\s*```python\n(.*?)```", readme, re.S).group(1)
    namespace: dict = {}
    exec(compile(code, "README.md:quickstart", "exec"), namespace)
    assert float(capsys.readouterr().out) < 1e-3  # qp_observer's final error on ring4 [m]
    assert namespace["vec"].num_envs == 8 * 4
    namespace["vec"].close()


INFO_ROW = re.compile(r"^\| `(\w+)` \| ([^|]+) \|", re.M)


def _info_table() -> dict[str, str]:
    text = (ROOT / "docs" / "environment.md").read_text(encoding="utf-8")
    return {m.group(1): m.group(2).strip() for m in INFO_ROW.finditer(text)}


def test_the_info_keys_the_docs_name_are_the_ones_a_step_gives():
    from coop_marl import policies
    from coop_marl.learning.wrappers import AllArms

    table = _info_table()
    env = coop_marl.parallel_env("ring4", max_cycles=3)
    obs, _ = env.reset(seed=0)
    plain = set(env.step({a: np.zeros(7, dtype=np.float32) for a in env.agents})[4]["arm_0"])
    qp = set(env.step(policies.make("qp", env)(obs))[4]["arm_0"]) - plain
    residual = set(env.step(policies.make("residual_ppo", env)(obs))[4]["arm_0"]) - plain - qp
    fixed = AllArms(coop_marl.parallel_env("ring4", max_cycles=3))
    active = set(fixed.reset(seed=0)[1]["arm_0"]) - plain
    assert {k for k, v in table.items() if v == "env"} == plain
    assert {k for k, v in table.items() if v.startswith("QP policies")} == qp
    assert {k for k, v in table.items() if v.startswith("residual and learned")} == residual
    assert {k for k, v in table.items() if "AllArms" in v} == active == {"active"}


def test_every_info_key_a_doc_names_is_in_the_table():
    named = re.compile(r"""infos?\[[^\]]*\]\s*\[\s*["'](\w+)["']\s*\]|info\[\s*["'](\w+)["']\s*\]""")
    table = set(_info_table()) | {"episode", "terminal_observation", "TimeLimit.truncated"}  # SB3's own
    found = {}
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for m in named.finditer(path.read_text(encoding="utf-8")):
            found.setdefault(m.group(1) or m.group(2), path.name)
    assert found, "no info key named in the docs: the pattern is stale"
    missing = {k: where for k, where in found.items() if k not in table}
    assert not missing, f"docs name info keys no step gives: {missing}"


WORK_NAME = re.compile(r"\bissues?\b(?:\s*#?\d+|'s)|#\d+\b|\bsessions?\b", re.I)


def test_no_docs_page_or_heading_names_an_issue_or_a_session():
    """The docs describe the package, not the work that made it: no page, heading or title names an
    issue ("issue 30's goals", "#30") or a working session; a measurement says its commit and date."""
    named = [f"{path.name}:{k}: {line.strip()}" for path in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
             for k, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1) if WORK_NAME.search(line)]
    assert not named, named
    assert WORK_NAME.search("## Where issue 30's speed goals stand") and WORK_NAME.search("A later session re-measured")
    assert not WORK_NAME.search("the held-out case, 6 arms")
