#!/usr/bin/env bash
# Every evaluation behind docs/results.md's scene-rollout tables, one `sofgan evaluate` per row and scene, into
# $OUT/<scene>_<row>.json (default docs/experiments/evaluate/v4: the bodies chosen on validation and the distilled
# goal decoder; v3 holds the rows made before them) (seed 0, 20 samples, the shipped weights and their fitted
# rollouts). UNIV (the largest k-means) runs in a lane of its own beside the other four scenes, one thread each.
# Usage: bench/evaluate_rollout.sh [ROW...]   (default: every row)
# The seed rows read the fits archived in docs/experiments/rollout_fits/seedN/<scene>/rollout.json, made with
# `sofgan train --scene S --stage rollout --seed N --out docs/experiments/rollout_fits/seedN/S`, beside the
# shipped generators (the goal module), and sample with the same seed N.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${OUT:-docs/experiments/evaluate/v4}"
mkdir -p "$OUT"
SOFGAN="${SOFGAN:-.venv/bin/sofgan}"
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1
row() {  # row NAME ARGS...: the row for every scene
  local name=$1; shift
  lane() { for s in "$@"; do "$SOFGAN" evaluate --scenes "$s" --threads 1 --no-progress \
             --json "$OUT/${s}_${name}.json" "${ARGS[@]}" > /dev/null; echo "$s $name"; done; }
  ARGS=("$@")
  lane univ & lane eth hotel zara1 zara2 & wait
}
rows=("${@:-rollout_kmeans rollout_kmeans_full rollout_kmeans_seed1 rollout_kmeans_seed2 sofgan_kmeans goalca_kmeans cvms rollout_nopeople
  rollout_noobstacles rollout_nobodies}")
for r in ${rows[@]}; do
  case $r in
    rollout_kmeans)      row $r --model rollout --sampling kmeans ;;
    rollout_kmeans_full) row $r --model rollout --sampling kmeans --goal-decoder full ;;
    sofgan_kmeans)       row $r --model sofgan --sampling kmeans ;;
    goalca_kmeans)       row $r --model goal-ca --sampling kmeans ;;
    cvms)                row $r --model cvm-s ;;
    rollout_nopeople)    row $r --model rollout --sampling kmeans --rollout '{"people": false}' ;;
    rollout_noobstacles) row $r --model rollout --sampling kmeans --rollout '{"obstacles": false}' ;;
    rollout_nobodies)    row $r --model rollout --sampling kmeans --rollout '{"radius": 0.0}' ;;
    rollout_direct)      row $r --model rollout --sampling direct ;;
    rollout_kmeans_seed1|rollout_kmeans_seed2)
      seed=${r##*seed}; w=$(mktemp -d)
      for s in eth hotel zara1 zara2 univ; do
        mkdir -p "$w/$s"; ln -s "$PWD/learned/weights/$s/generator.safetensors" "$w/$s/generator.safetensors"
        [ -f "learned/weights/$s/goal_decoder.safetensors" ] && \
          ln -s "$PWD/learned/weights/$s/goal_decoder.safetensors" "$w/$s/goal_decoder.safetensors"
        cp "docs/experiments/rollout_fits/seed$seed/$s/rollout.json" "$w/$s/"
      done
      row $r --model rollout --sampling kmeans --seed "$seed" --weights "$w" ;;
    *) echo "unknown row $r" >&2; exit 2 ;;
  esac
done
