"""Fu et al. 2019's CartPole signals, as the built-in preset `fu-cartpole` defines them
(crates/envs/src/signals.rs): observation = (cart position, cart velocity, pole angle, pole angular velocity)."""

SIGNALS = {
    "cart_position": lambda o: -abs(float(o[0])),
    "pole_angle": lambda o: -abs(float(o[2])),
}
