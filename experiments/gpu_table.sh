#!/usr/bin/env bash
# The GPU table: the probe benchmark (batched probe vs the release's schedule, Octo-Small and
# Octo-Base at Octo's 256 px) and the batched BYOVLA step (B = 1..64 kitchenette episodes),
# on JAX's default device. Results under $1 (default outputs/gpu_table): probe/results.json,
# probe/probe_times.png, batched_step/results.json, batched_step/batched_step.png.
#
#   pip install -U "jax[cuda12]" && pip install -e . && bash experiments/gpu_table.sh
set -euo pipefail
out="${1:-outputs/gpu_table}"
python -c "import jax; d = jax.devices()[0]; print('device:', d.platform, d.device_kind)"
python experiments/bench_probe.py --models=octo-small,octo-base --grid=cross \
  --output_dir="$out/probe"
python experiments/bench_batched_step.py --sizes=1,4,16,64 --output_dir="$out/batched_step"
echo "GPU table written to $out"
