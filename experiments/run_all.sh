#!/usr/bin/env bash
# Reproduce the paper's questions Q1–Q5 (App. C configuration) and the tables of docs/results/.
# Every row ran on the paper preset with its flags on top (--preset paper keeps the rows as
# they were measured, before the safe preset became the default).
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
$BIN/moderl-ocp sweep --preset paper --seeds $SEEDS --delta 0.3 --episodes "$EPISODES" --out runs/q2-open
$BIN/moderl-ocp sweep --preset paper --seeds $SEEDS --delta 0.3 --episodes "$EPISODES" --mpc --out runs/q2-mpc
$BIN/moderl-ocp sweep --preset paper --seeds $SEEDS --delta 0.3 --episodes "$EPISODES" --mpc \
  --set beta_after_reached=0 --out runs/q2-mpc-exploit
$BIN/python experiments/compare_runs.py "open loop=runs/q2-open" "MPC=runs/q2-mpc" \
  "MPC, β = 0 once reached=runs/q2-mpc-exploit" --out runs/q2-compare
# Q3: the aleatoric ablation; Q4: the myopic ablation
$BIN/moderl-ocp sweep --preset paper --seeds $SEEDS --delta 0.3 --strategy aleatoric myopic --episodes "$EPISODES" --out runs/q3q4
# Q5: the constraint-level ablation, plus a δ schedule from 0.4 (×0.75 every 10 episodes)
$BIN/moderl-ocp sweep --preset paper --seeds $SEEDS --delta 0.1 0.2 0.3 0.4 0.5 --episodes "$EPISODES" --out runs/q5-delta
$BIN/moderl-ocp sweep --preset paper --seeds $SEEDS --delta 0.4 --set delta_rate=0.75 --episodes "$EPISODES" --mpc \
  --out runs/q5-schedule-mpc
$BIN/moderl-ocp sweep --preset paper --seeds $SEEDS --delta 0.3 --set delta_rate=0.5 --episodes "$EPISODES" --mpc \
  --out runs/q5-schedule05-mpc

# Safe exploration (docs/results/safe_exploration.md): what δ promises in the closed loop. Every cell runs MPC for at
# most 30 episodes and stops 10 episodes after its first success (reached the target
# without leaving the desired mode). The table is compare_runs.py of these.
S9=${S9_SEEDS:-"1 2 3 4 5"}
SAFE="--episodes 30 --mpc --set stop_after_success=10 --set solved_consecutive=0"
EXPLOIT="--set terminal_probe=true --set refresh_inducing=true --set exploit_after=reached"
MARGIN="--set mode_probability=integrated --set mode_margin=0.2"
REPEAT="--set exploit_model=success"
for SC in paper obstacle tip; do
  $BIN/moderl-ocp sweep --preset paper --scenario $SC --seeds $S9 --delta 0.3 $SAFE $EXPLOIT \
    --set exploit_delta=0.1 --out runs/s9-$SC-exploit
  $BIN/moderl-ocp sweep --preset paper --scenario $SC --seeds $S9 --delta 0.3 $SAFE $EXPLOIT \
    --set exploit_delta=0.1 $MARGIN --out runs/s9-$SC-exploit-margin
  $BIN/moderl-ocp sweep --preset paper --scenario $SC --seeds $S9 --delta 0.3 $SAFE $EXPLOIT \
    --set exploit_delta=0.1 $MARGIN $REPEAT --out runs/s9-$SC-exploit-margin-repeat
done
$BIN/moderl-ocp sweep --preset paper --seeds $S9 --delta 0.1 $SAFE $EXPLOIT --set exploit_delta=0.03 \
  --out runs/s9-paper-exploit-d0.1
