#!/usr/bin/env bash
# Inside the micro-VM: a bus-off error frame on vcan0 while the bench runs faults every node
# (SocketCAN error frames through CAN_RAW_ERR_FILTER); a RESET is refused until a "restarted"
# error frame says the controller is back.
#   guest_busoff.sh RESULTS_DIR SCENARIO.toml
set -u
R=$1 S=$2 B=build/bin
HB() { $B/mehas-canframe encode sup_heartbeat 0 "$1" run_id=0 sup_state=0 session_id=4242; }
RST() { $B/mehas-canframe encode run_cmd 0 "$1" cmd=4 run_id=0 t0_tick=0; }
pids=()
for i in 1 2; do
    $B/mehas-node --bus socketcan:vcan0 --node "$i" --scenario "$S" --sup-timeout-ms 0 > "$R/node$i.log" 2>&1 &
    pids+=($!)
done
candump -L vcan0,0:0,#FFFFFFFF > "$R/field.candump" 2>&1 &   # every frame, error frames too
CD=$!
$B/mehas-emu --bus socketcan:vcan0 --scenario "$S" --lockstep --lcm none > "$R/emu.log" 2>&1 &
EMU=$!
for _ in $(seq 1 1200); do grep -q "started" "$R/emu.log" 2>/dev/null && break; sleep 0.05; done
sleep 0.5
cansend vcan0 20000040#0000000000000000      # CAN_ERR_FLAG | CAN_ERR_BUSOFF
sleep 1.0
cansend vcan0 "$(HB 0)"                      # a supervisor session, then RESET_FAULT: refused (bus off)
cansend vcan0 "$(RST 0)"
sleep 1.0
cansend vcan0 20000100#0000000000000000      # CAN_ERR_FLAG | CAN_ERR_RESTARTED: the bus is back
sleep 1.0
cansend vcan0 "$(RST 1)"                     # now accepted
sleep 1.0
wait $EMU
echo "emulator rc $?" > "$R/emu.rc"
for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null; done
for p in "${pids[@]}"; do wait "$p"; done
sleep 0.2
kill -TERM $CD 2>/dev/null; wait $CD 2>/dev/null
echo "guest: bus-off part done"
exit 0
