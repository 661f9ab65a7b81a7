//! libtorch thread settings.
//!
//! On a 2-core machine, libtorch's default (one intra-op thread per core) made a small MLP update fall from
//! ~650/s to 6–13/s as soon as another process used a core, so every rewardmux process pins libtorch to
//! one intra-op and one inter-op thread unless configured otherwise.
//!
//! The intra-op count is a property of the calling *thread*, not of the process: `at::set_num_threads`
//! sets OpenMP's count with `omp_set_num_threads` and MKL's with `mkl_set_num_threads_local`, both of which
//! apply to the thread that calls them. A thread spawned later starts with OpenMP's default (every core),
//! and MKL's matrix products on it ran on an OpenMP team of two. That is how the learner thread came to
//! train at 50–170 updates/s instead of ~1,500 on a loaded 2-core AMD EPYC (issue 28: perf put 83 % of
//! its time in libgomp's barrier spin). So every thread that runs libtorch is spawned by
//! [`spawn_torch_thread`] or calls [`pin_current_thread`] first.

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

/// Sets libtorch's thread counts for this process (and the calling thread) and returns the ones in force.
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

/// Gives the calling thread the process's intra-op count (the default's, if the process set none yet).
pub fn pin_current_thread() {
    let threads = init_torch_threads(TorchThreads::default());
    tch::set_num_threads(threads.intra_op.max(1));
}

/// Spawns a named thread that runs libtorch with the process's intra-op count.
pub fn spawn_torch_thread<T, F>(name: &str, work: F) -> std::io::Result<std::thread::JoinHandle<T>>
where
    F: FnOnce() -> T + Send + 'static,
    T: Send + 'static,
{
    std::thread::Builder::new().name(name.to_owned()).spawn(move || {
        pin_current_thread();
        work()
    })
}
