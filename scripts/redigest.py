"""Rewrite the scenario digests recorded in checkpoints and run configs after a change of what
``Scenario.digest`` covers, refusing any file whose recorded digest does not match today's
scenario content under the old definition (a run on other content stays stale).

    python scripts/redigest.py coop_marl/zoo results/training --old-exclude source
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

from coop_marl import load_scenario


def old_digest(name: str, exclude: set[str]) -> str:
    data = {k: v for k, v in load_scenario(name).to_dict().items() if k not in exclude}
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folders", nargs="+", type=Path)
    parser.add_argument("--old-exclude", nargs="+", default=["source"], help="the fields the old digest left out")
    args = parser.parse_args()
    changed, stale = 0, []
    for folder in args.folders:
        for path in sorted([*folder.rglob("policy.json"), *folder.rglob("config.json")]):
            doc = json.loads(path.read_text(encoding="utf-8"))
            holder = doc.get("provenance", doc)
            if "scenario_digests" not in holder:
                continue
            names = holder.get("trained_on") or [holder["scenario"]]
            if holder["scenario_digests"] != [old_digest(n, set(args.old_exclude)) for n in names]:
                stale.append(str(path))
                continue
            holder["scenario_digests"] = [load_scenario(n).digest() for n in names]
            path.write_text(json.dumps(doc, indent=1), encoding="utf-8")
            changed += 1
    print(f"{changed} files rewritten; {len(stale)} left as they were (recorded on other content): {stale}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
