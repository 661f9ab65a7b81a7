//! A test hook: `REWARDMUX_FAILPOINT=NAME` (or `NAME:N`, the N-th time) makes [`failpoint`] say yes at
//! the named step, so tests interrupt real work (a checkpoint write, an update) instead of building
//! its leftovers by hand. Without the variable it is one environment lookup.

use std::sync::atomic::{AtomicU64, Ordering};

/// Whether the failpoint `name` fires now (the caller aborts or panics). Each name counts its own hits.
pub fn failpoint(name: &str) -> bool {
    static HITS: AtomicU64 = AtomicU64::new(0);
    let Ok(spec) = std::env::var("REWARDMUX_FAILPOINT") else { return false };
    let (point, nth) = spec.split_once(':').map_or((spec.as_str(), 1), |(p, n)| (p, n.parse().unwrap_or(1)));
    point == name && HITS.fetch_add(1, Ordering::Relaxed) + 1 == nth
}
