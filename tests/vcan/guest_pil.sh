#!/usr/bin/env bash
# Runs inside the micro-VM (tools/vm/vm-run.sh): a QEMU micro:bit node (the M0+ fixed image)
# linked to SocketCAN vcan0 by mehas-slcan-link; the supervisor's link then sees its heartbeat
# and reads a parameter back over vcan0. Everything the host checks is written to RESULTS_DIR.
#   guest_pil.sh RESULTS_DIR
set -u
R=$1
PORT=5601
echo "guest: $(uname -r)"
qemu-system-arm -M microbit -nographic -monitor none \
    -serial tcp:127.0.0.1:$PORT,server=on,wait=off,nodelay=on -kernel build/arm/microbit.elf \
    -device loader,addr=0x20003FFC,data=0x4D480001,data-len=4 > "$R/qemu.log" 2>&1 &
Q=$!
# the guest runs under TCG: generous, documented limits (a boot takes 0.05 s on the host)
build/bin/mehas-slcan-link --bus socketcan:vcan0 --node 1=127.0.0.1:$PORT --handshake-timeout-s 300 > "$R/link.log" 2>&1 &
L=$!
candump -L vcan0 > "$R/field.candump" 2>/dev/null &
CD=$!
PYTHONPATH=supervisor timeout 600 python3 - "$R" <<'PY'
import sys
from mehas_supervisor.link import Link
with Link("socketcan:vcan0") as lk:
    lk.wait_nodes([1], lambda v: v.state == 1, "the QEMU node IDLE on vcan0", 300)
    v = lk.read(1, "theta1")
    open(sys.argv[1] + "/result.txt", "w").write(f"idle numeric={int(lk.nodes[1].signals['numeric'])} theta1={v:.9g}\n")
    print("guest: node 1 IDLE on vcan0, theta1 =", v)
PY
rc=$?
kill $L $Q $CD 2>/dev/null
wait $L 2>/dev/null
exit $rc
