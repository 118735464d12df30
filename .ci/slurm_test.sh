#!/usr/bin/env bash
# Issue 21's real Slurm test: a one-node cluster on localhost (munged, slurmctld, slurmd with a
# minimal slurm.conf written here), `oclab slurm --submit` of a small random sweep as a 3-task
# array job, one task cancelled mid-run with scancel, `--retry-failed`, and the merged
# leaderboard compared with the one of the same manifest run locally. The daemons are stopped
# on every exit.
#
# Usage: .ci/slurm_test.sh OCLAB_BINARY   (as root: it installs slurm-wlm and munge if missing)
set -euo pipefail
oclab=$(realpath "$1")
here=$(cd "$(dirname "$0")" && pwd)
fail() { echo "slurm test: $*" >&2; exit 1; }

if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
    [ "$(id -u)" = 0 ] || fail "slurm-wlm and munge are not installed and apt-get needs root"
    { apt-get install -y -qq --no-install-recommends slurm-wlm munge >/dev/null 2>&1 ||
        { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends slurm-wlm munge >/dev/null; }; } ||
        fail "apt-get could not install slurm-wlm and munge"
fi

work=$(mktemp -d /tmp/oclab-slurm.XXXXXX)
node=$(hostname -s)
export SLURM_CONF=$work/slurm.conf
stop() {
    for pid in "$work"/*.pid; do
        [ -e "$pid" ] && kill "$(cat "$pid")" 2>/dev/null || true
    done
    sleep 1
}
trap stop EXIT

# munge: its own key, socket and pid file, so no system service is touched.
mkdir -p "$work/munge" "$work/state" "$work/spool"
chmod 700 "$work/munge"
dd if=/dev/urandom of="$work/munge/munge.key" bs=1024 count=1 status=none
chmod 400 "$work/munge/munge.key"
munged --force --key-file="$work/munge/munge.key" --socket="$work/munge/socket" \
    --pid-file="$work/munged.pid" --log-file="$work/munged.log" --seed-file="$work/munge/seed" ||
    fail "munged did not start ($(cat "$work/munged.log" 2>/dev/null))"
cat >"$SLURM_CONF" <<EOF
ClusterName=oclab-ci
SlurmctldHost=$node
SlurmUser=root
AuthType=auth/munge
AuthInfo=socket=$work/munge/socket
CredType=cred/munge
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/slurmctld.log
SlurmdLogFile=$work/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
KillWait=20
NodeName=$node NodeAddr=127.0.0.1 CPUs=$(nproc) State=UNKNOWN
PartitionName=ci Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF
slurmctld -f "$SLURM_CONF" || fail "slurmctld did not start: $(cat "$work/slurmctld.log")"
slurmd -f "$SLURM_CONF" || fail "slurmd did not start: $(cat "$work/slurmd.log")"
# Bounded waits: a condition, a limit in seconds, what is awaited.
wait_for() {
    local limit=$2 t=0
    until eval "$1"; do
        sleep 0.5
        t=$((t + 1))
        [ "$t" -le $((limit * 2)) ] || fail "waited ${limit}s for $3"
    done
}
wait_for 'sinfo --noheader --states=idle --format=%n 2>/dev/null | grep -q .' 60 "the node to be idle"

# A copy: the test extends its sweep below.
manifest=$work/sweep.toml
cp "$here/slurm_sweep.toml" "$manifest"
results=$work/results
local=$work/local
"$oclab" run "$manifest" --results "$local" --quiet --jobs 2 >/dev/null

# The array job; task 2 is cancelled while one of its runs is running.
out=$("$oclab" slurm "$manifest" --shards 3 --results "$results" --submit)
echo "$out"
array=$(sed -n 's/^submitted array job \([0-9]*\) .*/\1/p' <<<"$out")
[ -n "$array" ] || fail "oclab slurm printed no array job id"
grep -q "squeue -j" <<<"$out" || fail "oclab slurm did not say how to follow the jobs"
running() { "$oclab" runs --results "$results/shard-2-of-3" --status running 2>/dev/null | awk 'NR > 1' | grep -q .; }
wait_for running 120 "a run of shard 2 to start"
scancel "${array}_2"
queued() { squeue --noheader --name=oclab-slurm-ci,oclab-slurm-ci-merge --format=%i | grep -q .; }
wait_for '! queued' 300 "the array and merge jobs to end"
log=$(cat "$results"/slurm/logs/oclab-slurm-ci-merge-*.out)
grep -q "did not finish" <<<"$log" || fail "the merge job did not report the cancelled shard:
$log"
"$oclab" runs --results "$results/shard-2-of-3" --status interrupted | awk 'NR > 1' | grep -q . ||
    fail "the cancelled run is not marked interrupted"

# Only shard 2 goes again; then the merged store ranks as the local run does.
out=$("$oclab" slurm "$manifest" --shards 3 --results "$results" --retry-failed --submit)
echo "$out"
grep -q "^shard 2/3: " <<<"$out" || fail "--retry-failed did not name shard 2"
! grep -q "^shard [13]/3: " <<<"$out" || fail "--retry-failed names finished shards"
grep -q "tasks 2 of 3" <<<"$out" || fail "--retry-failed did not resubmit task 2 alone"
wait_for '! queued' 300 "the retried task and its merge to end"
board() { "$oclab" leaderboard slurm-ci --results "$1" --format csv | rev | cut -d, -f3- | rev; }
[ "$(board "$results")" = "$(board "$local")" ] || fail "the merged leaderboard differs from the local one:
$(board "$results")
---
$(board "$local")"
grep -q "pdp.ioc" "$results/slurm/oclab-slurm-ci-leaderboard.txt" || fail "the merge job wrote no leaderboard"

# Extending the sweep submits only its new points, planned by the finished runs' wall times.
sed -i 's/^count = 3$/count = 5/' "$manifest"
out=$("$oclab" slurm "$manifest" --shards 3 --results "$results" --submit)
echo "$out"
grep -q "^plan: 4 run(s) in 3 shards (6 finished before, left out)" <<<"$out" ||
    fail "the extended sweep's plan is not its 4 new runs"
wait_for '! queued' 300 "the extension's tasks and merge to end"
grep -q "4 finished, 6 skipped" <<<"$("$oclab" run "$manifest" --results "$local" --quiet --jobs 2)" ||
    fail "the local run of the extended sweep did not run exactly the new points"
[ "$(board "$results")" = "$(board "$local")" ] || fail "the extended sweep's merged leaderboard differs from the local one"
echo "slurm test: passed (array job $array, a cancelled task retried, an extended sweep; merged leaderboards = local)"
