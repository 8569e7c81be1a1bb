#!/usr/bin/env bash
# The narrower CVAE goal decoders shipped beside the weights (learned/weights/<scene>/goal_decoder.safetensors):
# `sofgan train --stage goal-decoder` for every split, two lanes of one thread each (learned.model.goal_distill;
# 1.5-3 min a split on this project's 2-vCPU machine, with its validation).
# Logs go to bench/results/goal_decoders/<scene>.log.
# ZARA2's accepted θ_d′ was then removed: it failed the robot-plan probe of tests/runtime/test_scene_probes.py
# (docs/training.md); the probes run in `make test` against whatever is shipped.
# Usage: bench/distill_goal_decoders.sh [SCENE...]   (default: every split)
set -euo pipefail
cd "$(dirname "$0")/.."
SOFGAN="${SOFGAN:-.venv/bin/sofgan}"
LOGS=bench/results/goal_decoders
mkdir -p "$LOGS"
export OMP_NUM_THREADS=1
scenes=("${@:-eth hotel univ zara1 zara2}")
scenes=(${scenes[@]})
lane() { for s in "$@"; do "$SOFGAN" train --scene "$s" --stage goal-decoder --threads 1 --no-progress \
           > "$LOGS/$s.log" 2>&1 || echo "$s: not accepted (see $LOGS/$s.log)"; tail -n 1 "$LOGS/$s.log"; done; }
half=$(( (${#scenes[@]} + 1) / 2 ))
lane "${scenes[@]:0:$half}" & lane "${scenes[@]:$half}" & wait
