#!/usr/bin/env bash
# tools/netns-run.sh CMD [ARGS...] - runs CMD in a new private network namespace whose loopback
# is up, multicast-capable and carries the 224.0.0.0/4 route, so UDP multicast buses (mehas udp,
# python-can udp_multicast) work and stay private. Exports MEHAS_NETNS=1 to CMD. The exit status
# is CMD's (125 when the namespace could not be set up).
#   root:      unshare -n
#   otherwise: unshare -rn (needs unprivileged user namespaces)
set -euo pipefail

die() { echo "netns-run.sh: $*" >&2; exit 125; }

[[ $# -ge 1 ]] || { echo "usage: tools/netns-run.sh CMD [ARGS...]" >&2; exit 2; }

find_ip() {
    local p
    for p in "$(command -v ip 2>/dev/null || true)" /usr/sbin/ip /sbin/ip /usr/bin/ip /bin/ip; do
        if [[ -n "$p" && -x "$p" ]]; then echo "$p"; return 0; fi
    done
    return 1
}

if [[ "${MEHAS_NETNS_STAGE:-}" == inner ]]; then
    # second stage: we are inside the new namespace
    unset MEHAS_NETNS_STAGE
    IP="$(find_ip)" || die "the 'ip' command (iproute2) was not found"
    "$IP" link set lo up || die "ip link set lo up failed"
    "$IP" link set lo multicast on || die "ip link set lo multicast on failed"
    "$IP" route add 224.0.0.0/4 dev lo || die "ip route add 224.0.0.0/4 dev lo failed"
    export MEHAS_NETNS=1
    exec "$@"
fi

command -v unshare >/dev/null 2>&1 || die "the 'unshare' command (util-linux) was not found"
find_ip >/dev/null || die "the 'ip' command (iproute2) was not found"
self="$(readlink -f "${BASH_SOURCE[0]}")"

if [[ "$(id -u)" -eq 0 ]] && unshare -n true 2>/dev/null; then
    flags=(-n)
elif unshare -rn true 2>/dev/null; then
    flags=(-rn)
else
    why="$(unshare -rn true 2>&1 || true)"
    die "cannot create a private network namespace: 'unshare -n' needs root and 'unshare -rn' failed (${why:-unknown error}); unprivileged user namespaces may be disabled (sysctl kernel.unprivileged_userns_clone / user.max_user_namespaces)"
fi

exec unshare "${flags[@]}" -- env MEHAS_NETNS_STAGE=inner bash "$self" "$@"
