#!/usr/bin/env bash
# make demo, Section 5: the paper's experiment (2-DOF arm, the bench's sensors, velocity estimated,
# 16-bit DAC, spool lag, relief valves; scenarios/paper_sec5*.toml) on the HIL bench through the
# supervisor: Kpb, Kpa and Kpc, each with the paper's observer (the files) and with the local one,
# so six runs on three benches (one per file: the initial states differ). Then the DAC resolution
# on SIL (fast; the bench keys are the same in SIL and HIL, tests/py/test_hil_arm.py). Writes logs,
# figures (Figs 10-14) and report_sec5.txt under out/demo/sec5 and prints the report.
# Bus: the one tools/demo.sh chose (MEHAS_DEMO_BUS), else as demo.sh does.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${MEHAS_DEMO_OUT:-out/demo}/sec5
M=.venv/bin/mehas

if [[ -z "${MEHAS_DEMO_BUS:-}" ]]; then
    if ip link show vcan0 2>/dev/null | grep -q "state UP\|,UP"; then
        export MEHAS_DEMO_BUS=socketcan:vcan0
        exec "$0"
    fi
    echo "demo sec5: no vcan0 here; using the user-space CAN bus (udp_multicast) in a private network namespace"
    export MEHAS_DEMO_BUS=udp
    exec tools/netns-run.sh "$0"
fi
BUS=$MEHAS_DEMO_BUS
t_start=$(date +%s)
rm -rf "$OUT"
mkdir -p "$OUT"
declare -A FILE=([kpb]=scenarios/paper_sec5.toml [kpa]=scenarios/paper_sec5_kpa.toml [kpc]=scenarios/paper_sec5_kpc.toml)
echo "demo sec5: bus $BUS; scenarios/paper_sec5.toml (Kpb), paper_sec5_kpa.toml, paper_sec5_kpc.toml; paper and local observer; HIL"
logs=()
for g in kpb kpa kpc; do
    cp "${FILE[$g]}" "$OUT/${g}_paper.toml"
    sed 's/^observer = "paper"/observer = "local"/' "${FILE[$g]}" > "$OUT/${g}_local.toml"
    grep -q '^observer = "local"' "$OUT/${g}_local.toml" || { echo "demo sec5: ${FILE[$g]}: no observer line"; exit 1; }
    trap '"$M" bench down --dir "$OUT/bench_'$g'" >/dev/null 2>&1 || true' EXIT
    "$M" bench up "$OUT/${g}_paper.toml" --bus "$BUS" --dir "$OUT/bench_$g"
    k=0
    for obs in paper local; do
        k=$((k + 1))
        "$M" run "$OUT/${g}_$obs.toml" --bus "$BUS" --log "$OUT/${g}_$obs.lcmlog" --run-id "$k" --bench-dir "$OUT/bench_$g"
        logs+=("$OUT/${g}_$obs.lcmlog")
    done
    "$M" bench down --dir "$OUT/bench_$g"
    trap - EXIT
done
"$M" plot "${logs[@]}" -o "$OUT/figures" > "$OUT/figures.txt"
for l in "${logs[@]}"; do
    "$M" report "$l" > "${l%.lcmlog}_report.txt"
done
.venv/bin/python tools/demo_sec5_report.py --sil build/bin/mehas-sil --out "$OUT" "${logs[@]}" > "$OUT/report_sec5.txt"
echo
cat "$OUT/report_sec5.txt"
echo
echo "demo sec5: done in $(( $(date +%s) - t_start )) s"
echo "  logs:    ${logs[*]}"
echo "  figures: $OUT/figures/ (sec5_fig10_states_*, sec5_fig11_errors_*, sec5_fig12..14, sec5_sync_error.png)"
echo "  reports: $OUT/report_sec5.txt, $OUT/*_report.txt"
