#!/usr/bin/env bash
# Every evaluation behind docs/results.md's SoFGAN tables, one `sofgan evaluate` per row and scene, into
# docs/experiments/evaluate/v2/<scene>_<row>.json (seed 0, 20 samples). Usage: bench/evaluate_all.sh [SCENE...]
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=docs/experiments/evaluate/v2
mkdir -p "$OUT"
SOFGAN="${SOFGAN:-.venv/bin/sofgan}"
for scene in "${@:-eth hotel zara1 zara2 univ}"; do
  for scene1 in $scene; do
    run() { local name=$1; shift; "$SOFGAN" evaluate --scenes "$scene1" --threads 1 --no-progress \
              --json "$OUT/${scene1}_${name}.json" "$@" > /dev/null; echo "$scene1 $name"; }
    run sofgan_kmeans            --model sofgan  --sampling kmeans
    run fsofgan_kmeans           --model fsofgan --sampling kmeans
    run goalca_kmeans            --model goal-ca --sampling kmeans
    run sofgan_direct            --model sofgan  --sampling direct
    run fsofgan_direct           --model fsofgan --sampling direct
    run sofgan_kmeans_pedestrian --model sofgan  --sampling kmeans --kmeans-mode pedestrian
    run sofgan_kmeans_matched    --model sofgan  --sampling kmeans --kmeans-mode matched
    run oracle_posterior_kmeans  --model sofgan  --sampling kmeans --goals posterior
    run oracle_truth             --model sofgan  --sampling direct --goals truth
    run goalca_truth             --model goal-ca --sampling direct --goals truth
  done
done
