#!/usr/bin/env bash
# Runs a command as root inside a micro-VM whose kernel has SocketCAN, with vcan0 and vcan1 up.
#
#   tools/vm/vm-run.sh [--timeout S] [--mem M] [--cpus N] [--verbose] RESULTS_DIR -- COMMAND...
#
# COMMAND runs in the repo root (same path as on the host), with <repo>/.venv/bin first in PATH,
# stdin from /dev/null, MEHAS_IN_VM=1 set. One argument is a shell snippet (run by bash -c);
# several are an argv, run as is.
#
# The guest sees the host's filesystem read-only, with throwaway overlays: /etc, /usr, /var, /tmp,
# ..., and the repo itself are writable in the guest, but those writes never reach the host.
# RESULTS_DIR is the one folder shared read-write: the guest writes there
#   guest.log   COMMAND's stdout and stderr        guest.rc        its exit code
#   guest.setup.log  vcan setup output              guest.started   guest uptime when COMMAND began
#   guest.sh    the wrapper the guest executes      vng.log         vng/qemu output (kernel console
#                                                                   too with --verbose)
# After the VM stops, this prints guest.log and exits with COMMAND's exit code.
# Exit 77 with one line "vm-run: SKIP: <reason>" when the VM cannot run the command (no qemu, setup
# failed, no vcan in the guest, boot did not finish). A COMMAND that started but stalled or ran
# past the cap gives exit 124 ("vm-run: FAIL: ...").
#
# Limits come from progress, not from a guess at this host's speed: the VM is stopped when neither
# its console (vng.log) nor COMMAND's output (guest.log) has grown and the guest's heartbeat
# (guest.alive, its uptime every 5 s) has not moved for the stall limit. The guest
# measures its own speed first (tools/timescale.py) and exports it as MEHAS_TIME_SCALE, so the
# command can scale its own limits (guest.timescale holds it).
#
# Options: --stall S    seconds without progress before the VM is stopped (default 240 times this
#                       host's time scale, tools/timescale.py; env VM_STALL)
#          --timeout S  a cap on the whole VM run, boot included (default 5400, env VM_TIMEOUT)
#          --mem M      guest memory, qemu syntax (default 1G, env VM_MEM)
#          --cpus N     guest CPUs (default 1, env VM_CPUS). The VM runs under TCG (no KVM here);
#                       with 2 vCPUs on this 2-CPU host the guest ran 3-5x slower than with 1.
#          --verbose    keep the kernel console in RESULTS_DIR/vng.log
# Environment: VM_KERNEL (a vmlinuz to use instead of running setup-vm.sh), VM_CACHE (see
# setup-vm.sh).
set -uo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd -P)
repo=$(cd "$here/../.." && pwd -P)
timeout_s=${VM_TIMEOUT:-5400}
stall_s=${VM_STALL:-}
mem=${VM_MEM:-1G}
cpus=${VM_CPUS:-1}
verbose=0

usage() { sed -n '2,4p' "$0" | sed 's/^# \{0,1\}//' >&2; exit 2; }
skip() { echo "vm-run: SKIP: $*"; exit 77; }
now() { date +%s.%N; }

while [ $# -gt 0 ]; do
    case $1 in
        --stall) stall_s=${2:?}; shift 2 ;;
        --stall=*) stall_s=${1#*=}; shift ;;
        --timeout) timeout_s=${2:?}; shift 2 ;;
        --timeout=*) timeout_s=${1#*=}; shift ;;
        --mem) mem=${2:?}; shift 2 ;;
        --mem=*) mem=${1#*=}; shift ;;
        --cpus) cpus=${2:?}; shift 2 ;;
        --cpus=*) cpus=${1#*=}; shift ;;
        --verbose|-v) verbose=1; shift ;;
        -h|--help) usage ;;
        --) usage ;;
        -*) echo "vm-run: unknown option $1" >&2; usage ;;
        *) break ;;
    esac
