"""The package's layers: imports point down the layer order only, and no two modules import each
other, directly or around a loop, at module level or inside functions."""

from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx
import pytest

import coop_marl

PACKAGE = Path(coop_marl.__file__).resolve().parent


def modules_of(root: Path) -> dict[str, Path]:
    """Dotted module name → file, for every module of the package at ``root``."""
    out = {}
    for path in root.rglob("*.py"):
        parts = path.relative_to(root.parent).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def import_graph(modules: dict[str, Path]) -> nx.DiGraph:
    """Edges module → module of the package for every import statement anywhere in a file."""
    g = nx.DiGraph()
    g.add_nodes_from(modules)
    for name, path in modules.items():
        is_pkg = path.name == "__init__.py"
        here = name.split(".") if is_pkg else name.split(".")[:-1]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = ".".join(here[: len(here) - node.level + 1] + ([node.module] if node.module else []))
                else:
                    base = node.module or ""
                # `from pkg import sub` imports the submodule; `from mod import name`, the module.
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
            for t in targets:
                while t and t not in modules and "." in t:  # `import coop_marl.sim.world as w`
                    t = t.rpartition(".")[0]
                if t in modules and t != name:
                    g.add_edge(name, t)
    return g


def test_the_import_graph_is_read_as_python_resolves_it(tmp_path):
    """The parser the cycle test relies on: relative levels, submodules, plain imports."""
    pkg = tmp_path / "coop_marl"
    (pkg / "sub").mkdir(parents=True)
    files = {
        "__init__.py": "from .sub import leaf\n",
        "top.py": "def f():\n    from . import other\n",
        "other.py": "import coop_marl.sub.leaf as L\n",
        "sub/__init__.py": "",
        "sub/leaf.py": "from ..top import f\n",
    }
    for rel, text in files.items():
        (pkg / rel).write_text(text)
    g = import_graph(modules_of(pkg))
    assert set(g.edges) == {
        ("coop_marl", "coop_marl.sub.leaf"),
        ("coop_marl.top", "coop_marl.other"),
        ("coop_marl.other", "coop_marl.sub.leaf"),
        ("coop_marl.sub.leaf", "coop_marl.top"),
    }
    assert [sorted(c) for c in nx.simple_cycles(g)] == [["coop_marl.other", "coop_marl.sub.leaf", "coop_marl.top"]]


def test_no_import_cycles():
    g = import_graph(modules_of(PACKAGE))
    assert g.number_of_edges() > 40  # the parser sees the package's imports
    cycles = [c for c in nx.simple_cycles(g)]
    assert not cycles, "import cycles: " + "; ".join(" → ".join(c + [c[0]]) for c in cycles)


#: the layers, bottom first: a module imports only from its own layer's package or a lower layer
LAYERS = (
    ("errors", "version"),
    ("argtypes",),  # the command line's argument types, output folders and portable names: they raise the package's errors
    ("specs",),
    ("sim",),
    ("task",),
    ("comm",),
    ("control", "views"),
    ("system",),
    ("engine",),  # one system over the copies of a vector env, on the per-copy systems
    ("env",),
    ("equivalence",),  # two ways of making an env compared: imports no part, reads envs through their APIs
    ("learning",),
    ("policies",),
    ("benchmark",),
    ("cli",),
    ("",),  # coop_marl/__init__.py: the public face, over everything
)
RANK = {name: k for k, layer in enumerate(LAYERS) for name in layer}


