//! One arithmetic on every x86-64 CPU with AVX2, or the CPU's fastest.
//!
//! libtorch picks its kernels by the CPU it runs on: MKL's matrix products by instruction set and vendor
//! (`mkl_blas_def_sgemm_kernel_0_zen` on an AMD EPYC), ATen's element-wise and reduction kernels by the
//! widest vector unit (AVX2 or AVX-512), oneDNN's by its own ISA check. Each is correct, but they round
//! differently, so one seed trained on an AVX2 and on an AVX-512 machine parted within 50 episodes
//! (issue 29). Each library has a switch that fixes its code path: MKL's conditional numerical
//! reproducibility (`MKL_CBWR=COMPATIBLE`, the one branch MKL documents as reproducible across vendors),
//! ATen's `ATEN_CPU_CAPABILITY` and oneDNN's `ONEDNN_MAX_CPU_ISA`. Each library reads its switch once, at
//! its first use, so they are set at the start of `main`, before libtorch runs anything; child processes
//! (a run's learner, an experiment's runs) inherit them.
//!
//! MKL's compatible branch costs about 2× native on a 256-wide layer's products, and its AVX2 branch is
//! no cheaper way to the same bytes (it gives an Intel CPU other bytes than an AMD one,
//! `scripts/bench/emulated_cpus.sh`). So in portable arithmetic the written-out networks' products are
//! not MKL's at all but one fixed-order kernel's ([`crate::kernel`]), the same instructions on every CPU
//! with AVX2 and FMA; the switches still hold what libtorch computes besides (element-wise kernels,
//! autograd's products for ASR) to one path.
//!
//! Portable is the default: results that another machine can check are worth more than what they cost
//! (`rewardmux bench arithmetic` measures it). `REWARDMUX_ARITHMETIC=native` opts out;
//! `=compatible` takes MKL's compatible branch for every product, the portable arithmetic up to
//! 96591a5 (so runs recorded `portable` by an earlier commit retrain in it). A switch the user set
//! already is left as it is.

use serde::{Deserialize, Serialize};

/// The variable that chooses the mode (`portable`, the default, `compatible` or `native`).
pub const MODE_VARIABLE: &str = "REWARDMUX_ARITHMETIC";

/// Which kernels libtorch may pick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Arithmetic {
    /// The same code path on every x86-64 CPU with AVX2 and FMA (the products by the fixed-order kernel):
    /// runs repeat bit for bit across machines.
    Portable,
    /// Portable's switches with MKL's compatible branch for the products too (portable up to 96591a5):
    /// runs repeat bit for bit across machines, slower.
    Compatible,
    /// The CPU's own fastest kernels: runs repeat bit for bit on the same CPU kind only.
    Native,
}

impl Arithmetic {
    /// The switches this mode sets, as (variable, value): none for native.
    pub fn switches(self) -> Vec<(&'static str, &'static str)> {
        match self {
            Arithmetic::Native => Vec::new(),
            Arithmetic::Portable | Arithmetic::Compatible => {
                // ATen accepts a capability the CPU lacks; one without AVX2 gets the scalar kernels,
                // which are portable too but not the AVX2 machines' arithmetic.
                let vector = if std::arch::is_x86_feature_detected!("avx2") { "avx2" } else { "default" };
                vec![("MKL_CBWR", "COMPATIBLE"), ("ATEN_CPU_CAPABILITY", vector), ("ONEDNN_MAX_CPU_ISA", "AVX2")]
            }
        }
    }

    /// Its value of `REWARDMUX_ARITHMETIC`.
    pub fn name(self) -> &'static str {
        match self {
            Arithmetic::Portable => "portable",
            Arithmetic::Compatible => "compatible",
            Arithmetic::Native => "native",
        }
    }

    /// The mode `REWARDMUX_ARITHMETIC` asks for; an unknown value is an error that names the choices.
    pub fn from_environment() -> Result<Self, String> {
        match std::env::var(MODE_VARIABLE).as_deref() {
            Err(_) | Ok("") | Ok("portable") => Ok(Arithmetic::Portable),
            Ok("native") => Ok(Arithmetic::Native),
            Ok("compatible") => Ok(Arithmetic::Compatible),
            Ok(other) => Err(format!(
                "{MODE_VARIABLE}={other:?}: wanted \"portable\" (the default), \"compatible\" or \"native\""
            )),
        }
    }

    /// The mode in force in this process, what its runs are recorded with and what decides the products'
    /// kernel ([`crate::kernel`]): the one `REWARDMUX_ARITHMETIC` asks for when every switch holds its
    /// portable value, except that portable on a CPU without AVX2 and FMA is compatible (MKL's products
    /// under the same switches); native otherwise (a switch the user set to another value, or a library
    /// user who set none).
    pub fn in_force() -> Self {
        let portable = Arithmetic::Portable.switches();
        let switched = portable.iter().all(|(name, value)| std::env::var(name).is_ok_and(|v| v == *value));
        match Arithmetic::from_environment() {
            Ok(Arithmetic::Portable) if switched && has_fixed_order_kernel() => Arithmetic::Portable,
            Ok(Arithmetic::Portable | Arithmetic::Compatible) if switched => Arithmetic::Compatible,
            _ => Arithmetic::Native,
        }
    }
}

/// Whether this CPU runs the fixed-order product kernel (AVX2 and FMA).
pub fn has_fixed_order_kernel() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
}

/// Sets the switches of the mode `REWARDMUX_ARITHMETIC` asks for (leaving any the user set) and returns
/// the mode in force. Call it first in `main`, while no other thread runs and before libtorch's first use.
#[allow(unsafe_code)]
pub fn fix_before_libtorch() -> Result<Arithmetic, String> {
    for (name, value) in Arithmetic::from_environment()?.switches() {
        if std::env::var_os(name).is_none() {
            // SAFETY: called at the start of `main`, before any thread is spawned, so nothing reads the
            // environment concurrently (what makes `set_var` unsafe).
            unsafe { std::env::set_var(name, value) };
        }
    }
    Ok(Arithmetic::in_force())
}

/// The CPU as reports name it: `/proc/cpuinfo`'s model name and its widest vector unit.
pub fn cpu_kind() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| {
            text.lines()
                .find_map(|line| line.strip_prefix("model name").and_then(|rest| rest.split_once(':')))
                .map(|(_, name)| name.trim().to_owned())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let vector = if std::arch::is_x86_feature_detected!("avx512f") {
        "AVX-512"
    } else if std::arch::is_x86_feature_detected!("avx2") {
        "AVX2"
    } else {
        "no AVX2"
    };
    format!("{model} ({vector})")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn portable_sets_mkl_aten_and_onednn_and_native_nothing() {
        let names: Vec<&str> = Arithmetic::Portable.switches().iter().map(|(n, _)| *n).collect();
        assert_eq!(names, ["MKL_CBWR", "ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA"]);
        assert!(Arithmetic::Native.switches().is_empty());
        assert!(cpu_kind().ends_with(')'), "{}", cpu_kind());
    }
}
