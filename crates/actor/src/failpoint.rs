//! A test hook: `REWARDMUX_FAILPOINT=NAME` (or `NAME:N`, the N-th time) makes [`failpoint`] say yes at
//! the named step, so tests interrupt real work (a checkpoint write, an update) instead of building
//! its leftovers by hand. The variable is read once per process: the learner asks at every update, and
//! an environment lookup (a lock and a copy) there would be paid for nothing outside tests.

use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};

/// Whether the failpoint `name` fires now (the caller aborts or panics). Only the named one counts hits.
pub fn failpoint(name: &str) -> bool {
    static SPEC: OnceLock<Option<(String, u64)>> = OnceLock::new();
    static HITS: AtomicU64 = AtomicU64::new(0);
    let spec = SPEC.get_or_init(|| {
        let spec = std::env::var("REWARDMUX_FAILPOINT").ok()?;
        let (point, nth) = spec.split_once(':').map_or((spec.as_str(), 1), |(p, n)| (p, n.parse().unwrap_or(1)));
        Some((point.to_owned(), nth))
    });
    matches!(spec, Some((point, nth)) if point == name && HITS.fetch_add(1, Ordering::Relaxed) + 1 == *nth)
}