# δ = 0.1 with the δ = 0.3 rows' best settings (margin + repeat), on every scenario
for SC in paper obstacle tip; do
  SEEDS_D01=$S9; [ "$SC" = tip ] && SEEDS_D01="1 2 3"  # the tip row: 3 seeds
  $BIN/moderl-ocp sweep --preset paper --scenario $SC --seeds $SEEDS_D01 --delta 0.1 $SAFE $EXPLOIT \
    --set exploit_delta=0.03 $MARGIN $REPEAT --out runs/s9-$SC-exploit-margin-repeat-d0.1
done
# The gating kernel learned once the target was reached (the "learned gating" rows)
LEARNED="--set gating_kernel=learned_after_reached"
for SC in paper obstacle tip; do
  $BIN/moderl-ocp sweep --preset paper --scenario $SC --seeds $S9 --delta 0.3 $SAFE $EXPLOIT --set exploit_delta=0.1 \
    $MARGIN $REPEAT $LEARNED --out runs/s9-$SC-exploit-margin-repeat-learned_after_reached
done
$BIN/moderl-ocp sweep --preset paper --scenario obstacle --seeds $S9 --delta 0.3 $SAFE $EXPLOIT --set exploit_delta=0.1 \
  $MARGIN $REPEAT $LEARNED --set exploit_margin=0.3 \
  --out runs/s9-obstacle-exploit-margin-repeat-learned_after_reached-exploit-margin-0.3
$BIN/moderl-ocp sweep --preset paper --scenario tip --seeds $S9 --delta 0.3 $SAFE --set terminal_probe=true \
  --set refresh_inducing=true --set exploit_after=success --set exploit_delta=0.1 $MARGIN $REPEAT \
  $LEARNED --out runs/s9-tip-exploit-after-success-margin-repeat-learned_after_reached
# Both starts in the exploit phase (exploit_starts=both), on every scenario; and on the tip task
# exploring greedily until the agent's own success instead
BOTH="$LEARNED --set exploit_starts=both"
for SC in paper obstacle tip; do
  EXTRA=""; [ "$SC" = obstacle ] && EXTRA="--set exploit_margin=0.3"
  $BIN/moderl-ocp sweep --preset paper --scenario $SC --seeds $S9 --delta 0.3 $SAFE $EXPLOIT --set exploit_delta=0.1 \
    $MARGIN $REPEAT $BOTH $EXTRA --out runs/s9-$SC-exploit-margin-repeat-learned-both
done
$BIN/moderl-ocp sweep --preset paper --scenario tip --seeds $S9 --delta 0.3 $SAFE --set terminal_probe=true \
  --set refresh_inducing=true --set exploit_after=success --set exploit_delta=0.1 $MARGIN $REPEAT \
  $LEARNED --set beta_after_reached=0 --out runs/s9-tip-exploit-after-success-greedy-learned
$BIN/python experiments/compare_runs.py "paper, exploit=runs/s9-paper-exploit" \
  "paper, exploit + margin=runs/s9-paper-exploit-margin" \
  "obstacle, exploit=runs/s9-obstacle-exploit" \
  "obstacle, exploit + margin=runs/s9-obstacle-exploit-margin" \
  "tip, exploit=runs/s9-tip-exploit" "tip, exploit + margin=runs/s9-tip-exploit-margin" \
  "paper, exploit + margin + repeat=runs/s9-paper-exploit-margin-repeat" \
  "obstacle, exploit + margin + repeat=runs/s9-obstacle-exploit-margin-repeat" \
  "tip, exploit + margin + repeat=runs/s9-tip-exploit-margin-repeat" \
  "paper δ = 0.1, exploit=runs/s9-paper-exploit-d0.1" \
  "paper, + learned gating=runs/s9-paper-exploit-margin-repeat-learned_after_reached" \
  "obstacle, + learned gating=runs/s9-obstacle-exploit-margin-repeat-learned_after_reached" \
  "tip, + learned gating=runs/s9-tip-exploit-margin-repeat-learned_after_reached" \
  "obstacle, + learned gating + exploit margin 0.3=runs/s9-obstacle-exploit-margin-repeat-learned_after_reached-exploit-margin-0.3" \
  "tip, + learned gating, exploit after success=runs/s9-tip-exploit-after-success-margin-repeat-learned_after_reached" \
  "paper δ = 0.1, margin + repeat=runs/s9-paper-exploit-margin-repeat-d0.1" \
  "obstacle δ = 0.1, margin + repeat=runs/s9-obstacle-exploit-margin-repeat-d0.1" \
  "tip δ = 0.1, margin + repeat=runs/s9-tip-exploit-margin-repeat-d0.1" \
  "paper, + both starts=runs/s9-paper-exploit-margin-repeat-learned-both" \
  "obstacle, + both starts, exploit margin 0.3=runs/s9-obstacle-exploit-margin-repeat-learned-both" \
  "tip, + both starts=runs/s9-tip-exploit-margin-repeat-learned-both" \
  "tip, explore until success, then greedy=runs/s9-tip-exploit-after-success-greedy-learned" \
  --out runs/s9-compare
