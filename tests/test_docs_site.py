"""The docs site: Sphinx with MyST and furo over ``docs/``, built warning-free (``-W``), every page
reachable from the index and from every page's navigation, opened in headless Chromium without a
console error."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
pytestmark = pytest.mark.slow  # (the build and a browser per page: CI's slow stage runs them)
HREF = re.compile(r'href="([\w./-]+?\.html)(?:#[^"]*)?"')


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    for module in ("sphinx", "myst_parser", "furo"):
        pytest.importorskip(module)
    out = tmp_path_factory.mktemp("site")
    done = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", str(DOCS), str(out)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-4000:]  # -W: any warning fails the build
    return out


def _pages() -> set[str]:
    return {p.stem for p in DOCS.glob("*.md")}


def _links(page: Path, root: Path) -> set[str]:
    """The site's pages ``page`` links to (relative hrefs, anchors dropped)."""
    found = set()
    for href in HREF.findall(page.read_text(encoding="utf-8")):
        target = (page.parent / href).resolve()
        if target.is_file() and root.resolve() in target.parents:
            found.add(target.relative_to(root.resolve()).with_suffix("").as_posix())
    return found


def test_every_doc_page_is_built_and_reached_from_the_index(site):
    assert {p.stem for p in site.glob("*.html")} >= _pages()
    reached, todo = set(), ["index"]
    while todo:  # every link followed from the index
        page = todo.pop()
        if page in reached:
            continue
        reached.add(page)
        todo += sorted(_links(site / f"{page}.html", site) - reached)
    assert _pages() <= reached, sorted(_pages() - reached)
    for page in _pages():  # and every page's own navigation names every page
        assert _links(site / f"{page}.html", site) >= _pages() - {page}, page


def test_the_api_page_has_the_docstrings_of_the_entry_points(site):
    text = (site / "api.html").read_text(encoding="utf-8")
    for name in ("coop_marl.parallel_env", "coop_marl.vector_env", "coop_marl.policies.make", "coop_marl.task.scenario.load_scenario",
                 "coop_marl.learning.learned.save_policy", "coop_marl.benchmark.leaderboard.run_leaderboard"):
        assert f'id="{name}"' in text, name
    assert "K = <code" in text or "num_envs" in text  # a docstring's body, not only its signature


def _chromium() -> str:
    path = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    if path is None:
        pytest.skip("no headless browser here: .ci/run installs Debian's chromium (apt-get install -y chromium)")
    return path


def test_every_page_opens_in_a_headless_browser_without_a_console_error(site):
    browser = _chromium()
    for page in sorted(_pages()):
        done = subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--enable-logging=stderr", "--v=0",
                               "--virtual-time-budget=3000", "--dump-dom", (site / f"{page}.html").as_uri()],
                              capture_output=True, text=True, timeout=120)
        console = [line for line in done.stderr.splitlines() if ":CONSOLE" in line]
        assert console == [], (page, console)
        assert 'class="sidebar-tree"' in done.stdout and "<h1>" in done.stdout, page  # furo rendered its navigation
