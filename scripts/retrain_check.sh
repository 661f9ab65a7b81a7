#!/usr/bin/env bash
# Retrains the first EPISODES episodes of committed runs and compares their rows of episodes.csv (and
# evaluation.csv where the run has one) with the committed ones byte for byte: the check that a change
# left training bit for bit the same. A shorter budget changes no earlier episode.
#   scripts/retrain_check.sh [EPISODES] RUN_DIR...
set -euo pipefail
episodes=150
if [[ "${1:-}" =~ ^[0-9]+$ ]]; then episodes=$1; shift; fi
binary=${REWARDMUX:-target/release/rewardmux}
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
status=0
for run in "$@"; do
  name=$(basename "$run")
  # The budget table's episode count, whichever of the two spellings the config uses.
  sed -E "/^\[train\.budget\]/,/^\[/ s/^episodes = [0-9]+/episodes = $episodes/; s/^budget = \{ episodes = [0-9]+ \}/budget = { episodes = $episodes }/" \
    "$run/config.toml" >"$scratch/$name.toml"
  "$binary" train --quiet --config "$scratch/$name.toml" --out "$scratch/$name" >/dev/null
  same=yes
  if ! cmp -s <(head -n $((episodes + 1)) "$run/episodes.csv") "$scratch/$name/episodes.csv"; then same=no; fi
  if [[ -f "$run/evaluation.csv" ]]; then
    rows=$(wc -l <"$scratch/$name/evaluation.csv")
    if ! cmp -s <(head -n "$rows" "$run/evaluation.csv") "$scratch/$name/evaluation.csv"; then same=no; fi
  fi
  echo "$name: $episodes episodes, same: $same"
  [[ $same == yes ]] || status=1
done
exit $status