done
[ $# -ge 3 ] && [ "$2" = "--" ] || usage
res=$1
shift 2
mkdir -p "$res" || skip "cannot create results folder $res"
res=$(cd "$res" && pwd -P)
case $res in
    *[[:space:]=,]*) echo "vm-run: RESULTS_DIR must not contain blanks, '=' or ',': $res" >&2; exit 2 ;;
esac
rm -f "$res"/guest.{log,rc,rc.tmp,started,skip,setup.log,sh,timescale,alive} "$res/vng.log" "$res/setup.log"
if [ -z "$stall_s" ]; then
    host_ts=$(python3 "$repo/tools/timescale.py" 2>/dev/null || echo 1)
    stall_s=$(awk -v s="$host_ts" 'BEGIN { printf "%d", 240 * s }')
fi

t_start=$(now)

# ---- kernel, qemu, vng ------------------------------------------------------------------------
if [ -n "${VM_KERNEL:-}" ]; then
    kernel=$VM_KERNEL
else
    kernel=$(bash "$here/setup-vm.sh" 2>"$res/setup.log") \
        || skip "VM setup failed: $(grep -v '^$' "$res/setup.log" | tail -n1) (log: $res/setup.log)"
fi
[ -f "$kernel" ] || skip "kernel image $kernel not found"
command -v qemu-system-x86_64 >/dev/null || skip "qemu-system-x86_64 not found"
[ -x "$repo/.venv/bin/vng" ] || skip "vng not found in $repo/.venv (run tools/vm/setup-vm.sh)"

