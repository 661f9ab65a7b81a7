//! The built-in signal sets: the rows of the paper's Table 1 and Fu et al.'s (2019).

/// The radius R (metres) of the paper's Reacher signals. The paper's 1.5 cannot be metres (no
/// fingertip–target distance of Gymnasium's Reacher exceeds 0.45); 0.2 is both the radius of the disk
/// targets are drawn from and about the arm's reach (0.21), so far and near states each have a signal.
pub const REACHER_RADIUS: f64 = 0.2;

/// A preset: its name, the environment it is for, what it reproduces, and its signals.
pub struct Preset {
    /// Name used in configs and `--signals`.
    pub name: &'static str,
    /// Gymnasium id whose features it uses.
    pub env_id: &'static str,
    /// Where the signals come from.
    pub source: &'static str,
    /// `(name, expression)` per signal.
    pub signals: &'static [(&'static str, &'static str)],
}

/// Every preset: the rows of the paper's Table 1 and the Fu et al. (2019) signal sets.
///
/// Table 1 prints CartPole as φ₁ = −10·pole_angle, φ₂ = −cart_position, but the text says each signal
/// "rewarded the agent for keeping the corresponding state component near zero", so both take `abs`.
/// The Reacher indicator `d ≤ R` is written `(1 + signum(R − d)) / 2` (exmex has no comparisons): it is ½
/// at exactly d = R, a set of measure zero.
pub const PRESETS: &[Preset] = &[
    Preset {
        name: "paper-cartpole",
        env_id: "CartPole-v1",
        source: "paper Table 1",
        signals: &[("pole_angle", "-10 * abs(pole_angle)"), ("cart_position", "-abs(cart_position)")],
    },
    Preset {
        name: "paper-pendulum",
        env_id: "Pendulum-v1",
        source: "paper Table 1",
        signals: &[("upright", "cos(pole_angle)"), ("upright_slow", "-abs(pole_angular_velocity) * cos(pole_angle)")],
    },
    Preset {
        name: "paper-mountaincar",
        env_id: "MountainCarContinuous-v0",
        source: "paper Table 1",
        signals: &[("position", "car_position"), ("velocity_position", "10 * car_velocity + car_position / 10")],
    },
    Preset {
        name: "paper-reacher",
        env_id: "Reacher-v5",
        source: "paper Table 1, R = 0.2",
        signals: &[
            ("near", "-fingertip_target_distance * (1 + signum(0.2 - fingertip_target_distance)) / 2"),
            ("far", "-fingertip_target_distance * (1 - signum(0.2 - fingertip_target_distance)) / 2"),
        ],
    },
    Preset {
        name: "fu-cartpole",
        env_id: "CartPole-v1",
        source: "Fu et al. 2019",
        signals: &[("cart_position", "-abs(cart_position)"), ("pole_angle", "-abs(pole_angle)")],
    },
    Preset {
        name: "fu-mountaincar",
        env_id: "MountainCarContinuous-v0",
        source: "Fu et al. 2019",
        signals: &[
            ("position", "car_position"),
            ("velocity", "car_velocity"),
            ("height", "0.45 * sin(3 * car_position) + 0.55"),
        ],
    },
];
