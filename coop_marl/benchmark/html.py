"""The leaderboard as one self-contained page, ``index.html``: the aggregate tables and figures,
every scenario's description, conditions, table and plots, the learned policies' provenance.

The page needs no network and no other file: the plots are embedded as PNG data, the styles
and the script are inline. Every table sorts by a column when its header is clicked (numbers
by value, "–" last); ``index.html#sort=<table id>:<column>`` opens a table sorted by that column
(a negative column sorts descending), which is how the tests drive it in a headless browser.
"""

from __future__ import annotations

import base64
import html
import re
from pathlib import Path

from ..task.scenario import load_scenario

__all__ = ["markdown_tables", "write_html"]

STYLE = """
body{font:14px/1.45 system-ui,sans-serif;margin:24px auto;max-width:1400px;padding:0 16px;color:#222}
h1{font-size:24px}h2{font-size:19px;margin-top:32px;border-bottom:1px solid #ddd}h3{font-size:16px}
table{border-collapse:collapse;margin:8px 0 16px;font-size:12.5px}
th,td{border:1px solid #ddd;padding:3px 6px;text-align:right;vertical-align:top}
th{font-weight:600;min-width:3em}td .ci{display:block;color:#666;font-size:11px}
.wide{max-width:100%;overflow-x:auto}
th{background:#f3f3f3;cursor:pointer;user-select:none}th.sorted-asc::after{content:" \\25B2"}th.sorted-desc::after{content:" \\25BC"}
td:nth-child(-n+3),th:nth-child(-n+3){text-align:left}
img{max-width:100%;border:1px solid #eee}.note{color:#555;font-size:12.5px}.tags span{background:#eef;padding:1px 6px;margin-right:4px;border-radius:3px}
nav a{margin-right:10px}
"""

SCRIPT = r"""
(function () {
  function key(cell) {
    var t = cell.textContent.trim();
    if (t === "–" || t === "" || t.indexOf("failed") === 0) return null;
    if (t === "∞") return Infinity;
    if (t === "-∞") return -Infinity;
    var m = t.match(/^-?[0-9.]+(e[-+]?[0-9]+)?%?/i);
    return m ? parseFloat(m[0]) : t.toLowerCase();
  }
  function sortTable(table, col, descending) {
    var body = table.tBodies[0], rows = Array.prototype.slice.call(body.rows);
    rows.sort(function (a, b) {
      var x = key(a.cells[col]), y = key(b.cells[col]);
      if (x === null && y === null) return 0;
      if (x === null) return 1;
      if (y === null) return -1;
      var c = (typeof x === typeof y) ? (x < y ? -1 : x > y ? 1 : 0) : (typeof x === "number" ? -1 : 1);
      return descending ? -c : c;
    });
    rows.forEach(function (r) { body.appendChild(r); });
    Array.prototype.forEach.call(table.tHead.rows[0].cells, function (th, k) {
      th.classList.remove("sorted-asc", "sorted-desc");
      if (k === col) th.classList.add(descending ? "sorted-desc" : "sorted-asc");
    });
    table.setAttribute("data-sorted", col + (descending ? ":desc" : ":asc"));
  }
  var tables = document.querySelectorAll("table.sortable");
  Array.prototype.forEach.call(tables, function (table) {
    Array.prototype.forEach.call(table.tHead.rows[0].cells, function (th, k) {
      th.addEventListener("click", function () {
        sortTable(table, k, th.classList.contains("sorted-asc"));
      });
    });
  });
  var m = location.hash.match(/sort=([\w-]+):(-?\d+)/);
  if (m) {
    var t = document.getElementById(m[1]), col = parseInt(m[2], 10);
    if (!t) throw new Error("no table " + m[1] + " to sort");
    sortTable(t, Math.abs(col), col < 0 || m[2].charAt(0) === "-");
  }
  var widest = 0;
  Array.prototype.forEach.call(tables, function (t) { widest = Math.max(widest, t.scrollWidth); });
  document.body.setAttribute("data-widest", String(widest));
  document.body.setAttribute("data-ready", String(tables.length));
})();
"""


def markdown_tables(text: str) -> list[tuple[str, list[str], list[list[str]]]]:
    """Every table of a Markdown text with the heading above it: (heading, header cells, rows)."""
    out, heading, lines = [], "", text.splitlines()
    k = 0
    while k < len(lines):
        line = lines[k]
        if line.startswith("#"):
            heading = line.lstrip("#").strip()
        if line.startswith("|") and k + 1 < len(lines) and re.match(r"^\|[-:|\s]+\|$", lines[k + 1]):
            head = _cells(line)
            rows, k = [], k + 2
            while k < len(lines) and lines[k].startswith("|"):
                rows.append(_cells(lines[k]))
                k += 1
            out.append((heading, head, rows))
            continue
        k += 1
    return out


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _cell(text: str) -> str:
    """A cell's text, its interval (``12.8 [10.2, 15.4]``) on a line of its own in small print:
    the columns of a wide table narrow to their values, not to value and interval side by side."""
    value, sep, ci = text.partition(" [")
    if not sep or not ci.endswith("]") or not value:
        return html.escape(text)
    return f'{html.escape(value)} <span class="ci">[{html.escape(ci)}</span>'


