#!/bin/bash
# The measurements of docs/models.md "Training at scale", in one go, for a quiet machine
# (about 75 minutes on 2 quiet cores; most of it the epoch-based baseline on 45,000 samples).
# Each step writes OUT/<step>.log, which starts and ends with the time and the load average.
#
#     benchmarks/training_scale.sh [OUT]        # OUT defaults to /tmp/tr
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-/tmp/tr}
PY=.venv/bin/python
mkdir -p "$OUT"

step() {
    local name=$1
    shift
    echo "== $name ($(date -u +%T))"
    { echo "start $(date -u +%T) $(uptime)"; echo "+ $*"; "$@"; echo "end $(date -u +%T) $(uptime)"; } \
        > "$OUT/$name.log" 2>&1
}

# Data: the default collection, 17 simulated trials of 2,660 samples, the 3-input CSV.
[ -f "$OUT/default/manifest.json" ] || step collect_default .venv/bin/catheter collect --seed 0 --trials paper --out "$OUT/default"
[ -f "$OUT/sim45k/manifest.json" ] || step collect_sim45k .venv/bin/catheter collect --seed 0 \
    --out "$OUT/sim45k" --trials "$($PY -c "print(','.join(['2660'] * 17))")"
[ -f "$OUT/arm/manifest.json" ] || step arm_csv $PY -m benchmarks.hysteresis_arm_csv \
    --csv "$OUT/arm.csv" --dataset "$OUT/arm"

# Short ones first (minutes): parallel against serial, the first start, PCC, the default data.
step bench_parallel $PY -m benchmarks.bench_parallel_training --dataset "$OUT/default"
step bench_bootstrap $PY -m benchmarks.bench_bootstrap
step bench_pcc $PY -m benchmarks.bench_pcc --dataset "$OUT/sim45k"
step bench_default $PY -m benchmarks.bench_training --presets fast-epochs fast --seeds 0 1 2 \
    --dataset "$OUT/default"
# The budget against the epoch preset on 45,000 samples (about 30 minutes each).
step bench_sim45k $PY -m benchmarks.bench_training --presets fast-epochs fast --seeds 0 1 2 \
    --dataset "$OUT/sim45k"
step bench_arm $PY -m benchmarks.bench_training --presets fast-epochs fast --seeds 0 1 2 \
    --dataset "$OUT/arm"
tail -n 6 "$OUT"/bench_*.log
