//! Adam's element-wise pass over one segment of the parameters.
//!
//! Every number is computed by the same IEEE operations in the same order whatever the vector width
//! (Rust neither fuses a multiply and an add nor reorders floating-point arithmetic, and square root
//! and division are correctly rounded), so the pass built for AVX2 gives the bits of the baseline
//! build's; it is taken where the CPU has AVX2 because eight lanes halve a pass that took an eighth of
//! a 2×256 DDPG update.

/// The constants of one segment's step: β₁, β₂, and the bias-corrected step scale and ε.
#[derive(Debug, Clone, Copy)]
pub(super) struct StepConstants {
    pub(super) beta1: f32,
    pub(super) beta2: f32,
    pub(super) scale: f32,
    pub(super) eps: f32,
}

/// One segment: the moments and parameters before (`m`, `v`, `theta`), the gradient and the
/// per-element rates; the new ones go into `m_new`, `v_new`, `theta_new`.
pub(super) struct Segment<'a> {
    pub(super) m: &'a [f32],
    pub(super) v: &'a [f32],
    pub(super) theta: &'a [f32],
    pub(super) theta_new: &'a mut [f32],
    pub(super) grad: &'a [f32],
    pub(super) lr: &'a [f32],
    pub(super) m_new: &'a mut [f32],
    pub(super) v_new: &'a mut [f32],
}

/// Steps `segment`; returns whether every new moment and parameter is finite.
pub(super) fn step(segment: Segment<'_>, constants: StepConstants) -> bool {
    if std::arch::is_x86_feature_detected!("avx2") {
        #[allow(unsafe_code)]
        // SAFETY: the CPU has AVX2, the one feature the function is built with.
        unsafe {
            step_avx2(segment, constants)
        }
    } else {
        step_baseline(segment, constants)
    }
}

#[target_feature(enable = "avx2")]
fn step_avx2(segment: Segment<'_>, constants: StepConstants) -> bool {
    elements(segment, constants)
}

fn step_baseline(segment: Segment<'_>, constants: StepConstants) -> bool {
    elements(segment, constants)
}

/// m ← β₁m + (1−β₁)g, v ← β₂v + (1−β₂)g², θ ← θ + lr·scale·m / (√v + ε), each moment flushed to zero
/// below the smallest normal float: moments of parameters whose gradient stays zero (a dead ReLU unit)
/// decay into subnormals, which cost the CPU a hundred cycles per operation (a change below 1.2e-38 in
/// m and v and below 1e-30 in a step).
#[inline(always)]
fn elements(s: Segment<'_>, c: StepConstants) -> bool {
    let flush = |x: f32| if x.abs() < f32::MIN_POSITIVE { 0.0 } else { x };
    let mut finite = true;
    let old = s.m.iter().zip(s.v).zip(s.theta).zip(s.grad.iter().zip(s.lr));
    let new = s.theta_new.iter_mut().zip(s.m_new.iter_mut().zip(s.v_new.iter_mut()));
    for ((((&m, &v), &theta), (&g, &lr)), (theta_new, (m_new, v_new))) in old.zip(new) {
        let m = flush(c.beta1 * m + (1.0 - c.beta1) * g);
        let v = flush(c.beta2 * v + (1.0 - c.beta2) * g * g);
        let theta = theta + lr * c.scale * m / (v.sqrt() + c.eps);
        (*theta_new, *m_new, *v_new) = (theta, m, v);
        finite &= m.is_finite() & v.is_finite() & theta.is_finite();
    }
    finite
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The AVX2 build and the baseline build of the pass give the same bits, subnormal moments and
    /// overflowing steps included.
    #[test]
    fn the_avx2_pass_gives_the_baseline_passs_bits() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            return;
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let n = 1037;
        let mut draw = |scale: f32| -> Vec<f32> { (0..n).map(|_| rng.random_range(-1.0..1.0f32) * scale).collect() };
        let (m, mut v, theta, mut grad, lr) = (draw(1e-3), draw(1e-6), draw(1.0), draw(10.0), draw(0.01));
        v.iter_mut().for_each(|x| *x = x.abs());
        (grad[5], grad[6], v[6], grad[7]) = (0.0, 0.0, 1e-39, f32::MAX);
        let constants = StepConstants { beta1: 0.9, beta2: 0.999, scale: -3.2, eps: 1e-8 };
        let run = |avx2: bool| {
            let (mut theta_new, mut m_new, mut v_new) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
            let segment = Segment {
                m: &m,
                v: &v,
                theta: &theta,
                theta_new: &mut theta_new,
                grad: &grad,
                lr: &lr,
                m_new: &mut m_new,
                v_new: &mut v_new,
            };
            #[allow(unsafe_code)]
            // SAFETY: AVX2 checked above.
            let finite =
                if avx2 { unsafe { step_avx2(segment, constants) } } else { step_baseline(segment, constants) };
            let bits = |x: Vec<f32>| x.into_iter().map(f32::to_bits).collect::<Vec<_>>();
            (finite, bits(theta_new), bits(m_new), bits(v_new))
        };
        let (avx2, baseline) = (run(true), run(false));
        assert!(!baseline.0, "the overflowing gradient makes a moment infinite");
        assert_eq!(avx2, baseline);
        assert_eq!(baseline.3[6], 0, "a subnormal moment is flushed to zero");
    }
}
