//! Shaping signals: potentials φ(s) over an environment's named state features.
//!
//! A signal is an expression such as `-10 * abs(pole_angle)`, compiled once (exmex) and evaluated
//! without allocation. Shaping rewards are always potential-based (Ng et al. 1999; the paper's Eq. 3):
//! F = γ·φ(s′) − φ(s), with **φ(s′) = 0 when s′ is terminal** (see [`potential_difference`]): the
//! episode's potential is then zero after its end, so the shaping terms telescope to −φ(s₀) and the
//! optimal policy is unchanged. A truncated s′ keeps its φ: the episode was cut, not ended.

use exmex::prelude::*;
use serde::{Deserialize, Serialize};

use crate::EnvError;

mod presets;

pub use presets::{PRESETS, Preset, REACHER_RADIUS};

/// One named signal, as written in a config: `{ name = "angle", expr = "-10 * abs(pole_angle)" }`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SignalDef {
    /// Shown in metrics and status.
    pub name: String,
    /// An exmex expression over the environment's feature names (`abs`, `sin`, `cos`, `sqrt`, `min`,
    /// `max`, `signum`, `^`, …).
    pub expr: String,
}

/// A run's signals: a preset name or a list of definitions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged, try_from = "toml::Value")]
pub enum SignalsConfig {
    /// One of [`PRESETS`].
    Preset(String),
    /// User-defined signals.
    Custom(Vec<SignalDef>),
}

/// Parsed by hand rather than as serde's untagged enum, whose only message is "data did not match any
/// variant": a bad `[[signals]]` table is named with what is wrong with it.
impl TryFrom<toml::Value> for SignalsConfig {
    type Error = String;

    fn try_from(value: toml::Value) -> Result<Self, String> {
        match value {
            toml::Value::String(name) => Ok(SignalsConfig::Preset(name)),
            toml::Value::Array(tables) => tables
                .into_iter()
                .enumerate()
                .map(|(i, table)| {
                    table.try_into().map_err(|e: toml::de::Error| format!("signal {}: {}", i + 1, e.message()))
                })
                .collect::<Result<_, _>>()
                .map(SignalsConfig::Custom),
            other => Err(format!(
                "signals is a preset name (\"paper-cartpole\") or [[signals]] tables with name and expr, not {}",
                other.type_str()
            )),
        }
    }
}

impl Default for SignalsConfig {
    fn default() -> Self {
        SignalsConfig::Custom(Vec::new())
    }
}

impl SignalsConfig {
    /// Refuses a preset made for another environment: its feature names may exist there too (CartPole
    /// and Pendulum both have `pole_angle`) but mean other things.
    pub fn check_for(&self, env_id: &str) -> Result<(), EnvError> {
        let SignalsConfig::Preset(name) = self else { return Ok(()) };
        match PRESETS.iter().find(|p| p.name == name) {
            Some(preset) if preset.env_id != env_id => Err(EnvError::BadSignal(format!(
                "the preset {name:?} is made for {}, not {env_id}: write [[signals]] tables for {env_id} \
                 (`rewardmux env list` shows its feature names)",
                preset.env_id
            ))),
            _ => Ok(()),
        }
    }

    /// The signal definitions, with a preset resolved.
    pub fn definitions(&self) -> Result<Vec<SignalDef>, EnvError> {
        match self {
            SignalsConfig::Custom(defs) => Ok(defs.clone()),
            SignalsConfig::Preset(name) => {
                let preset = PRESETS.iter().find(|p| p.name == name).ok_or_else(|| {
                    let known: Vec<_> = PRESETS.iter().map(|p| p.name).collect();
                    EnvError::BadSignal(format!("unknown preset {name:?} (known: {})", known.join(", ")))
                })?;
                Ok(preset
                    .signals
                    .iter()
                    .map(|(name, expr)| SignalDef { name: (*name).into(), expr: (*expr).into() })
                    .collect())
            }
        }
    }
}

/// The functions an expression may call, `abs(x)`: exmex's unary operators with a name.
pub fn functions() -> Vec<&'static str> {
    named_operators(|op| op.has_unary())
}

/// The named operators written between their operands, `x min y`: exmex's binary ones with a name.
pub fn infix_operators() -> Vec<&'static str> {
    named_operators(|op| op.has_bin() && !op.has_unary())
}