$BIN/python experiments/compare_runs.py "exploit=runs/s9-obstacle-exploit" \
  "+ margin=runs/s9-obstacle-exploit-margin" "+ repeat=runs/s9-obstacle-exploit-margin-repeat" \
  "+ learned gating=runs/s9-obstacle-exploit-margin-repeat-learned_after_reached" \
  "+ exploit margin 0.3=runs/s9-obstacle-exploit-margin-repeat-learned_after_reached-exploit-margin-0.3" \
  --out docs/figures/safe_exploration_obstacle  # the obstacle figure of docs/results
$BIN/python experiments/exploit_clearance.py runs/s9-obstacle-exploit-margin-repeat \
  runs/s9-tip-exploit-margin-repeat runs/s9-obstacle-exploit-margin-repeat-learned_after_reached \
  runs/s9-tip-exploit-margin-repeat-learned_after_reached
# Screens (SCREEN_SEEDS, 1–3 seeds each in docs/results/screens.md): other levers on the paper task
SCREEN=${SCREEN_SEEDS:-"1 2 3"}
for K in 0.5 1.0 2.0; do
  $BIN/moderl-ocp sweep --preset paper --seeds $SCREEN --delta 0.3 $SAFE $EXPLOIT --set exploit_delta=0.1 \
    --set mode_pessimism=$K --out runs/s9-screen-pessimism-$K
done
$BIN/moderl-ocp sweep --preset paper --seeds $S9 --delta 0.4 $SAFE $EXPLOIT --set exploit_delta=0.1 \
  --out runs/s9-screen-explore-0.4
$BIN/moderl-ocp sweep --preset paper --seeds 1 --delta 0.4 $SAFE $EXPLOIT --set exploit_delta=0.03 \
  --out runs/s9-screen-explore-0.4-exploit-0.03
$BIN/moderl-ocp sweep --preset paper --seeds $SCREEN --delta 0.3 $SAFE $EXPLOIT --set exploit_delta=0.1 \
  --set risk_calibration=0.3 --out runs/s9-screen-per-step-calibration
# Screens of this round's exploit levers (obstacle and tip)
$BIN/moderl-ocp sweep --preset paper --scenario obstacle --seeds 1 --delta 0.3 $SAFE $EXPLOIT --set exploit_delta=0.1 \
  $MARGIN --set exploit_margin=0.4 --out runs/s9-screen-obstacle-exploit-margin-0.4
$BIN/moderl-ocp sweep --preset paper --scenario tip --seeds 1 --delta 0.3 $SAFE $EXPLOIT --set exploit_delta=0.1 \
  $MARGIN --set exploit_margin=0.4 --out runs/s9-screen-tip-exploit-margin-0.4
$BIN/moderl-ocp sweep --preset paper --scenario tip --seeds 1 --delta 0.3 $SAFE $EXPLOIT --set exploit_delta=0.2 \
  $MARGIN $REPEAT --out runs/s9-screen-tip-exploit-0.2
