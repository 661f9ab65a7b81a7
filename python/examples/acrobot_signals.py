"""Shaping signals for Gymnasium's Acrobot-v1 (swing the tip above the bar; −1 per step until then).

Observation: cos θ1, sin θ1, cos θ2, sin θ2, θ̇1, θ̇2. The tip's height above the pivot is
−cos θ1 − cos(θ1 + θ2) (the goal is > 1), with cos(θ1 + θ2) = cos θ1 cos θ2 − sin θ1 sin θ2.
"""

import math


def tip_height(o):
    return -float(o[0]) - (float(o[0]) * float(o[2]) - float(o[1]) * float(o[3]))


def swing_energy(o):
    # Kinetic energy of the two links, scaled to about 1 at the speeds a swing-up reaches.
    return (float(o[4]) ** 2 + float(o[5]) ** 2) / (4 * math.pi) ** 2


SIGNALS = {"tip_height": tip_height, "swing_energy": swing_energy}
