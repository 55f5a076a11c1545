#!/usr/bin/env bash
# One poll of a running experiments/gpu_session.sh, as a device call:
#   bash /tmp/repo/experiments/gpu_poll.sh OUT_DIR SECONDS TARBALL
# Waits until SECONDS have passed, the session has ended, or a stage has failed since this poll
# began (so a failure is seen in seconds, not at the end of a long sleep); then prints the
# session log and the last lines of the stages that ran meanwhile, and packs OUT_DIR into
# TARBALL without what cannot come back (checkpoints, the compilation cache, profiler traces).
set -u
out=$1 seconds=$2 tarball=$3
for _ in $(seq 10); do [ -e "$out/session.pid" ] && break; sleep 1; done  # a session started just now
[ -e "$out/session.pid" ] || { echo "no session in $out: start experiments/gpu_session.sh first"; exit 2; }
since=$(mktemp)  # the poll's start: stages whose logs or exit codes are newer ran meanwhile
running() { [ -e "$out/session.pid" ] && kill -0 "$(cat "$out/session.pid")" 2> /dev/null; }
failed_since() {
  local rc
  for rc in $(find "$out" -maxdepth 1 -name '*.rc' -newer "$since"); do
    [ "$(cat "$rc")" != 0 ] && return 0
  done
  return 1
}
end=$((SECONDS + seconds))
while [ $SECONDS -lt $end ] && running && ! failed_since; do sleep 2; done
if failed_since; then echo "== poll: a stage failed"; elif ! running; then echo "== poll: the session is not running"; fi
cat "$out/session.log" 2> /dev/null
newest=$(ls -t "$out"/*.log 2> /dev/null | grep -v '/session.log$' | head -n 1)  # the stage running now, or the last
for log in $( (find "$out" -maxdepth 1 -name '*.log' ! -name session.log -newer "$since"; echo "$newest") | sort -u); do
  echo "## $log"
  tail -n 4 "$log"
done
rm -f "$since"
tar czf "$tarball" --exclude=checkpoints --exclude=jax-cache --exclude='trace-*' -C "$(dirname "$out")" "$(basename "$out")"