def _table(table_id: str, head: list[str], rows: list[list[str]]) -> str:
    """A sortable table in a box that scrolls sideways should it still be wider than the page."""
    th = "".join(f"<th>{html.escape(h)}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td>{_cell(c)}</td>" for c in row) + "</tr>" for row in rows)
    return f'<div class="wide"><table class="sortable" id="{table_id}"><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table></div>'


def _image(path: Path, alt: str) -> str:
    if not path.is_file():
        return ""
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<p><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}"></p>'


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "table"


def _statistics(out: Path, text: str, tables: list) -> list[str]:
    """The page's sections of the board's statistics from its Markdown ``text`` and ``tables``:
    aggregates (or why there are none), success, headroom, generalisation, learned rows against
    their base, divergence and the training envelope."""
    parts: list[str] = []
    aggregates = [t for t in tables if t[1][:3] == ["rank", "policy", "IQM"]]
    note = next((line.removeprefix("None. ") for line in text.splitlines()
                 if line.removeprefix("None. ").startswith("No normalised score")), "")
    if note:  # a board without the score's anchors somewhere says so where the aggregates stand
        parts.append("<h2 id=\"aggregates\">Aggregates over scenarios and seeds</h2>" if not aggregates else "")
        parts.append(f'<p class="anchors">{html.escape(note)}</p>')
    if aggregates:
        parts.append("<h2 id=\"aggregates\">Aggregates over scenarios and seeds</h2>")
        parts.append('<p class="note">Normalised scores: 0 = zero, 100 = qp_observer, on each scenario\'s mean error in log '
                     "scale; IQM, optimality gap, mean and P(improvement over qp_observer) with 95% stratified-bootstrap "
                     "intervals (rliable). Click a column to sort.</p>")
        for heading, head, rows in aggregates:
            parts += [f"<h3>{html.escape(heading)}</h3>", _table(_slug("aggregate-" + heading), head, rows)]
        parts += [_image(out / "plots" / "aggregates.png", "aggregate statistics"), _image(out / "plots" / "profiles.png", "performance profiles")]
    success = [t for t in tables if t[0].startswith("Success — ")]
    if success:
        parts.append("<h2 id=\"success\">Success</h2>")
        parts.append('<p class="note">The share of each row\'s episodes that succeed (every arm within the scenario\'s success '
                     "tolerance over the episode's last success window, no limit broken, nothing closer than d_safe) with its "
                     "95% Wilson interval; a row succeeding on at least 95% of them solves the group.</p>")
        solved = {line.split(": solved by ")[0]: line for line in text.splitlines() if ": solved by " in line}
        for heading, head, rows in success:
            group = heading.removeprefix("Success — ")
            parts += [f"<h3>{html.escape(heading)}</h3>", _table(_slug(heading), head, rows)]
            if group in solved:
                parts.append(f'<p class="solved">{html.escape(solved[group])}</p>')
    room = [t for t in tables if t[0] == "Headroom"]
    if room:
        parts.append("<h2 id=\"headroom\">Headroom</h2>")
        parts.append('<p class="note">The privileged row\'s IQM − the best other row\'s IQM per group, with its 95% '
                     "stratified-bootstrap interval: what a policy could still gain there.</p>")
        parts.append(_table("headroom", room[0][1], room[0][2]))
    gaps = [t for t in tables if t[0].startswith("Generalisation")]
    if gaps:
        parts.append("<h2 id=\"generalisation\">Generalisation: the train sample against the test split</h2>")
        parts.append('<p class="note">IQM of the score on a sample of each family\'s train split and on its published test '
                     "split; the gap train − test with its 95% stratified-bootstrap interval.</p>")
        for heading, head, rows in gaps:
            parts += [f"<h3>{html.escape(heading)}</h3>", _table(_slug(heading), head, rows)]
    against = [t for t in tables if t[0].startswith("Against the base")]
    if against:
        parts.append("<h2 id=\"versus-base\">Learned rows against their base on the test splits</h2>")
        for heading, head, rows in against:
            parts += [f"<h3>{html.escape(heading)}</h3>", _table(_slug(heading), head, rows)]
    diverging = [t for t in tables if t[0].startswith("Divergence — ") or t[0] == "Diverging episodes"]
    if diverging:
        parts.append("<h2 id=\"divergence\">Divergence</h2>")
        rule = next((line for line in text.splitlines() if line.startswith("Each learned row's episode against its base's")), "")
        parts.append(f'<p class="note">{html.escape(rule)}</p>')
        for heading, head, rows in diverging:
            parts += [f"<h3>{html.escape(heading)}</h3>", _table(_slug(heading), head, rows)]
        if not any(h == "Diverging episodes" for h, _, _ in diverging):
            parts.append('<p class="solved">No episode diverges from its base\'s.</p>')
    outside = [t for t in tables if t[0].startswith("Outside the training envelope")]
    if outside:
        parts.append("<h2 id=\"envelope\">Outside the training envelope</h2>")
        parts.append(_table("envelope", outside[0][1], outside[0][2]))
    return parts


