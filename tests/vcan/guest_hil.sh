#!/usr/bin/env bash
# Runs inside the micro-VM (tools/vm/vm-run.sh): the HIL bench over SocketCAN vcan.
#   guest_hil.sh RESULTS_DIR SCENARIO.toml NUMERIC N_NODES
# Field bus vcan0 (captured with candump -L), I/O bus vcan1. While the run is going, frames are
# injected on the field bus with cansend: bad CRC, a repeated alive counter, an unknown id and a
# wrong length. Everything the host checks is written to RESULTS_DIR.
set -u
R=$1
S=$2
NUM=${3:-float}
B=build/bin
N=${4:?number of nodes}
echo "guest: $(uname -r), $N nodes, numeric $NUM"
ip -details link show vcan0 | head -3

candump -L vcan0 > "$R/field.candump" 2> "$R/candump.err" &
CD=$!
sleep 0.3
pids=()
for i in $(seq 1 "$N"); do
    # supervision has its own tests; under TCG (~20x slower) the emulator's heartbeat gaps grow
    $B/mehas-node --bus socketcan:vcan0 --node "$i" --numeric "$NUM" --scenario "$S" --sup-timeout-ms 10000 \
        > "$R/node$i.log" 2>&1 &
    pids+=($!)
done
$B/mehas-emu --bus socketcan:vcan0 --scenario "$S" --lockstep --csv "$R/hil.csv" --csv-digits 17 --lcm none \
    > "$R/emu.log" 2>&1 &
EMU=$!

# wait for the run to start, then inject
# up to 30 s on the reference host, scaled by the guest's measured speed
for _ in $(seq 1 "$(awk -v s="${MEHAS_TIME_SCALE:-20}" 'BEGIN { printf "%d", 600 * s }')"); do grep -q "started" "$R/emu.log" 2>/dev/null && break; sleep 0.05; done
HB=$($B/mehas-canframe encode sup_heartbeat 0 7 run_id=1 sup_state=0)
{
    for k in 1 2 3 4 5; do
        cansend vcan0 102#00112233445566FF        # STATE of node 2 with a bad CRC
        # the same counter three times, back to back (one process): a repetition at least once even
        # when the emulator's own heartbeat (another session, which restarts counter tracking)
        # lands between two of them
        $B/mehas-canpipe send socketcan:vcan0 "$HB" "$HB" "$HB"
        cansend vcan0 7F3#0102030405060708        # not a mehas id
        cansend vcan0 101#0011                    # node 1's STATE id, DLC 2
        sleep 0.05
    done
} > "$R/inject.log" 2>&1
echo "injected: 5 x (bad CRC, repeated counter, unknown id, wrong length)" >> "$R/inject.log"

wait $EMU
echo "emulator rc $?" > "$R/emu.rc"
for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null; done
for p in "${pids[@]}"; do wait "$p"; done
sleep 0.2
kill -TERM $CD 2>/dev/null; wait $CD 2>/dev/null
echo "guest: done; $(wc -l < "$R/field.candump") field frames captured"
cat "$R/emu.log"
exit 0
