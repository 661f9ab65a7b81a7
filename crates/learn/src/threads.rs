//! libtorch thread settings.
//!
//! On a 2-core machine, libtorch's default (one intra-op thread per core) made a small MLP update fall from
//! ~650/s to 6–13/s as soon as another process used a core, so every rewardmux process pins libtorch to
//! one intra-op and one inter-op thread unless configured otherwise.

use std::sync::OnceLock;

/// libtorch's thread counts, as set once per process by [`init_torch_threads`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TorchThreads {
    /// Threads inside one operation (matrix multiply, …).
    pub intra_op: i32,
    /// Threads running independent operations in parallel.
    pub inter_op: i32,
}

impl Default for TorchThreads {
    fn default() -> Self {
        Self { intra_op: 1, inter_op: 1 }
    }
}

static APPLIED: OnceLock<TorchThreads> = OnceLock::new();

/// Sets libtorch's thread counts for this process and returns the ones in force.
///
/// libtorch accepts the inter-op count only once, before any parallel work, so the first call wins and
/// later calls return what the first one set.
pub fn init_torch_threads(wanted: TorchThreads) -> TorchThreads {
    *APPLIED.get_or_init(|| {
        tch::set_num_threads(wanted.intra_op.max(1));
        tch::set_num_interop_threads(wanted.inter_op.max(1));
        wanted
    })
}
