//! What `rewardmux bench` measures, each benchmark writing its table (or, with `json`, one JSON list) to
//! the writer it is given: environment steps per second and transitions per second into a learner over
//! loopback ([`envs`], [`ingest`]), gradient updates per second against the matrix-product bound and
//! the core's measured FMA peak ([`peak`]) and training end to end ([`updates`], [`train`]), and what
//! portable arithmetic costs ([`arithmetic`]).
//! Rows are timed in turn, round after round, so a slow spell of the machine hits every row alike.

mod arithmetic;
mod envs;
pub mod peak;
mod rates;
mod updates;

pub use arithmetic::arithmetic;
pub use envs::{envs, ingest};
pub use updates::{train, updates};

/// A benchmark's failure: the error of whatever it ran (an environment, libtorch, a learner, a child
/// process), as that part reported it.
pub type Error = Box<dyn std::error::Error + Send + Sync>;

/// A benchmark's result.
pub type Result<T> = std::result::Result<T, Error>;
