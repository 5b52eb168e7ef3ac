#!/usr/bin/env bash
# The sanitizer build's gtests (make test-sanitize): each binary split into 2 x JOBS gtest shards (GTEST_TOTAL_SHARDS,
# GTEST_SHARD_INDEX; more shards than jobs, so that one slow shard does not hold the end), JOBS shards at a time, in
# the order given (the slowest binary first); one log and JUnit file per shard.
#   .ci/sanitize_tests.sh DEVEL_DIR RESULTS_DIR JOBS TEST...
# ASAN_OPTIONS / UBSAN_OPTIONS come from the caller. Exits 1 when a shard fails (a failed test or any sanitizer
# report) or a binary was not built; the failed shard's log is printed.
set -uo pipefail
devel=$1 results=$2 jobs=$3
shift 3
shards=$((2 * jobs))
mkdir -p "$results"
missing=""
runs=()
for t in "$@"; do
  bin=$(find "$devel/lib" -name "$t" -type f | head -n 1)
  if [ -z "$bin" ]; then
    missing="$missing $t"
    continue
  fi
  for ((i = 0; i < shards; ++i)); do
    runs+=("$bin $t $i")
  done
done
shard() {
  local bin=$1 t=$2 i=$3 shards=$4 results=$5
  local out="$results/$t.$i"
  local start=$SECONDS
  if GTEST_TOTAL_SHARDS=$shards GTEST_SHARD_INDEX=$i "$bin" --gtest_output="xml:$out.xml" > "$out.log" 2>&1; then
    echo "test-sanitize: $t shard $((i + 1))/$shards: $(grep -E '^\[  PASSED  \]' "$out.log" | head -n 1) ($((SECONDS - start)) s)"
  else
    tail -n 80 "$out.log"
    echo "test-sanitize: $t shard $((i + 1))/$shards FAILED ($((SECONDS - start)) s; log: $out.log)"
    return 1
  fi
}
export -f shard
status=0
printf '%s\n' "${runs[@]}" | xargs -P "$jobs" -L 1 bash -c 'shard "$0" "$1" "$2" '"$shards $results" || status=1
if [ -n "$missing" ]; then
  echo "test-sanitize: not built:$missing"
  status=1
fi
exit $status
