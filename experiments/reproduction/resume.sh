#!/bin/bash
# `jaxwalk reproduce` interrupted (SIGTERM) in a phase, then rerun, against one
# uninterrupted run: the summaries must be equal but for the wall times.
#   experiments/reproduction/resume.sh [PHASE]   (PHASE: the phase to kill in, default 2/4)
# A background job of a script ignores SIGINT, so the interrupt is SIGTERM (exit 143).
set -u
cd "$(dirname "$0")/../.."
J=${JAXWALK:-.venv/bin/jaxwalk}
PHASE=${1:-2/4}
ARGS="reproduce configs/paper_original.toml --points 3 --steps 3"
D=$(mktemp -d)
t0=$(date +%s)
$J $ARGS --out "$D/killed" > "$D/killed.log" 2>&1 &
pid=$!
until grep -q "^$PHASE" "$D/killed.log" 2>/dev/null || ! kill -0 $pid 2>/dev/null; do sleep 1; done
kill -TERM $pid; wait $pid; echo "interrupted in $PHASE: exit $? after $(( $(date +%s) - t0 )) s; kept: $(ls "$D/killed/chunks" | tr '\n' ' ')"
t1=$(date +%s); $J $ARGS --out "$D/killed" > "$D/resumed.log" 2>&1
echo "resumed: exit $? in $(( $(date +%s) - t1 )) s"; grep -E "^[0-9]/4" "$D/resumed.log"
t2=$(date +%s); $J $ARGS --out "$D/whole" > "$D/whole.log" 2>&1; echo "uninterrupted: exit $? in $(( $(date +%s) - t2 )) s"
python3 - "$D" <<'PY'
import json, sys
d = sys.argv[1]
a, b = (json.load(open(f"{d}/{k}/summary.json")) for k in ("killed", "whole"))
for s in (a, b):
    s.pop("wall_time_s"), s.pop("wall_time_by_phase_s")
same = json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
print("summaries equal but for wall times:", same, "" if same else [k for k in a if a[k] != b[k]])
PY
