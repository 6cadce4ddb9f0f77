#!/usr/bin/env bash
# Reproduce the paper's questions Q1–Q5 (App. C configuration) and the README's results table.
# Long: several hours on 2 cores. Every step is a sweep, so rerunning the script resumes
# the cells that are already done instead of redoing them.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=.venv/bin
EPISODES=${EPISODES:-30}
SEEDS=${SEEDS:-"1 2 3 4 5"}
# Q1 (and Q3/Q4 at episode 0): the five strategies on the D0 model (Fig. 3)
$BIN/python experiments/fig3_strategies.py --out runs/fig3
# Q2: ModeRL solves the task (δ = 0.3), open loop as in the paper, and with MPC
$BIN/moderl-ocp sweep --seeds $SEEDS --delta 0.3 --episodes "$EPISODES" --out runs/q2-open
$BIN/moderl-ocp sweep --seeds $SEEDS --delta 0.3 --episodes "$EPISODES" --mpc --out runs/q2-mpc
$BIN/moderl-ocp sweep --seeds $SEEDS --delta 0.3 --episodes "$EPISODES" --mpc \
  --set beta_after_reached=0 --out runs/q2-mpc-exploit
$BIN/python experiments/compare_runs.py "open loop=runs/q2-open" "MPC=runs/q2-mpc" \
  "MPC, β = 0 once reached=runs/q2-mpc-exploit" --out runs/q2-compare
# Q3: the aleatoric ablation; Q4: the myopic ablation
$BIN/moderl-ocp sweep --seeds $SEEDS --delta 0.3 --strategy aleatoric myopic --episodes "$EPISODES" --out runs/q3q4
# Q5: the constraint-level ablation, plus a δ schedule from 0.4 (×0.75 every 10 episodes)
$BIN/moderl-ocp sweep --seeds $SEEDS --delta 0.1 0.2 0.3 0.4 0.5 --episodes "$EPISODES" --out runs/q5-delta
$BIN/moderl-ocp sweep --seeds $SEEDS --delta 0.4 --set delta_rate=0.75 --episodes "$EPISODES" --mpc \
  --out runs/q5-schedule-mpc
$BIN/moderl-ocp sweep --seeds $SEEDS --delta 0.3 --set delta_rate=0.5 --episodes "$EPISODES" --mpc \
  --out runs/q5-schedule05-mpc
