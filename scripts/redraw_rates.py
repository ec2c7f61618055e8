"""Collection on a family's train split with each copy's next draw made in the world it had
(the default: ``World.relayout``) against a world built anew for every draw, in one sitting: the
vector env in residual mode with zero actions on ``channel:train@iiwa``, 8 copies, timed in
alternating blocks (``coop_marl.benchmark.bench.interleaved_rates``). The second loop has the
engine build anew by handing ``reusing`` no world (the detached one is closed at once).

    python scripts/redraw_rates.py               # some 1 minute here
    python scripts/redraw_rates.py --steps 200   # a quick look
"""

from __future__ import annotations

import argparse
import contextlib
import json

import numpy as np

import coop_marl
import coop_marl.engine as engine
from coop_marl.benchmark.bench import interleaved_rates


@contextlib.contextmanager
def _build_anew(world):
    if world is not None:
        world.close()
    yield


def main(steps: int, split: str, copies: int) -> dict:
    vecs = {name: coop_marl.vector_env(split, copies, "residual", base="qp_observer", seed=0) for name in ("moved", "built")}
    for vec in vecs.values():
        vec.reset()
    reuse = engine.reusing

    def step(name):
        vec = vecs[name]
        zeros = np.zeros((vec.num_envs, *vec.action_space.shape), dtype=np.float32)
        if name == "built":
            engine.reusing = _build_anew
        try:
            vec.step(zeros)
        finally:
            engine.reusing = reuse

    # (the same seed: both see the same draws in the same order)
    loops = {name: (lambda name=name: step(name), vec.num_envs, max(1, steps // 5)) for name, vec in vecs.items()}
    rates = interleaved_rates(loops, 5)
    for vec in vecs.values():
        vec.close()
    return {"split": split, "copies": copies, "moved_agent_steps_per_s": rates["moved"],
            "built_agent_steps_per_s": rates["built"], "ratio": rates["moved"] / rates["built"]}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="vector steps of each loop in all its blocks")
    parser.add_argument("--split", default="channel:train@iiwa")
    parser.add_argument("--copies", type=int, default=8)
    args = parser.parse_args()
    print(json.dumps(main(args.steps, args.split, args.copies), indent=1))