fn named_operators(keep: impl Fn(&exmex::Operator<'static, f64>) -> bool) -> Vec<&'static str> {
    use exmex::MakeOperators;
    let mut names: Vec<&'static str> = exmex::FloatOpsFactory::<f64>::make()
        .iter()
        .filter(|op| keep(op) && op.repr().chars().all(|c| c.is_ascii_alphanumeric()))
        .map(|op| op.repr())
        .collect();
    names.sort_unstable();
    names.dedup();
    names
}

/// What to write instead of the unknown function `name`.
fn unknown_function_hint(name: &str, known: &[&str]) -> String {
    if infix_operators().contains(&name) {
        format!("{name} is written between its operands, `x {name} y`")
    } else {
        format!("the functions: {}; between two operands: {}", known.join(", "), infix_operators().join(", "))
    }
}

/// Most features a built-in environment has, and one signal may use (the stack buffer of one evaluation).
pub(crate) const MAX_FEATURES: usize = 16;

struct CompiledSignal {
    name: String,
    expr: FlatEx<f64>,
    /// For each of the expression's variables (exmex orders them alphabetically), its feature index.
    feature_of_var: Vec<usize>,
}

/// Compiled signals of one environment.
pub struct SignalSet {
    signals: Vec<CompiledSignal>,
    features: usize,
}

impl std::fmt::Debug for SignalSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.signals.iter().map(|s| &s.name)).finish()
    }
}

impl SignalSet {
    /// Compiles `defs` against `count` features, a variable's index given by `index_of` (`None`: no such
    /// feature; `known` lists the names for the error). A built-in environment's features are its
    /// registry entry's ([`SignalSet::compile`]), an external environment's its observation
    /// ([`crate::ExternalEnv::signal_set`]).
    pub fn compile_over(
        id: &str,
        known_features: &str,
        index_of: impl Fn(&str) -> Option<usize>,
        count: usize,
        defs: &[SignalDef],
    ) -> Result<Self, EnvError> {
        let mut signals = Vec::with_capacity(defs.len());
        let known = functions();
        for def in defs {
            if signals.iter().any(|s: &CompiledSignal| s.name == def.name) {
                return Err(EnvError::BadSignal(format!("signal {:?} is defined twice", def.name)));
            }
            if let Some(unknown) = crate::scan::unknown_function(&def.expr, &known) {
                return Err(EnvError::BadSignal(format!(
                    "signal {:?}: unknown function {unknown:?} in {:?} ({})",
                    def.name,
                    def.expr,
                    unknown_function_hint(unknown, &known)
                )));
            }
            if let Some((at, literal)) = crate::scan::exponent_literal(&def.expr) {
                let decimal = literal.parse::<f64>().map_or_else(|_| "a decimal".to_owned(), |v| v.to_string());
                return Err(EnvError::BadSignal(format!(
                    "signal {:?}: {literal} at position {at} of {:?} is in exponent notation, which the grammar \
                     has not (it would read as {} times a feature named e): write {decimal}",
                    def.name,
                    def.expr,
                    literal.split(['e', 'E']).next().unwrap_or(literal)
                )));
            }
            if let Some(at) = crate::negated_power::negated_power(&def.expr) {
                return Err(EnvError::BadSignal(format!(
                    "signal {:?}: the sign at position {at} of {:?} binds tighter than ^, so it reads as the \
                     power of the negated value (-x ^ 2 is +x²): write -(x ^ 2) for the negated power, or \
                     (-x) ^ 2",
                    def.name, def.expr
                )));
            }
            let expr = exmex::parse::<f64>(&def.expr).map_err(|e| {
                EnvError::BadSignal(format!(
                    "signal {:?}: cannot parse {:?}{}: {}",
                    def.name,
                    def.expr,
                    position_hint(&def.expr, e.msg()),
                    e.msg()
                ))
            })?;
            let feature_of_var: Vec<usize> = expr
                .var_names()
                .iter()
                .map(|var| {
                    index_of(var).ok_or_else(|| {
                        let at = def.expr.find(var.as_str()).unwrap_or(0);
                        EnvError::BadSignal(format!(
                            "signal {:?}: unknown feature {var:?} at position {at} of {:?} ({id} has: {known_features})",
                            def.name, def.expr,
                        ))
                    })
                })
                .collect::<Result<_, _>>()?;
            if feature_of_var.len() > MAX_FEATURES {
                return Err(EnvError::BadSignal(format!(
                    "signal {:?} uses {} features; one signal may use at most {MAX_FEATURES}",
                    def.name,
                    feature_of_var.len()
                )));
            }
            signals.push(CompiledSignal { name: def.name.clone(), expr, feature_of_var });
        }
        Ok(Self { signals, features: count })
    }

    /// Number of signals n.
    pub fn len(&self) -> usize {
        self.signals.len()
    }

