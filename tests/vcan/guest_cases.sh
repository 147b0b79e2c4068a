#!/usr/bin/env bash
# Runs inside the micro-VM after guest_hil.sh: more HIL cases over SocketCAN vcan, lockstep, no
# injection (guest_hil.sh covers that). The host (test_vcan.py) wrote one line per case into
# CASES_DIR/list:  NAME NUMERIC N_NODES BUS   (BUS 1: the scenario has a [bus] table, so the
# emulator also writes its bus report). Each case's scenario is CASES_DIR/NAME.toml; its truth,
# logs and report go to CASES_DIR/NAME/.
#   guest_cases.sh CASES_DIR
set -u
C=$1
B=build/bin
# the bench bus (the host can try this script on udp: MEHAS_CASES_BUS=udp)
BUS=${MEHAS_CASES_BUS:-socketcan:vcan0}
TS=${MEHAS_TIME_SCALE:-20}
while read -r name num n bus; do
    [ -n "$name" ] || continue
    d="$C/$name"
    mkdir -p "$d"
    echo "guest: case $name ($n nodes, $num, bus model $bus)"
    pids=()
    for i in $(seq 1 "$n"); do
        $B/mehas-node --bus "$BUS" --node "$i" --numeric "$num" --scenario "$C/$name.toml" \
            --sup-timeout-ms 10000 > "$d/node$i.log" 2>&1 &
        pids+=($!)
    done
    extra=()
    [ "$bus" = 1 ] && extra=(--bus-report "$d/bus.json")
    # the emulator waits for the nodes' heartbeats itself (its start timeout, scaled here)
    $B/mehas-emu --bus "$BUS" --scenario "$C/$name.toml" --lockstep --csv "$d/hil.csv" --csv-digits 17 \
        --lcm none --start-timeout-s "$(awk -v s="$TS" 'BEGIN { printf "%d", 10 * s + 0.5 }')" \
        --node-timeout-ms "$(awk -v s="$TS" 'BEGIN { printf "%d", 2000 * s + 0.5 }')" "${extra[@]}" \
        > "$d/emu.log" 2>&1
    echo "emulator rc $?" > "$d/emu.rc"
    for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null; done
    for p in "${pids[@]}"; do wait "$p"; done
    grep -h "periods in" "$d/emu.log"
done < "$C/list"
echo "guest: cases done"
exit 0
