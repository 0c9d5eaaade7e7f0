#!/usr/bin/env bash
# The README's table of 30 s walks with a push: every robot (AMBER-3M, RABBIT, the walker nobody
# tuned for, the heron of three joints per leg) at 0.3 / 0.5 / 0.7 m/s with the MPC and the HZD
# reference in MuJoCo (lock-step), a 20 N forward push on the torso for 1 s at 14 s. The test
# robots' MJCF and the walker's gait library are made first, as a user would (amber model mjcf,
# amber synth). Prints one Markdown row per run; the runs' logs and JSON summaries go to
# target/walks/. Exit status 1 when any run did not walk the 30 s or did not survive the push.
# Usage: scripts/walk_table.sh [path/to/amber]   (default target/release/amber)
set -euo pipefail
cd "$(dirname "$0")/.."
A=${1:-target/release/amber}
out=target/walks
mkdir -p "$out"
"$A" model mjcf --urdf models/tests/walker.urdf -o "$out/walker.xml" >/dev/null
"$A" model mjcf --urdf models/tests/heron.urdf -o "$out/heron.xml" >/dev/null
"$A" synth --urdf models/tests/walker.urdf --speeds 0.3:0.7:0.2 -o "$out/walker-gaits.json" >/dev/null 2>&1
echo "| robot | speed m/s | outcome | distance m | speed, last 5 s | 20 N push | lowest hip m | peak torque N m | MPC mean solve ms (wall) |"
echo "|---|---|---|---|---|---|---|---|---|"
failed=0
row() { # name speed robot-arguments...
  local name=$1 v=$2; shift 2
  local json="$out/$name-$v.json"
  "$A" run "$@" --reference hzd --speed "$v" --stand-time 1 --duration 30 --push 20@14:1 \
    --summary-json "$json" >"$out/$name-$v.log" 2>&1 || true
  python3 - "$json" "$name" "$v" <<'PY' || failed=1
import json, sys
d = json.load(open(sys.argv[1]))
ok = d["outcome"] == "walked" and d["push_survived"]
print(f"| {sys.argv[2]} | {sys.argv[3]} | {d['outcome']}, exit {d['exit_status']} | {d['distance_m']:.2f} | "
      f"{d['speed_last_5s_m_s']:.3f} | {'survived' if d['push_survived'] else 'NOT survived'} | "
      f"{d['lowest_hip_m']:.3f} | {d['peak_torque_nm']:.0f} | {d['mpc_mean_solve_ms']:.1f} ({d['wall_s']:.2f} s wall) |")
sys.exit(0 if ok else 1)
PY
}
for v in 0.3 0.5 0.7; do row amber3m $v --model amber3m; done
for v in 0.3 0.5 0.7; do row rabbit $v --model rabbit; done
for v in 0.3 0.5 0.7; do
  row walker $v --urdf models/tests/walker.urdf --mjcf "$out/walker.xml" --gait "$out/walker-gaits.json"
done
for v in 0.3 0.5 0.7; do
  row heron $v --urdf models/tests/heron.urdf --mjcf "$out/heron.xml" --gait models/tests/heron-gaits.json
done
exit $failed
