"""Shaping signals for Gymnasium's MuJoCo HalfCheetah-v5 (run forward; the reward is the forward speed
minus a control cost). Observation (17, positions without the root's x): obs[0] root height, obs[1]
torso angle, obs[8] forward velocity of the root."""


def forward_speed(o):
    return float(o[8])


def upright(o):
    # Zero when the torso is level, negative as it pitches (a flipped cheetah runs on its back).
    return -abs(float(o[1]))


SIGNALS = {"forward_speed": forward_speed, "upright": upright}
