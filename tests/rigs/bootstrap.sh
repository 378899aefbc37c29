#!/usr/bin/env bash
# The bootstrap data of a rig cycle (issue 22 item 4a), written into WORKDIR: the rig's
# open-loop logs (thesis signal: log1..5.csv), a held-out log (heldout.csv) and 40
# near-upright drop records (drop0..39.csv), each angles-only as a QUBE logs them (2,048
# counts, 0.5 mrad noise); bootstrap.toml (the nominal config naming those logs) and
# oracle.toml (a design from the rig's true equations, rig-truth.toml).
# The rig's parameter file says which nominal plant its user configures: `base =
# "thesis-lab"` is the thesis-lab set (torque drive: logs at 2-10 N·m, held-out 6, drops
# 30 N·m for 1.0 s), anything else the QUBE-Servo 2 voltage set (1-5 V, held-out 3, drops
# 10 V for 0.6 s) - the amplitudes of host/tests/common/rig.rs.
# Usage: [SEED=k] [DELAY=d] tests/rigs/bootstrap.sh RIG.toml WORKDIR
#   SEED (0..) moves every noise seed and drop record; DELAY (samples, default 0) is the
#   loop's sensor delay, declared in both configs' [control] (a parameter file cannot hold it).
# The rig parameter file is read by `neurocan simulate` only. Needs NEUROCAN (a built
# `neurocan`). Used by tests/rigs/cycle.sh and the rig boot of `cargo xtask hil`.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
rig="$(realpath "$1")"
work="$2"
seed0="${SEED:-0}"
delay="${DELAY:-0}"
N="$(realpath "${NEUROCAN:-$root/target/release/neurocan}")"
mkdir -p "$work" && cd "$work"
rm -f ./*.csv
cp "$rig" rig-truth.toml
if grep -q '^base = "thesis-lab"' "$rig"; then
  plant='name = "thesis-lab"'; nominal=""; amplitudes=(2 4 6 8 10); heldout=6; drop=(30 1.0)
else
  cp "$root/host/configs/qube-servo-2-voltage.toml" .
  plant='name = "qube-servo-2"'; nominal=qube-servo-2-voltage.toml; amplitudes=(1 2 3 4 5)
  heldout=3; drop=(10 0.6)
fi
log() { "$N" simulate --params "$rig" --encoder-counts 2048 --angle-noise 0.0005 --angles-only "$@" 2>/dev/null; }
# a. Open-loop logs (thesis signal), a held-out log, 40 drop records.
for k in 1 2 3 4 5; do
  a=${amplitudes[$((k - 1))]}
  log --input "thesis:amplitude=$a,f_start=0.3,f_end=2.0,wobble=0.3,seed=$k" --duration 8.1 --seed $((k + 1000 * seed0)) -o "log$k.csv"
done
log --input "thesis:amplitude=$heldout,f_start=0.3,f_end=2.0,wobble=0.3,seed=99" --duration 5.01 --seed 77 -o heldout.csv
drops=()
for k in $(seq 0 39); do
  beta=$(awk -v k="$k" -v s="$seed0" 'BEGIN { printf "%.4f", 0.45 * sin(1.7 * k + 0.3 + s) }')
  rate=$(awk -v k="$k" -v s="$seed0" 'BEGIN { printf "%.4f", 3 * cos(2.3 * k + s) }')
  log "--x0=0,$beta,0,$rate" --input "aprbs:amplitude=${drop[0]},min_hold=2,max_hold=6,seed=$((k + 100 * seed0))" --duration "${drop[1]}" --seed $((100 + k + 1000 * seed0)) -o "drop$k.csv"
  drops+=("\"drop$k.csv\"")
done
config() { # NAME PARAMS UPRIGHT-LIST (empty: simulated drop records from PARAMS; PARAMS
           # empty: the nominal set itself)
  {
    echo 'failures_expected = true'
    echo '[plant]'; echo "$plant"; [ -z "$2" ] || echo "params = \"$2\""
    echo '[excitation]'; echo "amplitudes = [$(join "${amplitudes[@]/%/.0}")]"
    echo 'signal = { kind = "thesis", amplitude = 1.0, f_start = 0.3, f_end = 2.0, wobble = 0.3, seed = 0 }'
    echo '[demos]'; echo 'enabled = false'
    echo '[control]'; echo 'start_deg = 15.0'; echo "delay = $delay"
    if [ -n "$3" ]; then
      echo '[data.recorded]'; echo 'format = "csv"'
      echo 'files = ["log1.csv", "log2.csv", "log3.csv", "log4.csv", "log5.csv"]'
      echo 'test = "heldout.csv"'; echo "upright = [$3]"
    fi
  } > "$1.toml"
}
join() { local IFS=,; echo "$*"; }
config bootstrap "$nominal" "$(join "${drops[@]}")"
config oracle rig-truth.toml ""
