#!/usr/bin/env bash
# The whole accelerator check in one call: JAX picks the device, the benchmarks run unchanged,
# every table names the device it ran on. Usage, from the repo root:
#
#     bash benchmarks/gpu_check.sh [OUT_DIR]      # default: gpu_check/
#
# Needs a JAX build for the accelerator (for NVIDIA: pip install -U "jax[cuda12]"). Writes the
# printed tables to OUT_DIR/tables.txt (each benchmark also takes --json) and the paper-scale
# run to OUT_DIR/paper_scale/. About 15-25 minutes on one H100 (the 320k-particle rows and the
# paper-scale run dominate); QUICK=1 skips the 320k rows and the paper-scale run (~5 minutes).
set -euo pipefail
out=${1:-gpu_check}
mkdir -p "$out"
log="$out/tables.txt"
python3 -c "import jax; print('devices:', jax.devices())" | tee "$log"
sizes="1,0.5,0.25,0.125"  # 50 x 100 mm: ~5k / 20k / 80k / 320k particles
[[ "${QUICK:-0}" == 1 ]] && sizes="1,0.5,0.25"
run() {  # run a benchmark, its table into the log, timed
  echo "== python3 benchmarks/$*" | tee -a "$log"
  local t0=$SECONDS
  python3 "benchmarks/$1" "${@:2}" 2>&1 | tee -a "$log"
  echo "   ($((SECONDS - t0)) s)" | tee -a "$log"
}
run throughput.py --dx-mm "$sizes" --steps 200
run throughput.py --pieces --quick
run gradients.py --default                          # the jacfwd / forward ratio, 4,972 particles
run gradients.py --quick
run batch.py --dx-mm 1 --batches 1,64 --steps 200   # a 64-member vmapped ensemble, 4,972 each
if [[ "${QUICK:-0}" != 1 ]]; then
  # paper scale: ~20,000 particles (dx 0.5 mm), 0.2 m/s, to 1.2 % strain, through the driver
  echo "== rocksph run --set specimen.dx_mm=0.5 (paper scale)" | tee -a "$log"
  t0=$SECONDS
  rocksph run --set specimen.dx_mm=0.5 --set loading.final_strain=0.012 --quiet --no-figures \
    --out "$out/paper_scale" 2>&1 | tail -n 20 | tee -a "$log"
  echo "   paper-scale rocksph run: $((SECONDS - t0)) s wall (compile included)" | tee -a "$log"
fi
echo "results in $out/"