    /// Whether there are no signals.
    pub fn is_empty(&self) -> bool {
        self.signals.is_empty()
    }

    /// Signal names, in order.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.signals.iter().map(|s| s.name.as_str())
    }

    /// Writes φᵢ(s) for every signal from the state's `features`; returns how many values are not
    /// finite (NaN, ±∞, or an evaluation error), which the caller must not train on.
    pub fn evaluate(&self, features: &[f64], out: &mut [f32]) -> usize {
        debug_assert_eq!(features.len(), self.features);
        let mut nonfinite = 0;
        let mut vars = [0.0f64; MAX_FEATURES];
        for (signal, o) in self.signals.iter().zip(out.iter_mut()) {
            for (v, &f) in vars.iter_mut().zip(&signal.feature_of_var) {
                *v = features[f];
            }
            let value = signal.expr.eval(&vars[..signal.feature_of_var.len()]).unwrap_or(f64::NAN) as f32;
            nonfinite += usize::from(!value.is_finite());
            *o = value;
        }
        nonfinite
    }
}

/// Where in `expr` the parser's complaint points: the first quoted token of the message found in it.
fn position_hint(expr: &str, msg: &str) -> String {
    msg.split(['\'', '`', '"'])
        .skip(1)
        .step_by(2)
        .filter(|token| !token.is_empty())
        .find_map(|token| expr.find(token))
        .map(|at| format!(" at position {at}"))
        .unwrap_or_default()
}

/// The potential-based shaping term ΔΦ = γ·φ(s′)·(1 − terminated) − φ(s) (paper Eq. 3).
pub fn potential_difference(phi: f32, next_phi: f32, gamma: f32, terminated: bool) -> f32 {
    let next = if terminated { 0.0 } else { next_phi };
    gamma * next - phi
}

#[cfg(test)]
mod tests {
    use super::*;

    fn compile(env: &str, exprs: &[&str]) -> Result<SignalSet, EnvError> {
        let defs: Vec<_> =
            exprs.iter().enumerate().map(|(i, e)| SignalDef { name: format!("s{i}"), expr: (*e).into() }).collect();
        SignalSet::compile(env, &defs)
    }

    #[test]
    fn cartpole_paper_preset_gives_hand_computed_values() {
        let set =
            SignalSet::compile("CartPole-v1", &SignalsConfig::Preset("paper-cartpole".into()).definitions().unwrap())
                .unwrap();
        let mut phi = [0.0f32; 2];
        // features: cart_position, cart_velocity, pole_angle, pole_angular_velocity
        assert_eq!(set.evaluate(&[-0.5, 3.0, -0.1, 2.0], &mut phi), 0);
        assert!((phi[0] - -1.0).abs() < 1e-6, "{phi:?}"); // −10·|−0.1|
        assert!((phi[1] - -0.5).abs() < 1e-6, "{phi:?}"); // −|−0.5|
    }

    #[test]
    fn variables_map_to_features_whatever_their_alphabetical_order() {
        // exmex orders variables alphabetically: pole_angle < x… here "cart_velocity" < "pole_angle".
        let set = compile("CartPole-v1", &["pole_angle - 2 * cart_velocity"]).unwrap();
        let mut phi = [0.0f32];
        set.evaluate(&[0.0, 1.0, 5.0, 0.0], &mut phi);
        assert_eq!(phi[0], 3.0);
    }

    #[test]
    fn every_preset_compiles_for_its_environment() {
        for preset in PRESETS {
            let defs = SignalsConfig::Preset(preset.name.into()).definitions().unwrap();
            let set = SignalSet::compile(preset.env_id, &defs).unwrap();
            assert_eq!(set.len(), preset.signals.len(), "{}", preset.name);
        }
    }

    #[test]
    fn pendulum_mountaincar_and_fu_presets_by_hand() {
        let eval = |preset: &str, features: &[f64]| {
            let p = PRESETS.iter().find(|p| p.name == preset).unwrap();
            let set =
                SignalSet::compile(p.env_id, &SignalsConfig::Preset(preset.into()).definitions().unwrap()).unwrap();
            let mut out = vec![0.0f32; set.len()];
            assert_eq!(set.evaluate(features, &mut out), 0);
            out
        };
        let pend = eval("paper-pendulum", &[std::f64::consts::FRAC_PI_3, -2.0]);
        assert!((pend[0] - 0.5).abs() < 1e-6 && (pend[1] - -1.0).abs() < 1e-6, "{pend:?}");
        let car = eval("paper-mountaincar", &[-0.5, 0.01]);
        assert!((car[0] - -0.5).abs() < 1e-6 && (car[1] - 0.05).abs() < 1e-6, "{car:?}");
        let fu = eval("fu-mountaincar", &[0.0, 0.02]);
        assert!((fu[0]).abs() < 1e-6 && (fu[1] - 0.02).abs() < 1e-6 && (fu[2] - 0.55).abs() < 1e-6, "{fu:?}");
    }

