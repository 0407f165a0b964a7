#!/usr/bin/env bash
# Regenerate everything in results/ from problems/.
set -euo pipefail
cd "$(dirname "$0")/.."
for p in paper_fig3 paper_fig3_identified; do fishocp simulate "problems/$p.yaml"; done
fishocp inverse problems/paper_inverse.yaml
for p in circle line tight_circle paper_inverse corner figure_eight; do fishocp solve "problems/$p.yaml" || true; done
for d in results/*/; do fishocp report "$d" > /dev/null; done
