#!/usr/bin/env bash
# `make test`'s two lanes: CI machines have 2 cores, and each suite is one pytest process (the
# vcan VM under QEMU TCG is mostly one core too), so two suites run side by side.
#
# Usage: scripts/lanes.sh "TARGETS OF LANE A" "TARGETS OF LANE B"
#
# Each lane runs its make targets one after another (all of them, also after a failure). Lane A
# streams to the terminal; lane B writes to a log of its own (no interleaved lines), printed
# whole when lane A is done and lane B has ended. The script fails if either lane failed,
# naming the failed target, and prints each target's wall time. MAKE (from make) runs the
# targets.
set -uo pipefail

[ $# -eq 2 ] || { echo "usage: $0 'targets of lane A' 'targets of lane B'" >&2; exit 2; }
MAKE=${MAKE:-make}
PROJECT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$PROJECT"

LOG_B=$(mktemp /tmp/gslane-b-XXXXXX.log)
TIMES=$(mktemp -d /tmp/gslanes-XXXXXX)
say() { printf 'lanes: %s\n' "$*" >&2; }

# run_lane NAME TARGETS: every target in turn, also after one failed (each suite's failures are
# all shown); its time goes to $TIMES/NAME; exit status is the first failing target's (0 if all
# passed).
run_lane() {
    local name=$1 t start rc first=0
    for t in $2; do
        start=$(date +%s)
        "$MAKE" --no-print-directory "$t"
        rc=$?
        printf '%-16s %-8s %4d s  exit %d\n' "$t" "lane $name" $(($(date +%s) - start)) "$rc" >>"$TIMES/$name"
        [ "$rc" -eq 0 ] || [ "$first" -ne 0 ] || first=$rc
    done
    return "$first"
}

t0=$(date +%s)
say "lane A: $1 (output below); lane B: $2 (in the background, log $LOG_B, printed when it ends)"
# Lane B in its own session (its process group id is its pid), so an interrupt stops it whole.
setsid bash -c "$(declare -f run_lane); MAKE='$MAKE' TIMES='$TIMES' run_lane B '$2'" \
    >"$LOG_B" 2>&1 </dev/null &
pid_b=$!
trap 'kill -TERM -- -"$pid_b" 2>/dev/null; exit 130' INT TERM

run_lane A "$1"
rc_a=$?
[ "$rc_a" -eq 0 ] || say "lane A failed (exit $rc_a); waiting for lane B"
wait "$pid_b"
rc_b=$?
trap - INT TERM

echo "==================== lane B ($2): its log ===================="
cat "$LOG_B"
echo "==================== end of lane B's log ===================="
cat "$TIMES"/A "$TIMES"/B >&2 2>/dev/null
say "both lanes done in $(($(date +%s) - t0)) s: lane A exit $rc_a, lane B exit $rc_b"
rm -rf "$TIMES" "$LOG_B"
[ "$rc_a" -eq 0 ] && [ "$rc_b" -eq 0 ] && exit 0
[ "$rc_a" -ne 0 ] && say "FAILED: lane A ($1)"
[ "$rc_b" -ne 0 ] && say "FAILED: lane B ($2)"
exit 1
