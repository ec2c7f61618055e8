"""Every cross-reference in the package's docstrings and docs points at something that exists:
``:mod:``/``:func:``/``:class:``/… roles naming ``coop_marl.…`` resolve to an object, and every
``docs/…`` page named anywhere in the package, the scenarios or the README is in the repository."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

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
