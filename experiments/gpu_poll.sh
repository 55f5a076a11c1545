#!/usr/bin/env bash
# One poll of a running experiments/gpu_session.sh, as a device call:
#   bash /tmp/repo/experiments/gpu_poll.sh OUT_DIR SECONDS TARBALL
# Waits until SECONDS have passed, the session has ended, or a stage has ended since the last
# poll ended: a failure is seen in seconds, not at the end of a long sleep, and a finished
# stage's results come back at once (a machine can be taken back mid-call, and then nothing of
# that call comes back). Then prints the session log and the last lines of the stages that ran
# meanwhile, and packs OUT_DIR into TARBALL without what cannot come back (checkpoints, the
# compilation cache, profiler traces).
set -u
out=$1 seconds=$2 tarball=$3
# Stages whose exit codes or logs are newer than this ran since the last poll (its mark in
# OUT_DIR). At the first poll every stage counts (a mark from 1970): a stage that failed before
# this poll began, in the session's first moments, is reported, not missed.
first_mark=$(mktemp)
trap 'rm -f "$first_mark"' EXIT
touch -d @0 "$first_mark"
# session.pid lives as long as the session (a session started just now writes it within a second;
# JTROAC_POLL_START_WAIT seconds, 10 unless set, are allowed for it); session.log stays after it,
# so a session that has ended is polled after 2 s (a new one in an old directory has written its
# pid by then)
for waited in $(seq 0 $(("${JTROAC_POLL_START_WAIT:-10}" - 1))); do
  [ -e "$out/session.pid" ] && break
  [ -e "$out/session.log" ] && [ "$waited" -ge 2 ] && break
  sleep 1
done
[ -e "$out/session.pid" ] || [ -e "$out/session.log" ] || { echo "no session in $out: start experiments/gpu_session.sh first"; exit 2; }
since=$first_mark
[ -e "$out/.last-poll" ] && since=$out/.last-poll
running() { kill -0 "$(cat "$out/session.pid" 2> /dev/null)" 2> /dev/null; }
ended_since() { find "$out" -maxdepth 1 -name '*.rc' -newer "$since" | grep -q .; }
failed_since() {
  local rc
  for rc in $(find "$out" -maxdepth 1 -name '*.rc' -newer "$since"); do
    [ "$(cat "$rc")" != 0 ] && return 0
  done
  return 1
}
end=$((SECONDS + seconds))
while [ $SECONDS -lt $end ] && running && ! ended_since; do sleep 2; done
# the next poll's mark, taken now: a stage that ends while this one reports is the next one's
mark=$(mktemp "$out/.poll.XXXXXX")
ended_since && sleep 2  # the session's log (through tee) may lag its stage's exit code a moment
if failed_since; then echo "== poll: a stage failed"
elif ! running; then echo "== poll: the session is not running"
elif ended_since; then echo "== poll: a stage ended"; fi
cat "$out/session.log" 2> /dev/null
newest=$(ls -t "$out"/*.log 2> /dev/null | grep -v '/session.log$' | head -n 1)  # the stage running now, or the last
for log in $( (find "$out" -maxdepth 1 -name '*.log' ! -name session.log -newer "$since"; echo "$newest") | sort -u); do
  echo "## $log"
  tail -n 4 "$log"
done
mv "$mark" "$out/.last-poll"
# a live directory: a log growing, or a temporary file renamed away, while it is read is expected,
# not an error (tar's exit 1: some files differed; the tarball is whole)
tar czf "$tarball" --warning=no-file-changed --warning=no-file-removed --exclude=checkpoints --exclude=jax-cache \
  --exclude='trace-*' -C "$(dirname "$out")" "$(basename "$out")"
rc=$?
[ $rc -le 1 ] || exit $rc