def _provenance(provenance: list[dict]) -> list[str]:
    """The page's section of the learned rows' provenance (what each checkpoint records)."""
    if not provenance:
        return []

    def told(p, key):  # what the checkpoint does not record: "?"
        return "?" if p.get(key) is None else str(p[key])

    head = ["policy", "checkpoint", "algorithm", "robot", "trained on", "seed", "agent-steps", "hyper-parameters", "package"]
    rows = [[p["row"], p["checkpoint"], told(p, "algorithm"), told(p, "robot"), ", ".join(p.get("trained_on") or []) or "?",
             told(p, "seed"), told(p, "agent_steps"), f"v{told(p, 'hyperparams_version')}", told(p, "package_version")]
            for p in provenance]
    return ["<h2 id=\"provenance\">Learned policies: provenance</h2>", _table("provenance", head, rows)]


def write_html(out: Path, scenarios: list[str], meta: dict, extra_images: list[tuple[str, Path]] = ()) -> Path:
    """``out/index.html`` from the board's ``leaderboard.md`` and ``plots/`` in ``out``, with the
    run's ``meta`` (command, versions, the learned rows' provenance) and ``extra_images``
    ((caption, PNG path): e.g. the learning curves). Returns the page's path."""
    from .report import network_conditions, plot_stem, scenario_label

    text = (out / "leaderboard.md").read_text(encoding="utf-8")
    tables = markdown_tables(text)
    intro = next((line for line in text.splitlines() if line.startswith("Mean over")), "")
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             f"<title>coop_marl leaderboard</title><style>{STYLE}</style></head><body>",
             "<h1>coop_marl leaderboard</h1>", f"<p>{html.escape(intro)}</p>"]
    cmd = meta.get("command", {})
    parts.append(f'<p class="note">coop_marl {html.escape(str(meta.get("package_version", "?")))}, revision '
                 f'{html.escape(str(meta.get("git_revision") or "unknown"))}; seeds {html.escape(str(cmd.get("seeds")))}; '
                 f'{html.escape(str(meta.get("machine", {}).get("platform", "")))}.</p>')
    names = [scenario_label(sc) for sc in scenarios]
    parts.append("<nav>" + "".join(f'<a href="#{_slug("scenario-" + n)}">{html.escape(n)}</a>' for n in names) + "</nav>")
    parts += _statistics(out, text, tables)
    parts += ["<h2 id=\"summary\">Final error across scenarios</h2>", _image(out / "plots" / "summary.png", "final error across scenarios")]
    by_heading = {h: (head, rows) for h, head, rows in tables}
    cap = (meta.get("command") or {}).get("max_cycles")  # the board's cap on every episode, if any
    for sc, name in zip(scenarios, names):
        s = load_scenario(sc)
        parts.append(f'<h2 id="{_slug("scenario-" + name)}">{html.escape(name)}</h2>')
        if s.description:
            parts.append(f"<p>{html.escape(s.description)}</p>")
        parts.append('<p class="tags">' + "".join(f"<span>{html.escape(t)}</span>" for t in s.tags) +
                     f" {html.escape(s.robot)}, {s.num_arms} arms, {min(s.max_cycles, cap or s.max_cycles)} steps of {s.dt:g} s"
                     f"{' (capped)' if cap and cap < s.max_cycles else ''}, {s.physics} physics</p>")
        parts.append(f"<p>{html.escape(network_conditions(sc, cap))}</p>")
        if name in by_heading:
            head, rows = by_heading[name]
            parts.append(_table(_slug("scenario-table-" + name), head, rows))
        parts += [_image(out / "plots" / f"{plot_stem(name)}.png", f"{name}: error and manipulability"),
                  _image(out / "plots" / f"{plot_stem(name)}_pareto.png", f"{name}: error against load")]
    transfer = [t for t in tables if t[0].startswith("Transfer")]
    if transfer:
        parts.append("<h2 id=\"transfer\">Transfer: learned policies on scenarios they were not trained on</h2>")
        parts.append(_table("transfer", transfer[0][1], transfer[0][2]))
    parts += _provenance(meta.get("provenance") or [])
    for caption, path in extra_images:
        parts += [f"<h2>{html.escape(caption)}</h2>", _image(Path(path), caption)]
    parts += [f"<script>{SCRIPT}</script>", "</body></html>"]
    page = out / "index.html"
    page.write_text("\n".join(parts), encoding="utf-8")
    return page