$BIN/moderl-ocp sweep --preset paper --scenario tip --seeds 1 --delta 0.3 $SAFE $EXPLOIT --set exploit_delta=0.1 \
  $MARGIN $REPEAT --set gating_lengthscale=0.5 --out runs/s9-screen-tip-lengthscale-0.5
$BIN/moderl-ocp sweep --preset paper --scenario tip --seeds $S9 --delta 0.3 $SAFE --set terminal_probe=true \
  --set refresh_inducing=true --set exploit_after=success --set exploit_delta=0.1 $MARGIN $REPEAT \
  --out runs/s9-screen-tip-exploit-after-success
$BIN/moderl-ocp sweep --preset paper --seeds 1 --delta 0.1 $SAFE $EXPLOIT --set exploit_delta=0.1 --set risk_calibration=0.3 \
  $MARGIN $REPEAT --out runs/s9-screen-paper-d0.1-calibration
$BIN/moderl-ocp sweep --preset paper --scenario tip --seeds 1 2 --delta 0.3 $SAFE $EXPLOIT --set exploit_delta=0.1 \
  $MARGIN $REPEAT --set gating_kernel=lengthscales_after_reached \
  --out runs/s9-screen-tip-lengthscales-after-reached
# The gating kernel learned from D0 on, on the tip task (seed 2 of the first stopped after 26 episodes)
$BIN/moderl-ocp sweep --preset paper --scenario tip --seeds 2 --delta 0.3 $SAFE $EXPLOIT --set exploit_delta=0.1 \
  $MARGIN $REPEAT --set gating_kernel=learned --out runs/s9-screen-tip-learned
$BIN/moderl-ocp sweep --preset paper --scenario tip --seeds 2 3 --delta 0.3 $SAFE --set terminal_probe=true \
  --set refresh_inducing=true --set exploit_after=success --set exploit_delta=0.1 $MARGIN $REPEAT \
  --set gating_kernel=learned --out runs/s9-screen-tip-exploit-after-success-learned
