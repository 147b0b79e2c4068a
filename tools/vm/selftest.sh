#!/usr/bin/env bash
# Self-test of the vcan micro-VM: boots once (tools/vm/vm-run.sh) and checks inside that
#   - vcan0 and vcan1 exist, are up and have txqueuelen 10000,
#   - a frame sent with `cansend vcan0 123#DEADBEEF` is seen by `candump -L -n 1 vcan0` running in
#     the background (its output: RESULTS_DIR/candump.log),
#   - Python opens and binds socket(AF_CAN, SOCK_RAW, CAN_RAW),
#   - RESULTS_DIR is writable from the guest (it is: that is how the results come back).
# Prints PASS/FAIL (or SKIP) and the timing. Exit 0 pass, 1 fail, 77 skip.
#
#   tools/vm/selftest.sh [RESULTS_DIR]     (default: <repo>/build/vm/selftest)
set -uo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd -P)
repo=$(cd "$here/../.." && pwd -P)

# ---- guest side: `selftest.sh --in-guest RESULTS_DIR`, run by vm-run.sh inside the VM ----------
if [ "${1:-}" = "--in-guest" ]; then
    res=$2
    fails=0
    ok() { echo "ok: $*"; }
    bad() { echo "FAIL: $*"; fails=$((fails + 1)); }
    echo "info: kernel $(uname -r), $(nproc) CPU(s), $(awk '/MemTotal/ {print int($2/1024)}' /proc/meminfo) MiB"

    for i in vcan0 vcan1; do
        line=$(ip -d link show dev "$i" 2>&1 | tr '\n' ' ')
        case $line in
            *"<NOARP,UP,LOWER_UP>"*"qlen 10000"*vcan*) ok "$i exists, up, qlen 10000" ;;
            *) bad "$i: $line" ;;
        esac
    done

    rm -f "$res/candump.log"
    candump -L -n 1 vcan0 >"$res/candump.log" 2>&1 &
    dump=$!
    # Resend until candump has the frame: it may not be listening yet (everything is slow in TCG).
    for _ in $(seq 1 25); do
        sleep 0.2
        cansend vcan0 123#DEADBEEF || { bad "cansend failed"; break; }
        sleep 0.2
        kill -0 "$dump" 2>/dev/null || break
    done
    if kill -0 "$dump" 2>/dev/null; then
        kill "$dump"
        bad "candump saw no frame in 10 s"
    fi
    wait "$dump" 2>/dev/null
    if grep -Eq '^\([0-9]+\.[0-9]+\) vcan0 123#DEADBEEF$' "$res/candump.log"; then
        ok "candump saw: $(cat "$res/candump.log")"
    else
        bad "candump output: $(cat "$res/candump.log")"
    fi

    if out=$(python3 -c '
import socket, sys
s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
s.bind(("vcan0",))
print(sys.executable, sys.version.split()[0])' 2>&1); then
        ok "python socket(AF_CAN, SOCK_RAW, CAN_RAW) opened and bound to vcan0 ($out)"
    else
        bad "python AF_CAN socket: $out"
    fi

    if echo probe >"$res/rwdir.probe" && rm "$res/rwdir.probe"; then ok "RESULTS_DIR writable"; else bad "RESULTS_DIR not writable"; fi
    if touch "$PWD/.vm-write-probe" 2>/dev/null; then
        rm -f "$PWD/.vm-write-probe"
        echo "info: repo $PWD writable in the guest (overlay; writes stay in the guest)"
    else
        echo "info: repo $PWD read-only in the guest"
    fi
    exit $((fails > 0))
fi

# ---- host side --------------------------------------------------------------------------------
res=${1:-$repo/build/vm/selftest}
t0=$(date +%s.%N)
"$here/vm-run.sh" --timeout "${VM_TIMEOUT:-180}" "$res" -- bash "$here/selftest.sh" --in-guest "$res"
rc=$?
t1=$(date +%s.%N)
wall=$(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.1f", b - a }')
boot=$(cat "$res/guest.started" 2>/dev/null || echo "?")
case $rc in
    0) echo "selftest: PASS (VM wall time ${wall} s; guest uptime when the checks began: ${boot} s)"; exit 0 ;;
    77) echo "selftest: SKIP (see the vm-run line above)"; exit 77 ;;
    *) echo "selftest: FAIL (exit $rc; VM wall time ${wall} s; results in $res)"; exit 1 ;;
esac
