#!/usr/bin/env bash
# timed.sh TIMEFILE CMD [ARGS...]: run CMD; if it succeeds, write its wall-clock time in seconds
# (one number) to TIMEFILE, atomically. The exit code is CMD's. Used by `make demo` / `make bench`.
set -u
tf=$1
shift
t0=$(date +%s%N)
"$@"
rc=$?
t1=$(date +%s%N)
if [ "$rc" -eq 0 ]; then
    awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.6f\n", (b - a) / 1e9 }' >"$tf.tmp$$" && mv -f "$tf.tmp$$" "$tf"
fi
exit "$rc"
