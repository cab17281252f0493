#!/usr/bin/env bash
# Regenerate the committed results of the reference problems, each by `ocp-dance compare` (both
# methods, both MuJoCo modes, the robustness suite with the stabilizer, compare.md/json, zmp.png,
# trajectories.png, timeline.png) into results/NAME:
#   default (the synthetic dancer on Talos), g1 (on the Unitree G1), icub (on iCub, whose robot file
#   `ocp-dance robot init` drafted), and the real captures in the
#   paper's class, cmu_charleston, cmu_walk, mct_dance, cmu_modern_dance, when their files are
#   found (../shared/mocap beside the repository; skipped with a note otherwise).
# One problem at a time: the OCP uses both cores. What is committed: see results/.gitignore.
# STRESS_TRIALS (default 20) is passed to compare's --stress-trials: 20 trials of the six
# conditions on both motions of a 38 s dance are about an hour of CPU per problem.
#
#   scripts/make_results.sh                       # every problem
#   scripts/make_results.sh g1                    # only problems/g1.toml
#   STRESS_TRIALS=4 scripts/make_results.sh default
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
OCP_DANCE="${OCP_DANCE:-ocp-dance}"
STRESS_TRIALS="${STRESS_TRIALS:-20}"
problems=("$@")
if [ ${#problems[@]} -eq 0 ]; then
  problems=(default g1 icub)
  for name in cmu_charleston cmu_walk mct_dance cmu_modern_dance; do
    capture=$(sed -n 's/^capture *= *"\(.*\)".*/\1/p' "problems/$name.toml")
    if [ -f "problems/$capture" ]; then
      problems+=("$name")
    else
      echo "make_results: $name skipped: its capture problems/$capture is not here" >&2
    fi
  done
fi
for name in "${problems[@]}"; do
  [ -f "problems/$name.toml" ] || { echo "make_results: no problems/$name.toml" >&2; exit 2; }
  rm -rf -- "results/$name"  # no stale file of an earlier run survives (e.g. a solved OCP's tasks)
  $OCP_DANCE compare "problems/$name.toml" --out "results/$name" --stress-trials "$STRESS_TRIALS"
  if [ "$name" = g1 ]; then  # the committed export: the default dance on G1, as motion-tracking CSV
    $OCP_DANCE export results/g1/ocp/motion.npz --format csv --out results/g1/default_dance_g1.csv --fps 30
  fi
done
