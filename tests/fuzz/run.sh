#!/usr/bin/env bash
# run.sh FUZZ_DIR SECONDS HARNESS... - runs each libFuzzer harness build/fuzz/fuzz_<h> for its
# share of SECONDS (SECONDS / number of harnesses, at least 1 s each) on its working corpus
# build/fuzz/corpus/<h> seeded from the checked-in tests/fuzz/corpus/<h> (which it never
# writes) and from the folders tests/fuzz/<h>.seeds lists (one per line, e.g. scenarios/ for the
# scenario harness, so every shipped scenario is a seed without a copy), with tests/fuzz/<h>.dict
# when present. A budget is wall time, not executions.
# Prints one line per harness (executions, new corpus units, findings) and a final
# "fuzz: N passed, N failed"; exits 1 when any harness found a crash, leak, timeout or
# sanitizer report (its log and the reproducer stay in build/fuzz/artifacts/<h>/).
set -uo pipefail
dir=$1; total=$2; shift 2
n=$#
[ "$n" -gt 0 ] || { echo "fuzz: no harnesses given"; exit 2; }
case $total in ''|*[!0-9]*) echo "fuzz: FUZZ_SECONDS must be a whole number of seconds, got '$total'"; exit 2;; esac
share=$(( total / n )); [ "$share" -ge 1 ] || share=1
# One input running longer than this is a hang: a finding. Generous, so a slow machine is no cause.
per_input_timeout=${FUZZ_INPUT_TIMEOUT:-60}
pass=0; fail=0
summary=()
echo "fuzz: $n harnesses, ${share} s each (FUZZ_SECONDS=$total)"
for h in "$@"; do
    bin=$dir/fuzz_$h
    work=$dir/corpus/$h; art=$dir/artifacts/$h; log=$art/log.txt
    seeds=tests/fuzz/corpus/$h
    mkdir -p "$work" "$art"
    rm -f "$art"/crash-* "$art"/leak-* "$art"/timeout-* "$art"/oom-*
    args=(-max_total_time="$share" -timeout="$per_input_timeout" -print_final_stats=1 -close_fd_mask=1
          -error_exitcode=77 -timeout_exitcode=78 -artifact_prefix="$art/")
    [ -f "tests/fuzz/$h.dict" ] && args+=(-dict="tests/fuzz/$h.dict")
    [ -f "tests/fuzz/$h.options" ] && read -r -a extra < "tests/fuzz/$h.options" && args+=("${extra[@]}")
    corp=("$work"); [ -d "$seeds" ] && corp+=("$seeds")
    if [ -f "tests/fuzz/$h.seeds" ]; then
        while read -r d; do [ -n "$d" ] && [ -d "$d" ] && corp+=("$d"); done < "tests/fuzz/$h.seeds"
    fi
    if [ ! -x "$bin" ]; then
        summary+=("$(printf '  %-12s FAIL: %s not built' "$h" "$bin")"); fail=$((fail + 1)); continue
    fi
    "$bin" "${args[@]}" "${corp[@]}" > "$log" 2>&1
    rc=$?
    execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
    units=$(ls "$work" | wc -l)
    found=$(ls "$art" | grep -cE '^(crash|leak|timeout|oom)-' || true)
    if [ "$rc" -eq 0 ] && [ "$found" -eq 0 ] && ! grep -qE 'ERROR: (AddressSanitizer|LeakSanitizer|libFuzzer)|runtime error:' "$log"; then
        summary+=("$(printf '  %-12s ok    %12s executions in %ss, corpus %s units, 0 findings' "$h" "${execs:-?}" "$share" "$units")")
        pass=$((pass + 1))
    else
        repro=$(ls "$art" | grep -E '^(crash|leak|timeout|oom)-' | head -1)
        summary+=("$(printf '  %-12s FAIL  %12s executions, rc %s, %s finding(s): %s (log %s)' "$h" "${execs:-?}" "$rc" "$found" "${repro:+$art/$repro}" "$log")")
        grep -m3 -E 'ERROR:|runtime error:|invariant broken' "$log" | sed 's/^/      /' >> "$art/summary.txt"
        summary+=("$(grep -m3 -E 'ERROR:|runtime error:|invariant broken' "$log" | sed 's/^/      /')")
        fail=$((fail + 1))
    fi
done
printf '%s\n' "${summary[@]}"
echo "fuzz: $pass passed, $fail failed"
[ "$fail" -eq 0 ]