def layer_of(module: str) -> str:
    """``coop_marl.control.terms.base`` → ``control``; the package itself → ``""``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def upward_imports(g: nx.DiGraph) -> list[tuple[str, str]]:
    """The edges that point up the layer order, or across to another package of the same layer."""
    bad = []
    for a, b in g.edges:
        la, lb = layer_of(a), layer_of(b)
        if la != lb and RANK[lb] >= RANK[la]:
            bad.append((a, b))
    return bad


def test_every_module_belongs_to_a_layer():
    assert {layer_of(m) for m in modules_of(PACKAGE)} <= set(RANK)


def test_imports_only_point_down_the_layers():
    bad = upward_imports(import_graph(modules_of(PACKAGE)))
    assert not bad, "imports up the layer order: " + "; ".join(f"{a} → {b}" for a, b in bad)


def test_the_layer_check_sees_an_upward_and_a_sideways_import():
    g = nx.DiGraph([("coop_marl.sim.world", "coop_marl.task.scenario"), ("coop_marl.views.records", "coop_marl.control.policy"),
                    ("coop_marl.env", "coop_marl.sim.world"), ("coop_marl.control.terms.base", "coop_marl.control.solver")])
    assert upward_imports(g) == [("coop_marl.sim.world", "coop_marl.task.scenario"),
                                 ("coop_marl.views.records", "coop_marl.control.policy")]


def test_the_flat_tree_paths_are_gone():
    import importlib

    for old in ("coop_marl.terms", "coop_marl.training", "coop_marl.wrappers", "coop_marl.learning.training"):
        with pytest.raises(ModuleNotFoundError):
            importlib.import_module(old)


def test_the_tests_mirror_the_layers():
    """One folder of tests per layer package that has tests; the root holds the cross-cutting ones."""
    tests = Path(__file__).resolve().parent
    folders = {p.name for p in tests.iterdir() if p.is_dir() and not p.name.startswith(("_", "."))}
    assert folders <= set(RANK), f"test folders that are no layer: {sorted(folders - set(RANK))}"
    for folder in folders:
        assert any((tests / folder).glob("test_*.py")), folder


def test_the_env_class_stays_an_adapter_under_350_lines():
    """``CoopArmsEnv`` maps names to rows and builds the step's dicts; the work is below it (the
    system, the action checks and infos of ``views.actions``, the observation's assembly)."""
    tree = ast.parse((PACKAGE / "env.py").read_text(encoding="utf-8"))
    (cls,) = [n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "CoopArmsEnv"]
    assert cls.end_lineno - cls.lineno + 1 < 350, cls.end_lineno - cls.lineno + 1


def private_reaches(source: str) -> list[tuple[int, str]]:
    """(line, expression) of every read or write of another object's underscore attribute
    (``x._name`` with ``x`` not ``self``, ``cls`` or ``super()``) and of every ``from m import
    _name``: what one part takes of another's insides instead of its public methods. Dunder names
    (``__class__``) are Python's, not a part's."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            v = node.value
            if isinstance(v, ast.Name) and v.id in ("self", "cls"):
                continue
            if isinstance(v, ast.Call) and isinstance(v.func, ast.Name) and v.func.id == "super":
                continue
            out.append((node.lineno, ast.unparse(node)))
        elif isinstance(node, ast.ImportFrom):
            for alias in node.names:
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    out.append((node.lineno, f"from {'.' * node.level}{node.module or ''} import {alias.name}"))
    return out


def test_the_private_reach_finder_sees_reads_writes_and_imports():
    source = ("from .m import _hidden, shown\n"
              "class A:\n"
              "    def f(self, other):\n"
              "        self._mine = 1\n"
              "        other._theirs = 2\n"
              "        return other.world._q, super()._base(), type(self).__name__\n")
    assert private_reaches(source) == [(1, "from .m import _hidden"), (5, "other._theirs"), (6, "other.world._q")]


#: the reaches into other libraries' objects that have no public name for what is read, with why
THIRD_PARTY = {
    ("coop_marl.sim.world.bullet", "c._client"): "pybullet_utils' BulletClient keeps its PyBullet id only there",
    ("coop_marl.learning.train", "torch.distributions.Distribution._validate_args"):
        "torch has a setter of the default (set_default_validate_args) but no getter",
}


def test_parts_talk_through_public_methods():
    """No module of the package reads or writes another object's underscore attributes, or imports
    another module's private names: a part that needs another's state asks its public methods.
    The only exceptions are :data:`THIRD_PARTY`'s, each still needed (else it is struck off)."""
    found, allowed = [], set()
    for name, path in sorted(modules_of(PACKAGE).items()):
        for line, expr in private_reaches(path.read_text(encoding="utf-8")):
            if (name, expr) in THIRD_PARTY:
                allowed.add((name, expr))
            else:
                found.append(f"{name}:{line}: {expr}")
    assert not found, "private reaches across parts:\n" + "\n".join(found)
    assert allowed == set(THIRD_PARTY), f"exceptions no longer needed: {set(THIRD_PARTY) - allowed}"
