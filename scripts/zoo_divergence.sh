#!/usr/bin/env bash
# The model zoo's learned rows checked against the divergence record (docs/leaderboard.md,
# "Divergence") on every bundled family's test split, each beside its base: residual_ppo on qp,
# residual_ppo_observer and residual_mappo_observer on qp_observer, gate_mappo on qp_event (the
# zoo has it for the iiwa only: the Panda's draws skip it; a board of Panda draws alone leaves it off). zero and qp_observer anchor the score.
# ppo is trained from scratch and has no base to be checked against: it is left off.
#   bash scripts/zoo_divergence.sh [OUT] [MAX_CYCLES] [SCENARIOS...]
# OUT defaults to results/zoo_divergence; MAX_CYCLES to each scenario's own length ("" for it);
# SCENARIOS to the three test splits (e.g. "nominal:0 channel:0 faults:0" for a quick look).
# Exits 1 when any row diverges on any episode (the board's stdout names the rows), 0 otherwise.
# Resumable, episode by episode, as every board.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-results/zoo_divergence}
CAP=${2:-}
shift $(( $# < 2 ? $# : 2 ))
if [ $# -eq 0 ]; then set -- nominal:test channel:test faults:test; fi
# gate_mappo only where the zoo has it for some scenario's robot (a board of Panda draws alone refuses it)
GATE=$(python - "$@" <<'PY'
import sys
from coop_marl.benchmark.leaderboard import resolve_scenarios
from coop_marl.learning import zoo
from coop_marl.task.scenario import load_scenario
robots = {r for a, r in zoo.available() if a == "gate_mappo"}
print("gate_mappo" if any(load_scenario(s).robot in robots for s in resolve_scenarios(sys.argv[1:], False)) else "")
PY
)
LOG=$(mktemp)
trap 'rm -f "$LOG"' EXIT
coop-marl leaderboard --out "$OUT" --jobs 2 --seeds 0 1 2 3 4 --scenarios "$@" ${CAP:+--max-cycles "$CAP"} --no-progress \
    --policies zero qp qp_observer qp_event residual_ppo residual_ppo_observer residual_mappo_observer $GATE | tee "$LOG"
if grep -q '^divergence: ' "$LOG"; then exit 1; fi
