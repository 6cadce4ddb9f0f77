#!/usr/bin/env bash
# Reproduce the paper's questions Q1–Q5 (App. C configuration). Long: hours on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=.venv/bin
EPISODES=${EPISODES:-20}
# Q1 (and Q3/Q4 at episode 0): greedy with and without the constraint, Fig. 3
$BIN/python experiments/fig3_strategies.py --out runs/fig3
# Q2: ModeRL solves the task (δ = 0.3), open loop as in the paper, and with MPC
$BIN/moderl-ocp run --strategy moderl --delta 0.3 --episodes "$EPISODES" --seed 1 --out runs/q2-moderl
$BIN/moderl-ocp run --strategy moderl --delta 0.3 --episodes "$EPISODES" --seed 1 --mpc --out runs/q2-moderl-mpc
# Q3: the aleatoric ablation; Q4: the myopic ablation
$BIN/moderl-ocp run --strategy aleatoric --delta 0.3 --episodes "$EPISODES" --seed 1 --out runs/q3-aleatoric
$BIN/moderl-ocp run --strategy myopic --delta 0.3 --episodes "$EPISODES" --seed 1 --out runs/q4-myopic
# Q5: constraint-level ablation over 5 seeds, plus a δ schedule from 0.4
$BIN/moderl-ocp sweep --seeds 1 2 3 4 5 --delta 0.1 0.2 0.3 0.4 0.5 --episodes "$EPISODES" --out runs/q5-sweep
for s in 1 2 3 4 5; do
  $BIN/moderl-ocp run --strategy moderl --delta 0.4 --delta-schedule 0.5 --episodes "$EPISODES" --seed "$s" \
    --out "runs/q5-schedule/s$s"
done
