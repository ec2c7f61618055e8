"""PPO from scratch, projected: the same training as ``residual_ppo.py`` with no QP under it
(u = Π(a⊙θ̇_max)), the same safety projection.

    python baselines/ppo.py --scenario mismatch4 --total-steps 200000 --out runs

The same run as ``coop-marl train --algorithms ppo --scenarios mismatch4``.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from residual_ppo import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(algorithm="ppo"))
