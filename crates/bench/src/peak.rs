//! The core's floating-point peak, measured rather than assumed: a tight loop of fused multiply-adds on
//! independent accumulators (enough of them to cover the instruction's latency on two FMA ports), in
//! the widest vectors this CPU has (AVX-512, else AVX2 with FMA, else plain f32 multiply-adds), on
//! this thread. What `bench updates` sets its FLOP/s beside: the distance to the hardware, where the
//! libtorch-mm bound only says how far an update is from libtorch's own products.

use std::time::Instant;

/// A measured peak: FLOP per second (a multiply and an add counted as two) and the instructions used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    /// Floating-point operations per second.
    pub flop_per_s: f64,
    /// The instructions timed (`AVX-512 FMA`, `AVX2 FMA`, `scalar`).
    pub kind: &'static str,
}

/// Independent accumulators: a fused multiply-add's latency (4–5 cycles) times two ports, and some.
const CHAINS: usize = 12;
/// Loop iterations per timed round: ~10⁹ FLOP with 8-lane vectors, a few tenths of a second.
const ROUNDS: u64 = 5_000_000;

/// The best of five rounds of the widest fused multiply-add loop this CPU runs.
pub fn fma_peak() -> Peak {
    let (kind, lanes, kernel) = widest();
    timed(kind, lanes, kernel)
}

/// The AVX2 loop's peak where the widest is AVX-512: the ceiling of the portable products' AVX2 kernel,
/// which such a CPU runs with `REWARDMUX_AVX512=0` (none where the widest is AVX2 already, or absent).
pub fn avx2_peak() -> Option<Peak> {
    #[cfg(target_arch = "x86_64")]
    {
        let avx2 = std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma");
        if avx2 && widest().0 != "AVX2 FMA" {
            return Some(timed("AVX2 FMA", 8, x86::avx2));
        }
    }
    None
}

fn timed(kind: &'static str, lanes: usize, kernel: fn(u64) -> f32) -> Peak {
    let flop = (ROUNDS * (CHAINS * lanes * 2) as u64) as f64;
    let best = (0..5)
        .map(|_| {
            let start = Instant::now();
            std::hint::black_box(kernel(std::hint::black_box(ROUNDS)));
            start.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min);
    Peak { flop_per_s: flop / best, kind }
}

/// The kernel for this CPU: its name, its lanes and the loop.
fn widest() -> (&'static str, usize, fn(u64) -> f32) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return ("AVX-512 FMA", 16, x86::avx512);
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            return ("AVX2 FMA", 8, x86::avx2);
        }
    }
    ("scalar", 1, scalar)
}

/// Plain multiply-adds, for a CPU without the vector instructions above.
fn scalar(rounds: u64) -> f32 {
    let mut acc = [1.0f32; CHAINS];
    for _ in 0..rounds {
        for a in &mut acc {
            *a = *a * 0.999_999 + 1e-7;
        }
    }
    acc.iter().sum()
}

// The loops are `std::arch` intrinsics behind a runtime check of the CPU's features: the only way to
// time the instruction itself in a binary built for any x86-64.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod x86 {
    use std::arch::x86_64::*;

    use super::CHAINS;

    pub(super) fn avx2(rounds: u64) -> f32 {
        // SAFETY: called only where the CPU reports AVX2 and FMA (`widest`).
        unsafe { avx2_loop(rounds) }
    }

    pub(super) fn avx512(rounds: u64) -> f32 {
        // SAFETY: called only where the CPU reports AVX-512F (`widest`).
        unsafe { avx512_loop(rounds) }
    }

    #[target_feature(enable = "avx2,fma")]
    fn avx2_loop(rounds: u64) -> f32 {
        let (mul, add) = (_mm256_set1_ps(0.999_999), _mm256_set1_ps(1e-7));
        let mut acc = [_mm256_set1_ps(1.0); CHAINS];
        for _ in 0..rounds {
            for a in &mut acc {
                *a = _mm256_fmadd_ps(*a, mul, add);
            }
        }
        let mut out = [0.0f32; 8];
        let sum = acc.iter().fold(_mm256_setzero_ps(), |s, a| _mm256_add_ps(s, *a));
        // SAFETY: `out` holds the 8 floats an unaligned store writes.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), sum) };
        out.iter().sum()
    }

    #[target_feature(enable = "avx512f")]
    fn avx512_loop(rounds: u64) -> f32 {
        let (mul, add) = (_mm512_set1_ps(0.999_999), _mm512_set1_ps(1e-7));
        let mut acc = [_mm512_set1_ps(1.0); CHAINS];
        for _ in 0..rounds {
            for a in &mut acc {
                *a = _mm512_fmadd_ps(*a, mul, add);
            }
        }
        let sum = acc.iter().fold(_mm512_setzero_ps(), |s, a| _mm512_add_ps(s, *a));
        _mm512_reduce_add_ps(sum)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_timed_loop_computes_every_lane_of_every_chain_as_the_plain_recurrence_does() {
        let (kind, lanes, kernel) = widest();
        for rounds in [1, 1000] {
            // Every lane of every chain runs a ← 0.999999·a + 1e-7 from 1: the sum is lanes × the scalar
            // loop's (a fused multiply-add rounds once where the plain one rounds twice).
            let (vector, plain) = (f64::from(kernel(rounds)), f64::from(scalar(rounds)) * lanes as f64);
            assert!((vector - plain).abs() <= 1e-5 * plain, "{kind} after {rounds}: {vector} against {plain}");
        }
        let peak = fma_peak();
        assert!(peak.flop_per_s.is_finite() && peak.flop_per_s > 0.0 && peak.kind == kind, "{peak:?}");
    }
}
