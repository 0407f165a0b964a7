#!/usr/bin/env bash
# Regenerate everything in results/ from problems/.
set -euo pipefail
cd "$(dirname "$0")/.."
fishocp simulate problems/paper_fig3_identified.yaml
python scripts/camera.py results/paper_fig3_identified --out problems/tracks/fig3_experiment.csv
fishocp simulate problems/paper_fig3.yaml --figures png,pdf \
    --track problems/tracks/fig3_experiment.csv --track results/paper_fig3_identified/path.csv
fishocp inverse problems/paper_inverse.yaml
for p in circle line tight_circle paper_inverse corner figure_eight tank_wall s_curve fast_circle; do fishocp solve "problems/$p.yaml" || true; done
for d in results/*/; do [ -f "$d/summary.json" ] && fishocp report "$d" > /dev/null; done
# studies on a LocalCluster of 2 workers (README "Studies"); report.md is not written for them;
# a robust folder keeps its study: the old ones go first, their plans were solved again
rm -rf results/circle-robust results/tank_wall-robust results/tank_wall_identified-robust
fishocp robust results/circle --vary fish.C_D=2.074,2.44
# the closed loop (README "Closing the loop"): the paper's fish, then 16 true fish within 20 %
rm -rf results/circle-closed-loop results/circle-closed-loop-study
fishocp closed-loop results/circle --fish fish.C_D=2.074 || true
fishocp closed-loop results/circle --sample fish.C_D=1.952:2.928 --sample fish.C_L=2.728:4.092 \
    --sample fish.K_D=0.00052:0.00078 --samples 16
for p in envelope envelope_free; do
  fishocp sweep "problems/$p.yaml" --vary path.radius=0.05:0.55:11 --vary path.speed=0.01:0.04:7
done
# the experiment loop (README "The experiment loop"); tank_wall_identified.yaml holds the fish:
# block of results/tank_wall_run-identify/identified.yaml
python scripts/tank_run.py results/tank_wall --fish C_D=2.074 --out problems/tracks/tank_wall_run.csv
fishocp identify problems/tracks/tank_wall_run.csv --tail results/tank_wall/servo.csv --estimate C_D
fishocp solve problems/tank_wall_identified.yaml
fishocp robust results/tank_wall --vary fish.C_D=2.074
fishocp robust results/tank_wall_identified --vary fish.C_D=2.074
