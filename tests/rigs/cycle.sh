#!/usr/bin/env bash
# The rig cycle of issue 22 on the in-process bus, against a rig plant no design step reads:
#   a. bootstrap: open-loop logs and near-upright drop records of the rig -> identify, design
#   b. balance the rig with the bootstrap LQR while the node adds an APRBS excitation, and log
#      each run as an encoder would (2,048 counts, 0.5 mrad noise)
#   c. identify from those closed-loop logs only (the near-upright design model), redesign
#   d. run setpoint (from 15 deg) and servo of LQR and NCTC+LQR-arm on the rig, before and
#      after, and against an oracle design made from the rig's true equations
#   (and a second cycle from the first cycle's controllers)
# Usage: [SEED=k] tests/rigs/cycle.sh [RIG.toml] [WORKDIR]
#   (default: tests/rigs/qube-heavy.toml, target/rig-cycle; SEED (0..) moves every noise seed,
#   drop record and excitation seed, so several runs give the spread of the figures)
# The rig parameter file is read by `neurocan simulate` and `neurocan scenario --rig` (the
# plant) only. Needs a built `neurocan` (NEUROCAN=path, default target/release/neurocan).
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
rig="$(realpath "${1:-$root/tests/rigs/qube-heavy.toml}")"
work="${2:-$root/target/rig-cycle}"
seed0="${SEED:-0}"
N="$(realpath "${NEUROCAN:-$root/target/release/neurocan}")"
[ -x "$N" ] || { echo "cycle.sh: no neurocan at $N (cargo build --release -p neurocan-host, or set NEUROCAN)" >&2; exit 2; }
mkdir -p "$work"
NEUROCAN="$N" SEED="$seed0" "$root/tests/rigs/bootstrap.sh" "$rig" "$work"
cd "$work"
rm -rf run-* c1 c2
join() { local IFS=,; echo "$*"; }
config() { # NAME UPRIGHT-LIST: the bootstrap config with other near-upright records
  sed "s|^upright = .*|upright = [$2]|" bootstrap.toml > "$1.toml"
}
for c in bootstrap oracle; do "$N" train --quiet --config "$c.toml" --out "run-$c" >/dev/null; done
# b, c. Closed-loop logs under excitation, redesign; twice.
previous=run-bootstrap
for cycle in 1 2; do
  mkdir -p "c$cycle"; records=()
  for s in $(seq 1 10); do
    seed=$((cycle * 100 + s + 1000 * seed0))
    "$N" scenario --dir "$previous" --law lqr --rig "$rig" --start-deg 5 --excite aprbs --amplitude 4 \
      --band 2-10 --seed "$seed" --periods 500 --log "c$cycle/cl$s.csv" --encoder-counts 2048 \
      --angle-noise 0.0005 --noise-seed "$seed" | grep -E "^EXCITATION" | sed "s/^/cycle $cycle: /"
    records+=("\"c$cycle/cl$s.csv\"")
  done
  config "cycle$cycle" "$(join "${records[@]}")"
  "$N" train --quiet --config "cycle$cycle.toml" --out "run-cycle$cycle" >/dev/null
  previous="run-cycle$cycle"
done
# d. The table.
echo "| design | law | setpoint settling (s) | setpoint arm drift (rad/s) | servo up | servo RMS (deg) |"
echo "|---|---|---|---|---|---|"
for d in bootstrap cycle1 cycle2 oracle; do
  for law in lqr nctc-arm; do
    sp=$("$N" scenario --dir "run-$d" --law "$law" --rig "$rig" --start-deg 15 --experiment setpoint | grep ^METRICS)
    sv=$("$N" scenario --dir "run-$d" --law "$law" --rig "$rig" --start-deg 15 --experiment servo | grep ^METRICS)
    field() { echo "$1" | tr ' ' '\n' | sed -n "s/^$2=//p"; }
    printf '| %s | %s | %s | %.3f | %s | %.2f |\n' "$d" "$law" "$(field "$sp" settling_s | cut -c1-5)" \
      "$(field "$sp" arm_drift)" "$(field "$sv" stayed_up)" "$(field "$sv" rms_error_deg)"
  done
done
for d in bootstrap cycle1 cycle2; do
  python3 - "run-$d/deployment.json" "$d" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
crcs = [f"{d[k]['file']}={d[k]['crc']}" for k in ("model", "n_u", "n_cr") if d.get(k)]
crcs += [f"{c['file']['file']}={c['file']['crc']}" for c in d["controllers"] if c["law"] in ("lqr", "nctc-arm")]
print(sys.argv[2] + ": " + " ".join(crcs))
PY
done