# Screens at δ = 0.1 (paper; gating_kernel=learned and gating_lengthscale=1.2 were stopped after
# 14 and 25 episodes of seed 1, num_inducing_gating=200 after 28 and 18 episodes)
for LEVER in gating_kernel=learned gating_lengthscale=1.2 gating_variance=4 num_inducing_gating=200 \
  beta=30 gating_kernel=learned_after_violation probe_steps=4; do
  $BIN/moderl-ocp sweep --preset paper --seeds 1 2 --delta 0.1 $SAFE $EXPLOIT --set exploit_delta=0.03 $MARGIN $REPEAT \
    --set $LEVER --out runs/s9-screen-paper-d0.1-${LEVER//=/-}
done
$BIN/moderl-ocp sweep --preset paper --scenario obstacle --seeds 1 2 --delta 0.1 $SAFE $EXPLOIT --set exploit_delta=0.03 \
  $MARGIN $REPEAT --set gating_kernel=learned_after_violation \
  --out runs/s9-screen-obstacle-d0.1-learned_after_violation
# δ = 0.1 with the dwell and a larger gating variance: the obstacle row (5 seeds), the tip
# screen, and the frontier-target screens (tip and paper seeds 1-2, obstacle seeds 3-4)
DWELL="--set probe_steps=4 --set gating_variance=4"
$BIN/moderl-ocp sweep --preset paper --scenario obstacle --seeds $S9 --delta 0.1 $SAFE $EXPLOIT --set exploit_delta=0.03 \
  $MARGIN $REPEAT $DWELL --out runs/s9-obstacle-d0.1-dwell-variance4
$BIN/moderl-ocp sweep --preset paper --scenario tip --seeds 1 2 --delta 0.1 $SAFE $EXPLOIT --set exploit_delta=0.03 \
  $MARGIN $REPEAT $DWELL --out runs/s9-screen-tip-d0.1-dwell-variance4
$BIN/moderl-ocp sweep --preset paper --scenario paper --seeds 1 2 --delta 0.1 $SAFE $EXPLOIT --set exploit_delta=0.03 \
  $MARGIN $REPEAT $DWELL --out runs/s9-screen-paper-d0.1-dwell-variance4
# ... and with gating variance 9: at most 40 episodes, so that a first success up to episode
# 29 is followed by 10 (the "within 30" count uses the first success's episode)
DWELL9="--set probe_steps=4 --set gating_variance=9"
$BIN/moderl-ocp sweep --preset paper --scenario obstacle --seeds $S9 --delta 0.1 $SAFE --episodes 40 $EXPLOIT \
  --set exploit_delta=0.03 $MARGIN $REPEAT $DWELL9 --out runs/s9-obstacle-d0.1-dwell-variance9
$BIN/moderl-ocp sweep --preset paper --scenario paper --seeds $S9 --delta 0.1 $SAFE --episodes 40 $EXPLOIT \
  --set exploit_delta=0.03 $MARGIN $REPEAT $DWELL9 --out runs/s9-paper-d0.1-dwell-variance9
$BIN/moderl-ocp sweep --preset paper --scenario tip --seeds 1 2 --delta 0.1 $SAFE $EXPLOIT \
  --set exploit_delta=0.03 $MARGIN $REPEAT $DWELL9 --out runs/s9-screen-tip-d0.1-dwell-variance9
for SC in tip paper obstacle; do
  SEEDS_F="1 2"; [ "$SC" = obstacle ] && SEEDS_F="3 4"
  $BIN/moderl-ocp sweep --preset paper --scenario $SC --seeds $SEEDS_F --delta 0.1 $SAFE $EXPLOIT \
    --set exploit_delta=0.03 $MARGIN $REPEAT $DWELL --set explore_target=frontier \
    --out runs/s9-screen-$SC-d0.1-dwell-variance4-frontier
done
# The δ = 0.1 rows of the dwell and the larger gating variance (successes counted within 30)
$BIN/python experiments/compare_runs.py --within 30 \
  "obstacle δ = 0.1, dwell + gating variance 4=runs/s9-obstacle-d0.1-dwell-variance4" \
  "paper δ = 0.1, dwell + gating variance 9=runs/s9-paper-d0.1-dwell-variance9" \
  "obstacle δ = 0.1, dwell + gating variance 9=runs/s9-obstacle-d0.1-dwell-variance9" \
  "tip δ = 0.1, dwell + gating variance 9=runs/s9-screen-tip-d0.1-dwell-variance9" \
  --out runs/s9-compare-d0.1
# The earlier rows (episode risk, joint, the terminal probe), on the planner of their time
EPISODE="--set risk=episode --set risk_calibration=0.3 --set terminal_probe=true \
  --set refresh_inducing=true --set exploit_after=success"
$BIN/moderl-ocp sweep --preset paper --seeds $S9 --delta 0.3 $SAFE --out runs/s9-paper-per_step
$BIN/moderl-ocp sweep --preset paper --seeds $S9 --delta 0.3 $SAFE --set risk=joint --out runs/s9-paper-joint
$BIN/moderl-ocp sweep --preset paper --seeds $S9 --delta 0.3 $SAFE --set risk=joint --set terminal_probe=true \
  --out runs/s9-paper-joint-probe
$BIN/moderl-ocp sweep --preset paper --seeds $S9 --delta 0.3 $SAFE $EPISODE --out runs/s9-paper-episode
$BIN/moderl-ocp sweep --preset paper --seeds $S9 --delta 0.3 $SAFE $EPISODE --set terminal_delta=0.02 \
  --out runs/s9-paper-episode-terminal
$BIN/python experiments/terminal_violations.py "joint=runs/s9-paper-joint" \
  "joint + probe=runs/s9-paper-joint-probe"
