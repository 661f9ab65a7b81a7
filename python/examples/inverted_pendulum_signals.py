"""Shaping signals for Gymnasium's InvertedPendulum-v5 (MuJoCo; +1 per step while the pole stands).

Observation: cart position, pole angle, cart velocity, pole angular velocity.
"""

SIGNALS = {
    "upright": lambda o: -abs(float(o[1])),
    "centred": lambda o: -abs(float(o[0])),
}
