//! The machine's matrix-product rate on given shapes, for the benchmarks' "fraction of the bound": the
//! products as an update computes them ([`crate::kernel::mm_out`]: the fixed-order kernel in portable
//! arithmetic, libtorch's otherwise).

use std::collections::BTreeMap;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::{Kind, Tensor};

/// How an operand of a [`Product`] is stored: as the matrix it is, or as its transpose (a transposed view).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Layout {
    /// Both operands as they are (an input gradient g · W, a bias gradient 1ᵀ · g).
    Plain,
    /// The right operand a transposed view (a forward pass, input · Wᵀ).
    RightTransposed,
    /// The left operand a transposed view (a weight gradient, gᵀ · input).
    LeftTransposed,
}

/// One matrix product of an update: an `m × k` by a `k × n` matrix, its operands stored as [`Layout`]
/// says. The layout is part of it because MKL picks its kernels by layout too, so the bound times each
/// product as the update computes it (`scripts/bench/products.py` times the layouts side by side).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Product {
    /// Rows of the left operand and of the result.
    pub m: i64,
    /// The shared dimension.
    pub k: i64,
    /// Columns of the right operand and of the result.
    pub n: i64,
    /// How the operands are stored.
    pub layout: Layout,
}

impl Product {
    /// Its floating-point operations: a multiply and an add per term.
    pub fn flop(&self) -> f64 {
        2.0 * (self.m * self.k * self.n) as f64
    }
}

/// Seconds per product of each of `products`, in its layout, timed as the update computes it into a
/// preallocated output on this thread: the median of five rounds of 200.
pub fn product_seconds(products: impl IntoIterator<Item = Product>) -> BTreeMap<Product, f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut random = |r: i64, c: i64| {
        let values: Vec<f32> = (0..r * c).map(|_| rng.random_range(-1.0..1.0)).collect();
        Tensor::from_slice(&values).view([r, c])
    };
    let mut seconds = BTreeMap::new();
    for product in products {
        if seconds.contains_key(&product) {
            continue;
        }
        let Product { m, k, n, layout } = product;
        let (a, b) = match layout {
            Layout::Plain => (random(m, k), random(k, n)),
            Layout::RightTransposed => (random(m, k), random(n, k).tr()),
            Layout::LeftTransposed => (random(k, m).tr(), random(k, n)),
        };
        let out = Tensor::zeros([m, n], (Kind::Float, tch::Device::Cpu));
        let round = || {
            let start = Instant::now();
            for _ in 0..200 {
                crate::kernel::mm_out(&out, &a, &b);
            }
            start.elapsed().as_secs_f64() / 200.0
        };
        round();
        let mut rounds: Vec<f64> = (0..5).map(|_| round()).collect();
        rounds.sort_by(f64::total_cmp);
        seconds.insert(product, rounds[2]);
    }
    seconds
}
