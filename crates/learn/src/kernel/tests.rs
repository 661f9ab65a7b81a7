//! Tests of kernel.rs: its products and column sums against libtorch and matrixmultiply.

use super::*;
use rand::{Rng, SeedableRng};
use tch::Kind;

fn random(rng: &mut impl Rng, rows: i64, cols: i64) -> Tensor {
    let values: Vec<f32> = (0..rows * cols).map(|_| rng.random_range(-1.0..1.0)).collect();
    Tensor::from_slice(&values).view([rows, cols])
}

fn mm_out_fixed(out: &Tensor, a: &Tensor, b: &Tensor) {
    gemm(Mat::of(out), Mat::of(a), Mat::of(b), 0.0);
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
            mm_out_fixed(&out, &a, &b);
            assert!(out.allclose(&a.mm(&b), 1e-5, 1e-5, false), "{m}×{k}×{n}: {a:?}");
            let bias = random(&mut rng, 1, n);
            let mut with_bias = out.zeros_like();
            with_bias.copy_(&bias.expand_as(&with_bias));
            gemm(Mat::of(&with_bias), Mat::of(&a), Mat::of(&b), 1.0);
            assert!(with_bias.allclose(&bias.addmm(&a, &b), 1e-5, 1e-5, false), "{m}×{k}×{n} with a bias");
        }
    }
}

/// The column sums without a product have the bits of matrixmultiply's product with a row of
/// ones, on depths around its block of 256 (one block, several, a partial last one) and on sums that
/// cancel to zero or are all negative zeros.
#[test]
#[allow(unsafe_code)]
fn column_sums_have_the_bits_of_a_product_with_ones() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    for (rows, cols) in [(1, 1), (64, 2), (64, 64), (255, 7), (256, 16), (257, 33), (600, 5)] {
        let mut g: Vec<f32> = (0..rows * cols).map(|_| rng.random_range(-1.0f32..1.0) * 1e3).collect();
        // A column of x and −x in turn cancels to zero; one of −0.0 only sums to +0.0.
        for r in 0..rows {
            g[r * cols] = if r % 2 == 0 { 0.75 } else { -0.75 };
        }
        if cols > 1 {
            (0..rows).for_each(|r| g[r * cols + 1] = -0.0);
        }
        let ones = vec![1.0f32; rows];
        let mut its = vec![f32::NAN; cols];
        // SAFETY: operands and output of the shapes given.
        unsafe {
            matrixmultiply::sgemm(
                1,
                rows,
                cols,
                1.0,
                ones.as_ptr(),
                rows as isize,
                1,
                g.as_ptr(),
                cols as isize,
                1,
                0.0,
                its.as_mut_ptr(),
                cols as isize,
                1,
            );
        }
        let mut ours = vec![f32::NAN; cols];
        column_sums(&mut ours, &g);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&ours), bits(&its), "{rows}×{cols}");
        // Through the tensors, as a layer's backward calls it.
        let (out, t) = (Tensor::zeros([cols as i64], (Kind::Float, tch::Device::Cpu)), Tensor::from_slice(&g));
        column_sums_out(&out, &Tensor::from_slice(&ones).view([1, -1]), &t.view([rows as i64, cols as i64]));
        assert_eq!(bits(&Vec::<f32>::try_from(&out).unwrap()), bits(&its), "{rows}×{cols} through tensors");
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

/// An operand of another element kind or another number of dimensions is refused, saying which.
#[test]
fn an_operand_that_is_not_a_float_matrix_is_refused() {
    let refusal = |make: fn() -> Mat| {
        let panic = std::panic::catch_unwind(make).expect_err("refused");
        panic.downcast_ref::<String>().cloned().unwrap_or_default()
    };
    assert!(refusal(|| Mat::of(&Tensor::zeros([2, 2], (Kind::Double, tch::Device::Cpu)))).contains("float CPU"));
    assert!(refusal(|| Mat::of(&Tensor::zeros([2, 2, 2], (Kind::Float, tch::Device::Cpu)))).contains("a matrix"));
    assert!(refusal(|| Mat::row(&Tensor::zeros([2, 2], (Kind::Float, tch::Device::Cpu)))).contains("a vector"));
    assert!(refusal(|| Mat::of_any(&Tensor::zeros([], (Kind::Float, tch::Device::Cpu)))).contains("or a vector"));
    let row = Mat::of_any(&Tensor::zeros([3], (Kind::Float, tch::Device::Cpu)));
    assert_eq!((row.rows, row.cols), (1, 3));
}