    #[test]
    fn reacher_preset_splits_at_the_radius() {
        let p = &PRESETS.iter().find(|p| p.name == "paper-reacher").unwrap();
        let set = SignalSet::compile(p.env_id, &SignalsConfig::Preset(p.name.into()).definitions().unwrap()).unwrap();
        let mut features = [0.0f64; 11];
        let mut out = [0.0f32; 2];
        features[0] = 0.05;
        set.evaluate(&features, &mut out);
        assert_eq!(out, [-0.05, 0.0]);
        features[0] = 0.3;
        set.evaluate(&features, &mut out);
        assert_eq!(out, [0.0, -0.3]);
        assert_eq!(REACHER_RADIUS, 0.2);
    }

    #[test]
    fn unknown_feature_names_signal_and_position() {
        let err = compile("CartPole-v1", &["-abs(pole_angel)"]).unwrap_err().to_string();
        assert!(err.contains("\"s0\"") && err.contains("pole_angel") && err.contains("position 5"), "{err}");
    }

    #[test]
    fn an_unknown_function_is_named_with_the_known_ones() {
        let err = compile("CartPole-v1", &["-fabs (pole_angle) + abs(cart_position)"]).unwrap_err().to_string();
        assert!(
            err.contains("unknown function \"fabs\"") && err.contains("abs, acos") && err.contains("tanh"),
            "{err}"
        );
        assert!(compile("CartPole-v1", &["-abs(pole_angle) * cos(cart_position)"]).is_ok(), "known ones pass");
        assert!(err.contains("between two operands: atan2, max, min"), "{err}");
        let err = compile("CartPole-v1", &["min(pole_angle, cart_position)"]).unwrap_err().to_string();
        assert!(err.contains("min is written between its operands, `x min y`"), "{err}");
        assert!(compile("CartPole-v1", &["pole_angle min cart_position"]).is_ok());
    }

    #[test]
    fn an_exponent_is_said_to_be_unsupported() {
        let err = compile("CartPole-v1", &["1e-3 * pole_angle"]).unwrap_err().to_string();
        assert!(
            err.contains("1e-3 at position 0") && err.contains("exponent notation") && err.contains("write 0.001"),
            "{err}"
        );
        assert!(!err.contains("node"), "refused before exmex's parser: {err}");
        assert!(compile("CartPole-v1", &["0.001 * pole_angle ^ 2 + PI * cart_position"]).is_ok());
    }

    #[test]
    fn parse_error_names_signal() {
        let err = compile("CartPole-v1", &["-abs(pole_angle"]).unwrap_err().to_string();
        assert!(err.contains("\"s0\"") && err.contains("cannot parse"), "{err}");
    }

    #[test]
    fn nonfinite_values_are_counted() {
        let set = compile("CartPole-v1", &["1 / cart_position", "cart_position"]).unwrap();
        let mut out = [0.0f32; 2];
        assert_eq!(set.evaluate(&[0.0, 0.0, 0.0, 0.0], &mut out), 1);
        assert!(out[0].is_infinite());
    }

    #[test]
    fn unknown_preset_lists_known_ones() {
        let err = SignalsConfig::Preset("nope".into()).definitions().unwrap_err().to_string();
        assert!(err.contains("paper-cartpole"), "{err}");
    }

    #[test]
    fn terminal_next_state_has_zero_potential() {
        assert_eq!(potential_difference(2.0, 3.0, 0.5, false), -0.5);
        assert_eq!(potential_difference(2.0, 3.0, 0.5, true), -2.0);
    }

    #[test]
    fn shaping_telescopes_over_an_episode() {
        // Σₜ γᵗ·F(sₜ, sₜ₊₁) = γᵀ·φ(s_T)·(1 − terminal) − φ(s₀).
        let phis = [0.3f32, -1.2, 0.7, 2.0, -0.4];
        let gamma = 0.9f32;
        let mut discounted = 0.0f64;
        for t in 0..phis.len() - 1 {
            let terminal = t == phis.len() - 2;
            discounted += f64::from(gamma.powi(t as i32))
                * f64::from(potential_difference(phis[t], phis[t + 1], gamma, terminal));
        }
        assert!((discounted - -0.3).abs() < 1e-6, "{discounted}");
    }
}
