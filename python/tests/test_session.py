"""A whole session against the real learner: registration with the environment's shape, the weights
stream, credit-limited batches, and the stop when the learner says the run is finished. The learner
binary comes from $REWARDMUX_BIN (the Rust test that runs these sets it) or the checkout's build."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from rewardmux_worker import WorkerOptions, run_worker
from rewardmux_worker.signals import load_signals

ROOT = Path(__file__).resolve().parents[2]
CONFIG = """signals = "fu-cartpole"
[env]
id = "CartPole-v1"
[agent]
kind = "dqn"
hidden = [16, 16]
[strategy]
kind = "select"
[train]
budget = { steps = 1500 }
"""


def _learner_binary() -> Path:
    given = os.environ.get("REWARDMUX_BIN")
    candidates = [Path(given)] if given else [ROOT / "target" / kind / "rewardmux" for kind in ("debug", "release")]
    for path in candidates:
        if path.exists():
            return path
    pytest.skip("no rewardmux binary: build it (cargo build) or set REWARDMUX_BIN")


def test_a_session_trains_a_run_to_its_budget_and_stops(tmp_path: Path) -> None:
    config = tmp_path / "config.toml"
    config.write_text(CONFIG)
    command = [str(_learner_binary()), "learner", "--listen", "127.0.0.1:0", "--config", str(config)]
    learner = subprocess.Popen([*command, "--out", str(tmp_path / "run")], stdout=subprocess.PIPE, text=True)
    try:
        assert learner.stdout is not None
        address = learner.stdout.readline().strip().removeprefix("listening on ")
        signals = load_signals(ROOT / "python" / "examples" / "cartpole_fu_signals.py")
        options = WorkerOptions(learner=f"http://{address}", env="CartPole-v1", signals=signals, num_envs=2)
        counters = run_worker(options)
        assert learner.wait(timeout=60) == 0
    finally:
        learner.kill()
    assert counters.sessions == 1 and counters.env_steps >= 1500 and counters.episodes > 0, counters
    rows = (tmp_path / "run" / "episodes.csv").read_text().splitlines()
    # The learner records what it took before the budget; the worker also counts what it acted after.
    assert rows[0].startswith("episode,") and 0 < len(rows) - 1 <= counters.episodes
