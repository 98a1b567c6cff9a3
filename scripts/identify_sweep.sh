#!/usr/bin/env bash
# Identification accuracy on simulated recordings with known conditions: for each set,
# `simulate --identify` on a 1 N/mm spring (30 s, kalman@lag+pi:lag), then `identify`;
# prints true and identified values side by side (under the ideal first-order servo, the model
# identify fits). Usage: scripts/identify_sweep.sh [BIN]
set -euo pipefail
bin=${1:-target/release/adaptigrip}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
printf "%-36s | %-26s | %-26s | %-22s | %-22s | %-18s | %-20s\n" "true: delay ms, bw Hz, noise N, b mm, jitter ms" "delay ms (id ± 1σ)" "bandwidth Hz" "noise N" "backlash mm" "velocity lag ms" "jitter ms"
while read -r delay bw noise backlash jitter; do
  cat > "$work/s.toml" <<TOML
[conditions]
duration_s = 30.0
# The drive model identify fits: an ideal first-order servo.
velocity_loop = "first-order"
force_delay_s = $delay
force_bandwidth_hz = $bw
force_noise_n = $noise
backlash_mm = $backlash
period_jitter_s = $jitter

[[object]]
name = "spring"
model = "linear"
stiffness_n_per_mm = 1.0
TOML
  rm -rf "$work/run"
  "$bin" simulate --objects "$work/s.toml" --object spring --combo kalman@lag+pi:lag --identify --out "$work/run" > /dev/null
  "$bin" identify --log "$work/run/trace.csv" --json > "$work/id.json"
  python3 - "$work/id.json" "$delay" "$bw" "$noise" "$backlash" "$jitter" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
d, bw, noise, b, j = map(float, sys.argv[2:])
e = lambda k, s=1.0: f"{r[k]['value']*s:.4g} ± {r[k]['uncertainty']*s:.2g}"
print(f"{d*1e3:5.1f} ms, {bw:5.1f} Hz, {noise:.3f} N, {b:.3f} mm, {j*1e3:.1f} ms | {e('force_delay_s',1e3):26} | {e('force_bandwidth_hz'):26} | {e('force_noise_n'):22} | {e('backlash_mm'):22} | {e('velocity_lag_s',1e3):18} | {e('period_jitter_s',1e3):20}")
PY
done <<'SETS'
0 10 0.01 0 0
0.005 20 0.02 0 0
0.01 50 0.05 0 0
0.015 20 0.05 0.03 0.001
0.02 100 0.1 0 0
0.03 10 0.05 0.03 0
0.03 100 0.02 0 0.001
0.01 30 0.1 0.05 0.001
SETS
