#!/usr/bin/env bash
# make demo: the paper's Section 4 experiment end to end through the supervisor, on the default
# bus: vcan0 if it is present and up, else the user-space bus (python-can udp_multicast) in a
# private network namespace, so nothing leaves the host. Writes logs, figures and a report under
# out/demo/ and prints where they are.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${MEHAS_DEMO_OUT:-out/demo}
M=.venv/bin/mehas

if [[ "${MEHAS_DEMO_INNER:-}" != 1 ]]; then
    if ip link show vcan0 2>/dev/null | grep -q "state UP\|,UP"; then
        export MEHAS_DEMO_BUS=socketcan:vcan0 MEHAS_DEMO_INNER=1
        exec "$0"
    fi
    echo "demo: no vcan0 here; using the user-space CAN bus (udp_multicast) in a private network namespace"
    export MEHAS_DEMO_BUS=udp MEHAS_DEMO_INNER=1
    exec tools/netns-run.sh "$0"
fi
BUS=$MEHAS_DEMO_BUS
t_start=$(date +%s)
rm -rf "$OUT"
mkdir -p "$OUT"
declare -A KP=([1]="-600.0, -250.0, -29.0" [2]="-2400.0, -580.0, -43.0" [3]="-5250.0, -1025.0, -60.0")
for k in 1 2 3; do
    sed "s/^Kp = .*/Kp = [${KP[$k]}]/" scenarios/paper_sec4.toml > "$OUT/kp$k.toml"
done
echo "demo: bus $BUS; scenario scenarios/paper_sec4.toml (paper Section 4: 2 nodes, sine loads, 10 s) with Kp1, Kp2, Kp3"
if "$M" design "$OUT/kp1.toml" --json > "$OUT/design_kp1.json" 2> "$OUT/design.err"; then
    echo "demo: design check written to $OUT/design_kp1.json"
else
    echo "demo: mehas design failed (see $OUT/design.err)"
fi
trap '"$M" bench down --dir "$OUT/bench" >/dev/null 2>&1 || true' EXIT
"$M" bench up "$OUT/kp1.toml" --bus "$BUS" --dir "$OUT/bench"
for k in 1 2 3; do
    "$M" run "$OUT/kp$k.toml" --bus "$BUS" --log "$OUT/kp$k.lcmlog" --run-id "$k" --bench-dir "$OUT/bench"
done
"$M" bench down --dir "$OUT/bench"
trap - EXIT
"$M" plot "$OUT/kp1.lcmlog" "$OUT/kp2.lcmlog" "$OUT/kp3.lcmlog" -o "$OUT/figures"
for k in 1 2 3; do
    "$M" report "$OUT/kp$k.lcmlog" > "$OUT/report_kp$k.txt"
    "$M" report "$OUT/kp$k.lcmlog" --json > "$OUT/report_kp$k.json"
done
echo
cat "$OUT/report_kp1.txt"
echo
echo "demo: done in $(( $(date +%s) - t_start )) s"
echo "  logs:    $OUT/kp1.lcmlog $OUT/kp2.lcmlog $OUT/kp3.lcmlog"
echo "  figures: $OUT/figures/"
echo "  reports: $OUT/report_kp1.txt (and kp2, kp3; .json too)"
