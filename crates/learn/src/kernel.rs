//! The written-out networks' matrix products ([`crate::mlp`]), in portable arithmetic by one
//! fixed-order kernel: `matrixmultiply`'s single-precision FMA/AVX2 kernel (bluss's crate, pure Rust,
//! no threads), the same instructions in the same order on every x86-64 CPU with AVX2 and FMA. So the
//! products repeat bit for bit across CPU kinds by construction, within 5 % of native per update
//! (`rewardmux bench arithmetic`; docs/benchmarks.md), where MKL's own ways there fall short: its
//! compatible branch (the `compatible` arithmetic) costs about 2× on a 256-wide layer, and its AVX2
//! branch gives other bytes on an Intel CPU than on an AMD one (`scripts/bench/emulated_cpus.sh`).
//!
//! The kernel is chosen once per process: in portable arithmetic on a CPU with AVX2 and FMA. In native
//! and compatible arithmetic, and on a CPU without AVX2, the products are libtorch's (MKL's).
//! `matrixmultiply` must stay without its `avx512` feature, which would take another kernel on an
//! AVX-512 CPU (a test reads the build's features).

use std::sync::OnceLock;

use tch::{Kind, Tensor};

use crate::arithmetic::Arithmetic;

/// Whether this process computes the products with the fixed-order kernel.
pub fn fixed_order() -> bool {
    static FIXED: OnceLock<bool> = OnceLock::new();
    *FIXED.get_or_init(|| {
        Arithmetic::in_force() == Arithmetic::Portable
            && std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
    })
}

/// `out = a · b` for 2-D float CPU tensors of any strides (a transposed view is read in place).
pub fn mm_out(out: &Tensor, a: &Tensor, b: &Tensor) {
    if fixed_order() {
        gemm(out, a, b, 0.0);
    } else {
        let _ = a.mm_out(out, b);
    }
}

/// `out = bias + a · b`, the bias (one row) added to every row: a linear layer's forward.
pub fn addmm_out(out: &mut Tensor, bias: &Tensor, a: &Tensor, b: &Tensor) {
    if fixed_order() {
        out.copy_(&bias.view([1, -1]).expand_as(out));
        gemm(out, a, b, 1.0);
    } else {
        let _ = bias.addmm_out(out, a, b);
    }
}

/// `out = a · b + beta · out` by the fixed-order kernel.
#[allow(unsafe_code)]
fn gemm(out: &Tensor, a: &Tensor, b: &Tensor, beta: f32) {
    let (shape_a, shape_b, shape_out) = (a.size(), b.size(), out.size());
    let (m, k, n) = (shape_a[0], shape_a[1], shape_b[1]);
    assert!(shape_b[0] == k && shape_out == [m, n], "a product of {shape_a:?} by {shape_b:?} into {shape_out:?}");
    for t in [a, b, out] {
        assert!(t.kind() == Kind::Float && t.device() == tch::Device::Cpu, "the kernel takes float CPU tensors");
    }
    let (sa, sb, so) = (a.stride(), b.stride(), out.stride());
    let index = |v: i64| v as usize;
    // SAFETY: the three tensors are float CPU tensors of the checked shapes, so every element the
    // strides address lies within their storage; `out` is written only and aliases neither input (a
    // layer never writes its own input or weights).
    unsafe {
        matrixmultiply::sgemm(
            index(m),
            index(k),
            index(n),
            1.0,
            a.data_ptr() as *const f32,
            sa[0] as isize,
            sa[1] as isize,
            b.data_ptr() as *const f32,
            sb[0] as isize,
            sb[1] as isize,
            beta,
            out.data_ptr() as *mut f32,
            so[0] as isize,
            so[1] as isize,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn random(rng: &mut impl Rng, rows: i64, cols: i64) -> Tensor {
        let values: Vec<f32> = (0..rows * cols).map(|_| rng.random_range(-1.0..1.0)).collect();
        Tensor::from_slice(&values).view([rows, cols])
    }

    /// In every layout a layer uses, the kernel's product is libtorch's to rounding.
    #[test]
    fn the_kernel_computes_each_layout_as_libtorch_does() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for (m, k, n) in [(64, 256, 256), (64, 3, 256), (1, 64, 5), (7, 1, 9)] {
            let plain = (random(&mut rng, m, k), random(&mut rng, k, n));
            let right_transposed = (random(&mut rng, m, k), random(&mut rng, n, k).tr());
            let left_transposed = (random(&mut rng, k, m).tr(), random(&mut rng, k, n));
            for (a, b) in [plain, right_transposed, left_transposed] {
                let out = Tensor::full([m, n], f64::NAN, (Kind::Float, tch::Device::Cpu));
                gemm(&out, &a, &b, 0.0);
                assert!(out.allclose(&a.mm(&b), 1e-5, 1e-5, false), "{m}×{k}×{n}: {a:?}");
                let bias = random(&mut rng, 1, n);
                let mut with_bias = out.zeros_like();
                with_bias.copy_(&bias.expand_as(&with_bias));
                gemm(&with_bias, &a, &b, 1.0);
                assert!(with_bias.allclose(&bias.addmm(&a, &b), 1e-5, 1e-5, false), "{m}×{k}×{n} with a bias");
            }
        }
    }

    /// The kernel must be the AVX2 one on every CPU: `matrixmultiply`'s `avx512` feature, which some
    /// dependency could turn on, would give an AVX-512 CPU other bytes.
    #[test]
    fn matrixmultiply_is_built_without_its_avx512_kernel() {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let output = std::process::Command::new(cargo)
            .args(["tree", "--workspace", "--offline", "-e", "features", "-i", "matrixmultiply"])
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .expect("cargo tree runs");
        let tree = String::from_utf8_lossy(&output.stdout);
        assert!(output.status.success() && tree.contains("matrixmultiply feature \"std\""), "{tree}");
        assert!(!tree.contains("feature \"avx512\""), "matrixmultiply's avx512 feature is on:\n{tree}");
    }
}
