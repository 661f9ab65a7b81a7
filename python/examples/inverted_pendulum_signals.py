"""Shaping signals for Gymnasium's InvertedPendulum-v5 (MuJoCo; +1 per step while the pole stands).

Observation: cart position, pole angle, cart velocity, pole angular velocity. The episode ends when
|pole angle| > 0.2 (the cart's track is about ±1).

Both potentials are positive where the pole stands and reach 0 at the edge. A terminal state's
potential is 0 (the shaping stays potential-based), so falling costs a transition φ(s): with the
earlier −|angle| and −|position| it *paid* |angle| + |position| instead, and DDPG with selection
balanced for 10 steps at best in 20,000 (a best 50-episode mean of 10.2, against 129.0 with these).
"""

SIGNALS = {
    "upright": lambda o: 1.0 - abs(float(o[1])) / 0.2,
    "centred": lambda o: 1.0 - abs(float(o[0])),
}
