#!/usr/bin/env bash
# What lockstep costs: `rewardmux run --workers 1` on CartPole (configs/default.toml: DQN 64x64, select)
# for 20,000 steps with and without [train] lockstep, twice each, and `rewardmux train` on the lockstep
# config. Prints each run's closing line.
set -euo pipefail
binary=${REWARDMUX:-target/release/rewardmux}
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
for lockstep in false true; do
  sed -e "s/^seed = 0/seed = 0\nlockstep = $lockstep/" -e 's/budget = { episodes = 300 }/budget = { steps = 20000 }/' \
    configs/default.toml >"$scratch/lockstep-$lockstep.toml"
  for rep in 1 2; do
    "$binary" run --workers 1 --config "$scratch/lockstep-$lockstep.toml" --out "$scratch/run-$lockstep-$rep" |
      grep "env steps" | sed "s/^/run, lockstep $lockstep, #$rep: /"
  done
done
"$binary" train --quiet --config "$scratch/lockstep-true.toml" --out "$scratch/train" | head -1 | sed "s/^/train: /"