# ---- the wrapper the guest executes ------------------------------------------------------------
if [ $# -eq 1 ]; then
    cmd=(bash -c "$1")
else
    cmd=("$@")
fi
{
    echo '#!/bin/bash'
    echo '# Written by tools/vm/vm-run.sh; executed inside the VM as root.'
    printf 'res=%q\nrepo=%q\ncmd=(' "$res" "$repo"
    printf ' %q' "${cmd[@]}"
    printf ' )\n'
    printf 'export CI=%q\n' "${CI:-}"
    cat <<'EOF'
[ -n "$CI" ] || unset CI
export PATH="$repo/.venv/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"
export MEHAS_IN_VM=1 LC_ALL=C.UTF-8 PYTHONUNBUFFERED=1
[ -n "${HOME:-}" ] || export HOME=/root

# vcan0 and vcan1, up, with a long tx queue (bursts of frames must not be dropped).
vcan_setup() {
    modprobe -a vcan can-raw can-bcm || return 1
    local i
    for i in vcan0 vcan1; do
        ip link add dev "$i" type vcan && ip link set dev "$i" txqueuelen 10000 \
            && ip link set dev "$i" up || return 1
    done
    ip -d link show type vcan
}
if ! vcan_setup >"$res/guest.setup.log" 2>&1; then
    echo "vcan setup failed in the guest: $(tail -n1 "$res/guest.setup.log")" >"$res/guest.skip"
    exit 0
fi

cd "$repo" || { echo "cannot cd to $repo in the guest" >"$res/guest.skip"; exit 0; }
# the guest's speed against the reference machine (TCG: ~20x); commands scale their limits by it
MEHAS_TIME_SCALE=$("$repo/.venv/bin/python" "$repo/tools/timescale.py" 2>/dev/null || echo 20)
export MEHAS_TIME_SCALE
echo "$MEHAS_TIME_SCALE" >"$res/guest.timescale"
# a heartbeat for the host's watchdog: the guest is alive and scheduling (a hung kernel or qemu
# stops it); the command's own limits bound a command that runs but does not finish
( while sleep 5; do cat /proc/uptime >"$res/guest.alive"; done ) &
read -r up _ </proc/uptime
echo "$up" >"$res/guest.started"
"${cmd[@]}" </dev/null >"$res/guest.log" 2>&1
rc=$?
read -r up _ </proc/uptime
echo "$rc $up" >"$res/guest.rc.tmp" && mv -f "$res/guest.rc.tmp" "$res/guest.rc"
sync
EOF
} >"$res/guest.sh"
chmod +x "$res/guest.sh"

# ---- boot -------------------------------------------------------------------------------------
vng_args=(--run "$kernel" --disable-kvm --force-9p --cpus "$cpus" --memory "$mem"
          --rwdir="$res" --overlay-rwdir="$repo" --cwd "$repo")
[ "$verbose" = 1 ] && vng_args+=(--verbose)
t_boot=$(now)
# Through a pipe: qemu reopens /proc/self/fd/1 and /2 for its serial ports; on a plain file each
# reopen truncates it and writes at its own offset, leaving NULs and lost lines.
# In a session (and so a process group) of its own, so the watchdog can stop vng and qemu together.
setsid bash -c 'PATH="$1/.venv/bin:$PATH" "$1/.venv/bin/vng" "${@:3}" </dev/null 2>&1 | cat >"$2/vng.log"
                exit "${PIPESTATUS[0]}"' _ "$repo" "$res" "${vng_args[@]}" -- "bash $res/guest.sh" &
vng_pid=$!
# watchdog: progress is growth of the console log or the command's output
progress() { { stat -c %s "$res/vng.log" "$res/guest.log" 2>/dev/null; cat "$res/guest.alive" 2>/dev/null; } | tr '\n' ' '; }
last=$(progress); t_last=$(date +%s); t_first=$t_last; timed_out=0; stalled=0
while kill -0 "$vng_pid" 2>/dev/null; do
    sleep 1
    cur=$(progress); t=$(date +%s)
    if [ "$cur" != "$last" ]; then last=$cur; t_last=$t; fi
    if [ $((t - t_last)) -ge "$stall_s" ]; then stalled=1; fi
    if [ $((t - t_first)) -ge "$timeout_s" ]; then timed_out=1; fi
    if [ "$stalled" = 1 ] || [ "$timed_out" = 1 ]; then
        kill -TERM -- "-$vng_pid" 2>/dev/null; sleep 5; kill -KILL -- "-$vng_pid" 2>/dev/null
        break
    fi
done
wait "$vng_pid" 2>/dev/null
vng_rc=$?
[ "$stalled" = 1 ] || [ "$timed_out" = 1 ] && vng_rc=124
t_end=$(now)

# ---- result -----------------------------------------------------------------------------------
[ -f "$res/guest.skip" ] && skip "$(cat "$res/guest.skip") (log: $res/guest.setup.log)"
why="no progress for ${stall_s} s"
[ "$timed_out" = 1 ] && why="the ${timeout_s} s cap"
if [ "$stalled" = 1 ] || [ "$timed_out" = 1 ]; then timed_out=1; fi
if [ ! -f "$res/guest.started" ]; then
    if [ "$timed_out" = 1 ]; then
        skip "the VM did not boot ($why; log: $res/vng.log)"
    fi
    last=$(tr -d '\0\r' <"$res/vng.log" 2>/dev/null | grep -v '^[[:space:]]*$' | tail -n1 | sed 's/^[[:space:]]*//')
    skip "the VM stopped before running the command (vng exit $vng_rc${last:+: $last}; log: $res/vng.log)"
fi
[ -f "$res/guest.log" ] && cat "$res/guest.log"
read -r started _ <"$res/guest.started"
if [ ! -f "$res/guest.rc" ]; then
    if [ "$timed_out" = 1 ]; then
        echo "vm-run: FAIL: the command did not finish: $why (VM stopped; guest time scale $(cat "$res/guest.timescale" 2>/dev/null))"
        exit 124
    fi
    echo "vm-run: FAIL: the VM stopped while the command ran (kernel panic? out of memory? try --verbose; log: $res/vng.log)"
    exit 1
fi
read -r rc ended <"$res/guest.rc"
awk -v a="$t_start" -v b="$t_boot" -v e="$t_end" -v s="$started" -v f="$ended" 'BEGIN {
    printf "vm-run: timing: total %.1f s = setup %.1f s + VM %.1f s (guest boot to command %.1f s, command %.1f s)\n",
        e - a, b - a, e - b, s, f - s }' >&2
exit "$rc"
