#!/usr/bin/env bash
# Inside the micro-VM: the HIL bench over vcan (guest_hil.sh), then the supervisor's test suite
# (tests/py/test_supervisor.py) against a bench on socketcan:vcan0.
#   guest_all.sh RESULTS_DIR SCENARIO.toml NUMERIC N_NODES
set -u
R=$1
bash tests/vcan/guest_hil.sh "$@"
echo "guest: HIL part done"
# LCM (truth from the emulator) needs multicast on the guest's loopback
ip link set lo up; ip link set lo multicast on; ip route add 224.0.0.0/4 dev lo 2>/dev/null || true
# a bench host's socket buffers: the emulated bench runs as fast as it can and Python (slow
# under TCG) must be able to queue a whole run's frames and truth messages
sysctl -q -w net.core.rmem_max=16777216 net.core.rmem_default=4194304
# Python under TCG with a busy lockstep bench on one vCPU answers slowly: allow 3 s per reply
export MEHAS_TEST_BUS=socketcan:vcan0 MEHAS_IN_VM=1 MEHAS_REPLY_TIMEOUT_S=3
# the supervisor heartbeat (500 ms by default, tested on the host) with slack for TCG (~20x slower)
export MEHAS_SUP_TIMEOUT_MS=5000
export PYTHONPATH="$PWD/supervisor:$PWD/build/gen/py"
timeout 1500 .venv/bin/python -m pytest -q -p no:cacheprovider tests/py/test_supervisor.py > "$R/supervisor_pytest.log" 2>&1
echo "$?" > "$R/supervisor_pytest.rc"
tail -3 "$R/supervisor_pytest.log"
exit 0
