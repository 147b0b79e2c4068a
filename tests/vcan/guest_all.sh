#!/usr/bin/env bash
# Inside the micro-VM: the HIL bench over vcan (guest_hil.sh), the further HIL cases the host
# listed in RESULTS_DIR/cases/list (guest_cases.sh: directed graphs, a leader, the [bus] model),
# then the supervisor's tests that
# exercise the bus transport (tests/py/test_supervisor.py -m transport: parameters, a logged run,
# the monitor) against a bench on socketcan:vcan0. Everything else in that file is independent
# of the bus and runs on the host (make test-py), so the slow VM runs only what needs SocketCAN.
#   guest_all.sh RESULTS_DIR SCENARIO.toml NUMERIC N_NODES
# Wall-clock limits are scaled by MEHAS_TIME_SCALE, which vm-run.sh's guest wrapper measures
# (tools/timescale.py) before this starts.
set -u
R=$1
TS=${MEHAS_TIME_SCALE:-20}
scaled() { awk -v b="$1" -v s="$TS" 'BEGIN { printf "%d", b * s + 0.5 }'; }
echo "guest: time scale $TS"
bash tests/vcan/guest_hil.sh "$@"
echo "guest: HIL part done"
[ -f "$R/cases/list" ] && bash tests/vcan/guest_cases.sh "$R/cases"
# LCM (truth from the emulator) needs multicast on the guest's loopback
ip link set lo up; ip link set lo multicast on; ip route add 224.0.0.0/4 dev lo 2>/dev/null || true
# a bench host's socket buffers: the emulated bench runs as fast as it can and Python (slow
# under TCG) must be able to queue a whole run's frames and truth messages
sysctl -q -w net.core.rmem_max=16777216 net.core.rmem_default=4194304
# The supervisor's per-reply timeout (0.5 s on the host), scaled to the guest's measured speed
export MEHAS_TEST_BUS=socketcan:vcan0 MEHAS_IN_VM=1
MEHAS_REPLY_TIMEOUT_S=$(awk -v s="$TS" 'BEGIN { v = 0.5 * s / 3; printf "%.2f", (v < 0.5 ? 0.5 : v) }')
# the supervisor heartbeat timeout (500 ms by default, tested on the host), scaled likewise
MEHAS_SUP_TIMEOUT_MS=$(awk -v s="$TS" 'BEGIN { v = 500 * s; printf "%d", (v < 5000 ? 5000 : v) }')
export MEHAS_REPLY_TIMEOUT_S MEHAS_SUP_TIMEOUT_MS
export PYTHONPATH="$PWD/supervisor:$PWD/build/gen/py"
# about 60 s on the reference host for these tests; allow ten times that, scaled
timeout "$(scaled 600)" .venv/bin/python -m pytest -q -p no:cacheprovider --durations=5 -m transport tests/py/test_supervisor.py \
    > "$R/supervisor_pytest.log" 2>&1
echo "$?" > "$R/supervisor_pytest.rc"
tail -3 "$R/supervisor_pytest.log"
exit 0
