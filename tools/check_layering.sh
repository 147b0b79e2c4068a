#!/usr/bin/env bash
# tools/check_layering.sh - the repository's layering rules (README.md "Layout"):
#
#   1. nothing under firmware/ (nor config/, the host library the node links) includes anything
#      under sim/, directly or through another header
#      (a config/ header that included a sim/ header would break it for the node too);
#   2. the firmware a target runs (everything under firmware/ except the Linux port,
#      firmware/port/linux, and the host glue, firmware/port/host) includes nothing from config/;
#   3. the node binary links no code compiled from sim/ (no plant, load, bus model or SIL).
#
# usage: tools/check_layering.sh includes FILE...   rules 1 and 2 for each C file or header.
#            Each #include "..." is resolved as the compiler would (the file's own directory,
#            then the -I directories of $INC in order), in every #if branch, and the headers it
#            resolves to are followed. $INC is the full host include path, sim/ included, so a
#            sim/ header is found and reported. A second opinion: `$CC -MM $INC` lists what the
#            preprocessor really reads (the active branches).
#        tools/check_layering.sh link BINARY...    rule 3: the compile units in the binary's DWARF
#            (so the binary must have debug info; without it the check fails, it never passes
#            unseen).
# Exit 0 when every file and binary keeps the rules; 1 with one line per violation; 2 on bad use.
set -u
CC=${CC:-cc}
INC=${INC:-}
mode=${1:-}
[ $# -ge 2 ] || { echo "usage: $0 includes FILE... | link BINARY..." >&2; exit 2; }
shift

inc_dirs=()
for w in $INC; do
    case $w in -I*) inc_dirs+=("${w#-I}") ;; esac
done

fail=0
violation() { echo "layering: FAIL: $*"; fail=1; }

# resolve NAME FROM_FILE: prints the repository path the quoted include resolves to, or nothing
resolve() {
    local name=$1 from=$2 d
    if [ -f "$(dirname "$from")/$name" ]; then realpath --relative-to=. "$(dirname "$from")/$name"; return; fi
    for d in "${inc_dirs[@]}"; do
        if [ -f "$d/$name" ]; then realpath --relative-to=. "$d/$name"; return; fi
    done
}

under_target_fw() {   # firmware that a target builds (rule 2)
    case $1 in firmware/port/linux/*|firmware/port/host/*) return 1 ;; firmware/*) return 0 ;; *) return 1 ;; esac
}

check_file() {
    local top=$1 seen=" " queue=("$1") f name r
    while [ ${#queue[@]} -gt 0 ]; do
        f=${queue[0]}; queue=("${queue[@]:1}")
        case $seen in *" $f "*) continue ;; esac
        seen="$seen$f "
        while IFS= read -r name; do
            r=$(resolve "$name" "$f")
            [ -n "$r" ] || continue     # a system header or one the build generates
            case $r in
                sim/*) violation "$top: #include \"$name\" resolves to $r$([ "$f" = "$top" ] || echo " (included from $f)")" ;;
                config/*) if under_target_fw "$top"; then
                              violation "$top: #include \"$name\" resolves to $r (target firmware uses no host configuration)"; fi ;;
            esac
            queue+=("$r")
        done < <(sed -nE 's/^[[:space:]]*#[[:space:]]*include[[:space:]]*"([^"]+)".*/\1/p' "$f")
    done
    # the preprocessor's own list (active branches only)
    local deps
    if deps=$($CC -MM -MG $INC "$top" 2>/dev/null); then
        for r in $(echo "$deps" | tr -d '\\' | tr ' ' '\n' | grep -v ':$' | sed '/^$/d'); do
            r=$(realpath -m --relative-to=. "$r")
            case $r in sim/*) violation "$top: the preprocessor reads $r" ;; esac
        done
    fi
}

case $mode in
includes)
    for f in "$@"; do
        [ -f "$f" ] || { echo "layering: $f: no such file" >&2; exit 2; }
        check_file "$f"
    done
    [ $fail -eq 0 ] && echo "layering: includes: $# files, none resolves into sim/ (and target firmware not into config/)"
    ;;
link)
    for b in "$@"; do
        [ -f "$b" ] || { echo "layering: $b: no such file" >&2; exit 2; }
        cus=$(readelf --debug-dump=info --dwarf-depth=1 "$b" 2>/dev/null | grep -A12 'DW_TAG_compile_unit' \
              | sed -nE 's/.*DW_AT_name[[:space:]]*:.*: (.*)$/\1/p; s/.*DW_AT_name[[:space:]]*: ([^(].*)$/\1/p' | sort -u)
        if [ -z "$cus" ]; then violation "$b: no DWARF compile units (built without -g?): cannot check what it links"; continue; fi
        while IFS= read -r cu; do
            rel=$(realpath -m --relative-to=. "$cu")
            case $rel in sim/*) violation "$b links code compiled from $rel" ;; esac
        done <<< "$cus"
        [ $fail -eq 0 ] && echo "layering: link: $b: $(echo "$cus" | wc -l) compile units, none from sim/"
    done
    ;;
*) echo "usage: $0 includes FILE... | link BINARY..." >&2; exit 2 ;;
esac
exit $fail
