#!/usr/bin/env bash
# Soak: one learner, WORKERS (default 4) Rust and as many Python workers on loopback for MINUTES (default
# 30), one worker killed (SIGKILL: no deregistration) and restarted every KILL_EVERY seconds (default
# 180, Rust and Python in turn), and every process's resident memory, open files and threads sampled every
# SAMPLE seconds (default 30) from /proc. Churn: KILL_EVERY=3 SAMPLE=3 scripts/soak.sh 10.
#   scripts/soak.sh [MINUTES] [OUT_DIR]        (after scripts/setup.sh and cargo build --release; BIN=…
#                                              for another build of rewardmux)
# Writes OUT_DIR/samples.csv (seconds,role,pid,rss_kib,fds,threads) and prints, per role, the first and
# last sample and the largest: flat memory is the goal. Then the learner's own books: registrations
# held (killed workers' entries leave after --worker-idle-seconds), refused batches, and whether every
# transition it admitted reached replay. Stops everything it started when it ends.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
minutes="${1:-30}"
out="${2:-$root/runs/soak-$(date +%s)}"
kill_every="${KILL_EVERY:-180}"
sample_every="${SAMPLE:-30}"
bin="${BIN:-$root/target/release/rewardmux}"
workers="${WORKERS:-4}"
python="$root/.native/worker-venv/bin/python"
mkdir -p "$out"

cat > "$out/config.toml" <<'TOML'
signals = "fu-cartpole"
[env]
id = "CartPole-v1"
[agent]
kind = "dqn"
[strategy]
kind = "select"
[train]
budget = { steps = 1000000000 }
TOML

pids=()
cleanup() { kill "${pids[@]}" 2>/dev/null || true; wait 2>/dev/null || true; }
trap cleanup EXIT

"$bin" learner --listen 127.0.0.1:0 --config "$out/config.toml" --out "$out/run" --keep-checkpoints 2 \
  > "$out/learner.log" 2>&1 &
learner=$!
pids+=("$learner")
for _ in $(seq 50); do grep -q "listening on" "$out/learner.log" && break; sleep 0.2; done
url="http://$(sed -n 's/^listening on //p' "$out/learner.log" | head -n 1)"
echo "soak: learner $learner at $url, $minutes min, a worker killed every ${kill_every}s; samples in $out"

declare -A role
start_worker() { # start_worker KIND INDEX
  if [ "$1" = rust ]; then
    "$bin" worker --learner "$url" --name "rust-$2" > /dev/null 2>&1 &
  else
    "$python" -m rewardmux_worker --learner "$url" --env CartPole-v1 \
      --signals "$root/python/examples/cartpole_fu_signals.py" --name "python-$2" > /dev/null 2>&1 &
  fi
  local pid=$!
  pids+=("$pid")
  role[$pid]="$1-worker"
  eval "${1}_$2=$pid"
}
role[$learner]=learner
for k in $(seq 0 $(( workers - 1 ))); do start_worker rust "$k"; start_worker python "$k"; done

echo "seconds,role,pid,rss_kib,fds,threads" > "$out/samples.csv"
sample() { # sample SECONDS
  for pid in "${!role[@]}"; do
    [ -d "/proc/$pid" ] || continue
    rss=$(awk '/^VmRSS/ {print $2}' "/proc/$pid/status")
    threads=$(awk '/^Threads/ {print $2}' "/proc/$pid/status")
    fds=$(ls "/proc/$pid/fd" | wc -l)
    echo "$1,${role[$pid]},$pid,$rss,$fds,$threads" >> "$out/samples.csv"
  done
}

begin=$(date +%s)
next_kill=$kill_every
turn=0
while :; do
  now=$(( $(date +%s) - begin ))
  [ "$now" -ge $(( minutes * 60 )) ] && break
  sample "$now"
  if [ "$now" -ge "$next_kill" ]; then
    kind=$([ $(( turn % 2 )) -eq 0 ] && echo rust || echo python)
    index=$(( (turn / 2) % workers ))
    victim_var="${kind}_${index}"
    victim="${!victim_var}"
    kill -9 "$victim" 2>/dev/null || true
    unset "role[$victim]"
    start_worker "$kind" "$index"
    echo "soak: ${now}s killed $kind worker $index ($victim), restarted as ${!victim_var}"
    next_kill=$(( next_kill + kill_every ))
    turn=$(( turn + 1 ))
  fi
  sleep "$sample_every"
done
sample "$(( $(date +%s) - begin ))"

"$bin" status --learner "$url" --json > "$out/status.json" || true
"$python" - "$out/status.json" "$workers" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
live = 2 * int(sys.argv[2])
listed = len(s["workers"])
print(f"learner: {s['env_steps']} transitions admitted, {s['updates']} updates, {s['rejected_batches']} batches refused; "
      f"{listed} registrations held ({sum(w['connected'] for w in s['workers'])} connected, {live} workers alive)")
# Replay keeps the newest `capacity` transitions: everything admitted reached it when it holds that many.
expected = min(s["env_steps"], s["replay_capacity"])
print(f"replay holds {s['replay_len']} of the {expected} it must hold if no admitted transition was lost")
PY
"$python" - "$out/samples.csv" <<'PY'
import csv, sys, collections
rows = list(csv.DictReader(open(sys.argv[1])))
by_role = collections.defaultdict(list)
for r in rows:
    by_role[r["role"]].append(r)
print("| process | samples | RSS first → last (max), MiB | open files first → last (max) | threads first → last (max) |")
print("|---|---|---|---|---|")
for role, rs in sorted(by_role.items()):
    first, last = rs[0], rs[-1]
    mib = lambda r: int(r["rss_kib"]) / 1024
    print(f"| {role} | {len(rs)} | {mib(first):.1f} → {mib(last):.1f} ({max(map(mib, rs)):.1f}) | "
          f"{first['fds']} → {last['fds']} ({max(int(r['fds']) for r in rs)}) | "
          f"{first['threads']} → {last['threads']} ({max(int(r['threads']) for r in rs)}) |")
PY
