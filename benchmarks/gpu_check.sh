#!/usr/bin/env bash
# The whole accelerator check in one go (a few minutes on a GPU): JAX picks the device, the
# benchmarks run unchanged, every table names the device it ran on. Usage, from the repo root:
#
#     bash benchmarks/gpu_check.sh [OUT_DIR]      # default: gpu_check/
#
# Needs a JAX build for the accelerator (for NVIDIA: pip install -U "jax[cuda12]"). Writes the
# printed tables to OUT_DIR/tables.txt (each benchmark also takes --json).
set -euo pipefail
out=${1:-gpu_check}
mkdir -p "$out"
python3 -c "import jax; print('devices:', jax.devices())" | tee "$out/tables.txt"
for args in "throughput.py --quick" "throughput.py --pieces --quick" "gradients.py --quick" \
            "speed_accuracy.py --quick" "batch.py --quick"; do
  echo "== python3 benchmarks/$args" | tee -a "$out/tables.txt"
  python3 benchmarks/$args | tee -a "$out/tables.txt"
done
echo "results in $out/"
