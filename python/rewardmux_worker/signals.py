"""Shaping signals from a Python file: it defines ``SIGNALS``, a dict (or a list of pairs) from a
signal's name to a callable φ(observation) → float, in the order the learner's selector sees them.
The names must be the run config's (``[env.external] signals``, or the built-in preset's names).
"""

from __future__ import annotations

import pathlib
import runpy

from .environment import Signal


def load_signals(path: str | pathlib.Path) -> list[Signal]:
    """The ``SIGNALS`` of the file at ``path``, checked: names are distinct strings, values callable."""
    namespace = runpy.run_path(str(path))
    if "SIGNALS" not in namespace:
        raise ValueError(f"{path}: defines no SIGNALS (a dict from signal name to a function of the observation)")
    raw = namespace["SIGNALS"]
    pairs = list(raw.items()) if isinstance(raw, dict) else list(raw)
    names = [name for name, _ in pairs]
    for name, phi in pairs:
        if not isinstance(name, str) or not name:
            raise ValueError(f"{path}: signal name {name!r} is not a non-empty string")
        if not callable(phi):
            raise ValueError(f"{path}: signal {name!r} is not callable")
    if len(set(names)) != len(names):
        raise ValueError(f"{path}: signal names repeat: {names}")
    return pairs
