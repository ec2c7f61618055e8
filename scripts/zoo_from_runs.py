"""Copy trained runs' data-only checkpoints into the model zoo (``coop_marl/zoo/``).

    python scripts/zoo_from_runs.py runs/zoo/residual_ppo_ring4+star6+grid9+obstacles6+mismatch4_s0 ...

Each run folder's ``policy.json`` and ``policy.safetensors`` go to
``coop_marl/zoo/<algorithm>-<robot>/`` (replacing what was there); nothing else is copied.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from coop_marl.learning import checkpoint
from coop_marl.learning.zoo import ZOO_DIR


def main(runs: list[str]) -> None:
    for run in map(Path, runs):
        ckpt = checkpoint.read(run)  # validated: only a readable checkpoint enters the zoo
        prov = ckpt.meta["provenance"]
        target = ZOO_DIR / f"{prov['algorithm']}-{ckpt.meta['robot']}"
        target.mkdir(parents=True, exist_ok=True)
        for name in (checkpoint.META_FILE, checkpoint.WEIGHTS_FILE):
            shutil.copyfile(run / name, target / name)
        print(f"{run} -> {target} ({prov['agent_steps']} agent-steps on {', '.join(prov['trained_on'])})")
    sizes = sum(f.stat().st_size for f in ZOO_DIR.rglob("*") if f.is_file())
    print(f"zoo: {len(list(ZOO_DIR.glob('*/policy.json')))} checkpoints, {sizes / 1e6:.2f} MB")


if __name__ == "__main__":
    main(sys.argv[1:])
