"""``python -m rewardmux_worker check``: random steps offline, the problems named, the config block printed."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from rewardmux_worker.__main__ import main

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_a_sound_environment_gets_the_config_block_it_needs(capsys: pytest.CaptureFixture[str]) -> None:
    signals = str(EXAMPLES / "cartpole_fu_signals.py")
    assert main(["check", "--env", "CartPole-v1", "--signals", signals, "--steps", "300"]) == 0
    out = capsys.readouterr().out
    assert "# CartPole-v1: 300 random steps" in out and "#   φ pole_angle:" in out
    block = tomllib.loads("\n".join(line for line in out.splitlines() if not line.startswith("#")))
    assert block["env"]["id"] == "CartPole-v1"
    assert block["env"]["external"] == {
        "obs_dim": 4,
        "action": {"discrete": 2},
        "signals": ["cart_position", "pole_angle"],
        "worker": ["python", "-m", "rewardmux_worker", "--env", "CartPole-v1", "--signals", signals],
    }


def test_continuous_actions_get_their_bounds(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", "--env", "Pendulum-v1", "--steps", "50"]) == 0
    block = tomllib.loads("\n".join(line for line in capsys.readouterr().out.splitlines() if not line.startswith("#")))
    assert block["env"]["external"]["action"] == {"low": [-2.0], "high": [2.0]}
    assert block["env"]["external"]["obs_dim"] == 3


def test_a_signal_that_raises_or_is_not_finite_is_a_problem(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    signals = tmp_path / "signals.py"
    signals.write_text(
        "import math\n"
        "def right(o):\n    if o[0] > 0:\n        raise ValueError('right of centre')\n    return 0.0\n"
        "SIGNALS = {'right': right, 'log': lambda o: math.log(-1.0) if o[2] > 0 else 0.0}\n"
    )
    assert main(["check", "--env", "CartPole-v1", "--signals", str(signals), "--steps", "200"]) == 1
    out = capsys.readouterr().out
    assert "# problem: signal 'right' is not finite (or raised) at" in out
    assert "# problem: signal 'log' is not finite (or raised) at" in out
    assert "[env.external]" not in out, "no block for an environment with problems"
