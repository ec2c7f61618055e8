"""Keep a seeded random sample of a cosmic-ray session's mutants (delete the others).

    python mutation/sample.py mutation/session.sqlite 100 [seed]

A full run of every configured module takes hours here; a uniform sample of the mutants gives
an unbiased estimate of the score (cosmic-ray orders its jobs by operator, so the first N are
not a sample).
"""

from __future__ import annotations

import random
import sqlite3
import sys


def main(path: str, keep: int, seed: int = 0) -> None:
    db = sqlite3.connect(path)
    jobs = sorted(r[0] for r in db.execute("select job_id from work_items"))
    chosen = set(random.Random(seed).sample(jobs, min(keep, len(jobs))))
    drop = [(j,) for j in jobs if j not in chosen]
    for table in ("work_results", "mutation_specs", "work_items"):
        db.executemany(f"delete from {table} where job_id = ?", drop)
    db.commit()
    print(f"{path}: kept {len(chosen)} of {len(jobs)} mutants (seed {seed})")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]) if len(sys.argv) > 3 else 0)
