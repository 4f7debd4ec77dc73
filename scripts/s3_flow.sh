#!/usr/bin/env bash
# The full-dataset plan on this machine, with real components (`make s3-demo`): an S3 API (moto's server on
# 127.0.0.1, gtg_data.testing.s3), a dask cluster (`dask scheduler` + 2 `dask worker` processes on
# loopback), the demo recipe built into s3://gtg-demo/store.zarr from a root on local disk, then
# `gtg-data info`, `verify` (as tasks of the cluster), `train` streaming from the S3 store, and a
# relabel-only rerun (another gripper model: graphs kept, labels rewritten). Everything started here is
# stopped at the end, also on failure. Output (root, logs, training run) in $OUT (default out/s3-demo).
set -euo pipefail
VENV=${VENV:-.venv}
PY="$VENV/bin/python"
OUT=${OUT:-out/s3-demo}
BUCKET=${BUCKET:-gtg-demo}
STORE="s3://$BUCKET/store.zarr"

rm -rf "$OUT"
mkdir -p "$OUT/logs"
PIDS=()
cleanup() {
  for pid in "${PIDS[@]}"; do kill "$pid" 2>/dev/null || true; done
  for pid in "${PIDS[@]}"; do wait "$pid" 2>/dev/null || true; done
}
trap cleanup EXIT

wait_for() {  # wait_for FILE WHAT: up to 120 s for FILE to appear
  for _ in $(seq 1 240); do [ -s "$1" ] && return 0; sleep 0.5; done
  echo "s3-demo: $2 did not start (see $OUT/logs)" >&2
  exit 1
}

echo "== S3 server (moto) on 127.0.0.1"
"$PY" -m gtg_data.testing.s3 --port-file "$OUT/s3.port" --bucket "$BUCKET" >"$OUT/logs/s3.log" 2>&1 &
PIDS+=($!)
wait_for "$OUT/s3.port" "the S3 server"
PORT=$(cat "$OUT/s3.port")
# what every client (this shell's gtg-data, the dask workers) needs: endpoint and (test) credentials
export AWS_ENDPOINT_URL="http://127.0.0.1:$PORT" AWS_ACCESS_KEY_ID=testing AWS_SECRET_ACCESS_KEY=testing \
       AWS_DEFAULT_REGION=us-east-1 AWS_EC2_METADATA_DISABLED=true
echo "   $AWS_ENDPOINT_URL, bucket $BUCKET"

echo "== dask scheduler + 2 workers on 127.0.0.1"
"$VENV/bin/dask" scheduler --host 127.0.0.1 --port 0 --no-dashboard --scheduler-file "$OUT/scheduler.json" \
  >"$OUT/logs/scheduler.log" 2>&1 &
PIDS+=($!)
wait_for "$OUT/scheduler.json" "the dask scheduler"
SCHED=$("$PY" -c "import json, sys; print(json.load(open(sys.argv[1]))['address'])" "$OUT/scheduler.json")
for i in 1 2; do
  "$VENV/bin/dask" worker --scheduler-file "$OUT/scheduler.json" --nworkers 1 --nthreads 1 --no-dashboard \
    --name "w$i" >"$OUT/logs/worker$i.log" 2>&1 &
  PIDS+=($!)
done
"$PY" - "$SCHED" <<'EOF'
import sys
from distributed import Client
with Client(sys.argv[1], timeout=120) as c:
    c.wait_for_workers(2, timeout=120)
    print(f"   {sys.argv[1]}, {len(c.scheduler_info()['workers'])} workers")
EOF

GTG="$VENV/bin/gtg-data"
echo "== gtg-data run (root on local disk, store on S3, tasks on the cluster)"
"$GTG" run pipelines/demo.toml --synth-out "$OUT/graspnet" --store "$STORE" --scheduler "$SCHED"

echo "== gtg-data info"
"$GTG" info "$STORE"

echo "== gtg-data verify (unit checks as cluster tasks)"
"$GTG" verify "$STORE" --scheduler "$SCHED"

echo "== gtg-data train (streaming from the S3 store)"
"$GTG" train "$STORE" --out "$OUT/run" --epochs 2 --ensemble 1 --batch-size 64 --num-collision 150 \
  --num-low-quality 40

echo "== relabel-only rerun (gripper 'baseline': graphs kept, labels rewritten)"
"$GTG" run pipelines/demo.toml --root "$OUT/graspnet" --no-synth --store "$STORE" --scheduler "$SCHED" \
  --gripper baseline | tee "$OUT/logs/relabel.txt"
"$GTG" verify "$STORE" --scheduler "$SCHED" --quiet
"$GTG" info "$STORE" | head -n 12
echo "== s3-demo done: every step ran against $AWS_ENDPOINT_URL; output in $OUT"
