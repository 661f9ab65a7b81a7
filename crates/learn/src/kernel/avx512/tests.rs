//! Tests of avx512.rs: its products against matrixmultiply's AVX2 kernel, compared by bits.

use super::*;
use rand::{Rng, SeedableRng};

/// A matrix stored plain (row after row) or transposed (column after column).
struct Stored {
    values: Vec<f32>,
    rows: usize,
    cols: usize,
    transposed: bool,
}

impl Stored {
    fn random(rng: &mut impl Rng, rows: usize, cols: usize, transposed: bool) -> Self {
        Self { values: (0..rows * cols).map(|_| rng.random_range(-1.0..1.0)).collect(), rows, cols, transposed }
    }

    fn operand(&self) -> Mat {
        let (row_stride, col_stride) = if self.transposed { (1, self.rows) } else { (self.cols, 1) };
        let ptr = self.values.as_ptr().cast_mut();
        Mat { ptr, rows: self.rows, cols: self.cols, row_stride: row_stride as isize, col_stride: col_stride as isize }
    }

    fn set(&mut self, i: usize, j: usize, x: f32) {
        let at = if self.transposed { j * self.rows + i } else { i * self.cols + j };
        self.values[at] = x;
    }
}

/// Both kernels on the same operands and the same prior `c` (this one as it is and as the transposed
/// product); the outputs' bits, ours as it is, ours transposed, and matrixmultiply's.
fn both(a: &Stored, b: &Stored, beta: f32, prior: &[f32]) -> [Vec<u32>; 3] {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    let (x, y) = (a.operand(), b.operand());
    let (mut ours, mut transposed, mut its) = (prior.to_vec(), prior.to_vec(), prior.to_vec());
    let c = |values: &mut Vec<f32>| Mat {
        ptr: values.as_mut_ptr(),
        rows: m,
        cols: n,
        row_stride: n as isize,
        col_stride: 1,
    };
    // SAFETY: AVX-512F checked by the callers; operands and outputs of the shapes given.
    unsafe {
        gemm(x, y, beta, c(&mut ours));
        gemm(y.t(), x.t(), beta, c(&mut transposed).t());
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            x.ptr,
            x.row_stride,
            x.col_stride,
            y.ptr,
            y.row_stride,
            y.col_stride,
            beta,
            its.as_mut_ptr(),
            n as isize,
            1,
        );
    }
    let bits = |v: Vec<f32>| v.into_iter().map(f32::to_bits).collect();
    [bits(ours), bits(transposed), bits(its)]
}

fn avx512() -> bool {
    let here = std::arch::is_x86_feature_detected!("avx512f");
    if !here {
        eprintln!("no AVX-512F on this CPU: nothing to compare");
    }
    here
}

#[test]
fn every_output_has_the_avx2_kernels_bits_in_every_layout_and_around_every_edge() {
    if !avx512() {
        return;
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let shapes = [(8, 1, 16), (64, 256, 256), (64, 3, 256), (256, 64, 256), (13, 300, 37), (9, 257, 17), (64, 513, 33)];
    for (m, k, n) in
        shapes.into_iter().chain([(1, 5, 1), (3, 2, 7), (16, 64, 1), (64, 64, 2), (2, 64, 64), (1, 64, 64)])
    {
        for (a_t, b_t) in [(false, false), (false, true), (true, false), (true, true)] {
            let (a, b) = (Stored::random(&mut rng, m, k, a_t), Stored::random(&mut rng, k, n, b_t));
            for beta in [0.0, 1.0, 0.5] {
                let prior: Vec<f32> = if beta == 0.0 {
                    vec![f32::NAN; m * n]
                } else {
                    (0..m * n).map(|_| rng.random_range(-1.0..1.0)).collect()
                };
                let [ours, transposed, its] = both(&a, &b, beta, &prior);
                for (way, computed) in [("as it is", ours), ("as its transpose", transposed)] {
                    let first = computed.iter().zip(&its).position(|(x, y)| x != y);
                    assert!(first.is_none(), "{m}×{k}×{n} {a_t}/{b_t} β {beta} {way}: output {first:?} differs");
                }
            }
        }
    }
}

/// A product that underflows to −0.0 added to −0.0: −0.0 in a complete tile of matrixmultiply's, +0.0 in
/// an edge tile (row 8 of 9, column 16 of 17); both kept.
#[test]
fn an_underflowed_zeros_sign_follows_its_tile_as_in_the_avx2_kernel() {
    if !avx512() {
        return;
    }
    let (m, k, n) = (9, 1, 17);
    let (mut a, mut b) = (
        Stored { values: vec![1.0; m * k], rows: m, cols: k, transposed: false },
        Stored { values: vec![1.0; k * n], rows: k, cols: n, transposed: false },
    );
    for i in [0, 8] {
        a.set(i, 0, -1e-30);
    }
    for j in [0, 16] {
        b.set(0, j, 1e-30);
    }
    let prior = vec![-0.0f32; m * n];
    let [ours, transposed, its] = both(&a, &b, 1.0, &prior);
    assert_eq!(ours, its);
    assert_eq!(transposed, its);
    let sign = |i: usize, j: usize| f32::from_bits(ours[i * n + j]).is_sign_negative();
    assert!(sign(0, 0) && !sign(8, 0) && !sign(0, 16) && !sign(8, 16), "the case shows the rule");
}
