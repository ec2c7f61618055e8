"""PPO from scratch, projected: the same training as ``residual_ppo.py`` with no QP under it
(u = Π(a⊙θ̇_max)), the same safety projection, the same budget.

    python baselines/ppo.py --scenario mismatch4 --total-steps 200000 --out runs
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from residual_ppo import Args, parse, train  # noqa: E402

if __name__ == "__main__":
    a = parse(defaults=Args(mode="scratch", log_std_init=-0.5))
    run = train(a)
    print(json.dumps({k: v for k, v in json.loads((run / "config.json").read_text()).items() if k != "args"}, indent=1))
    print(f"checkpoint: {run}")
