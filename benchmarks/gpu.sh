#!/usr/bin/env bash
# GPU checks of the CUDA backend, in one go (under 5 minutes on one H100):
#   1. the CUDA driver against the CPU driver on the GPU (tests/rod/test_cuda_driver.py, no simulator);
#   2. rod-steps/s of `snakenav bench --backend cuda` at B = 1 024, 4 096 and 16 384, and of the
#      CPU driver at B = 64 in the same run (the ratio is the figure to quote), each in float64
#      and in float32 (--precision);
#   3. PPO env-steps/s on the CUDA backend (benchmarks/rl_throughput.py) at B = 1 024 and 4 096.
# Usage: bash benchmarks/gpu.sh [OUTDIR]   (needs: pip install -e '.[rl,test,cuda]', an NVIDIA GPU)
# Writes OUTDIR/gpu-bench.jsonl (one JSON object per measurement) and prints a summary.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-${OUT:-/tmp/snakenav-gpu}}"
mkdir -p "$OUT"
PY="${PYTHON:-python}"
unset NUMBA_ENABLE_CUDASIM
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
"$PY" -c "from numba import cuda; assert cuda.is_available(), 'no CUDA device'; print(cuda.get_current_device().name)"

echo "== 1. agreement tests on the GPU"
"$PY" -m pytest tests/rod/test_cuda_driver.py -q -p no:cacheprovider 2>&1 | tail -n 3

echo "== 2. engine throughput"
: > "$OUT/gpu-bench.jsonl"
for P in float64 float32; do
  "$PY" -m snakenav bench --backend cpu --precision "$P" --snakes 64 --n-elem 50 --dt 1e-4 --sim-time 0.2 --json \
    | tee -a "$OUT/gpu-bench.jsonl"
  for B in 1024 4096 16384; do
    "$PY" -m snakenav bench --backend cuda --precision "$P" --snakes "$B" --n-elem 50 --dt 1e-4 --sim-time 0.2 \
      --json --allow-large | tee -a "$OUT/gpu-bench.jsonl"
  done
done

echo "== 3. PPO env-steps/s on the CUDA backend"
SNAKENAV_BACKEND=cuda "$PY" benchmarks/rl_throughput.py --batches 1024 4096 --steps 2 --json | tee -a "$OUT/gpu-bench.jsonl"

"$PY" - "$OUT/gpu-bench.jsonl" <<'PYEOF'
import json, sys
for line in open(sys.argv[1]):
    line = line.strip()
    if not line.startswith("{"):
        continue
    r = json.loads(line)
    if "rod_steps_per_s" in r:
        print(f"{r['backend']:>10}  {r.get('precision', 'float64')}  B = {r['snakes']:>6}  "
              f"{r['rod_steps_per_s']:.3g} rod-steps/s  "
              f"(first call {r['compile_s']:.1f} s)  {r['device']}")
    else:
        print(r)
PYEOF
