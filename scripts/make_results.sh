#!/usr/bin/env bash
# Regenerate the committed results of the reference problems: results/default (the synthetic
# dancer on Talos) and results/g1 (on the Unitree G1), each by `ocp-dance compare` (both
# methods, both MuJoCo modes, compare.md/json, zmp.png, trajectories.png, timeline.png).
# One problem at a time: the OCP uses both cores. What is committed: see results/.gitignore.
#
#   scripts/make_results.sh            # both problems
#   scripts/make_results.sh g1         # only problems/g1.toml
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
OCP_DANCE="${OCP_DANCE:-ocp-dance}"
problems=("$@")
[ ${#problems[@]} -gt 0 ] || problems=(default g1)
for name in "${problems[@]}"; do
  [ -f "problems/$name.toml" ] || { echo "make_results: no problems/$name.toml" >&2; exit 2; }
  rm -rf -- "results/$name"  # no stale file of an earlier run survives (e.g. a solved OCP's tasks)
  $OCP_DANCE compare "problems/$name.toml" --out "results/$name"
done
