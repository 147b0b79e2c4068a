#!/usr/bin/env bash
# link_allowlist.sh MAP... - the library symbols a linked fixed-point (Cortex-M0+) image may pull
# in: the integer run-time helpers of libgcc, memcpy and memset (and their run-time ABI entry
# points __aeabi_memcpy/memset/memclr, which clang calls for struct copies and clears). Reads the linker map's
# "Archive member included to satisfy reference by file (symbol)" section, so it sees what the
# final link really took, transitive members included. Prints each map's verdict; exit 1 when
# any map names a symbol outside the list (for example __aeabi_ui2f, __aeabi_l2d, sinf).
set -euo pipefail
allow=(
  memcpy memset
  __aeabi_memcpy __aeabi_memcpy4 __aeabi_memcpy8 __aeabi_memset __aeabi_memset4 __aeabi_memset8
  __aeabi_memclr __aeabi_memclr4 __aeabi_memclr8
  __aeabi_uidiv __aeabi_uidivmod __aeabi_idiv __aeabi_idivmod __aeabi_idiv0 __aeabi_ldiv0
  __aeabi_ldivmod __aeabi_uldivmod __aeabi_lmul __aeabi_llsl __aeabi_llsr __aeabi_lasr __aeabi_lcmp __aeabi_ulcmp
  __udivmoddi4 __divdi3 __udivdi3 __moddi3 __umoddi3 __muldi3 __ashldi3 __ashrdi3 __lshrdi3
  __gnu_ldivmod_helper __gnu_uldivmod_helper __clzsi2 __clzdi2 __ctzsi2 __ctzdi2
  __gnu_thumb1_case_sqi __gnu_thumb1_case_uqi __gnu_thumb1_case_shi __gnu_thumb1_case_uhi __gnu_thumb1_case_si
)
rc=0
for map in "$@"; do
  [ -f "$map" ] || { echo "link-allowlist: $map: no such map file (link with -Wl,-Map)"; exit 2; }
  syms=$(awk '/^Archive member included/{on=1; next} on && /^(Discarded|Allocating|Memory)/{exit}
              on && /\(.*\)$/ && /^[ \t]/ {s=$NF; gsub(/[()]/, "", s); print s}' "$map" | sort -u)
  bad=()
  for s in $syms; do
    ok=0
    for a in "${allow[@]}"; do [ "$s" = "$a" ] && { ok=1; break; }; done
    [ $ok -eq 1 ] || bad+=("$s")
  done
  n=$(echo "$syms" | grep -c . || true)
  if [ ${#bad[@]} -gt 0 ]; then
    echo "link-allowlist: FAIL: $map pulls in library symbols outside the allowlist: ${bad[*]}"
    rc=1
  else
    echo "link-allowlist: $map: $n library symbols, all on the allowlist (integer helpers, memcpy, memset)"
  fi
done
exit $rc
