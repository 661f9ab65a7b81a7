//! The machine's matrix-product rate on given shapes, for the benchmarks' "fraction of the bound".

use std::collections::BTreeMap;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::{Kind, Tensor};

/// Seconds per product of each shape (m, k, n) — an `m × k` by a `k × n` matrix — timed with libtorch's
/// `mm` into a preallocated output on this thread: the median of five rounds of 200.
pub fn product_seconds(shapes: impl IntoIterator<Item = [i64; 3]>) -> BTreeMap<[i64; 3], f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut random = |r: i64, c: i64| {
        let values: Vec<f32> = (0..r * c).map(|_| rng.random_range(-1.0..1.0)).collect();
        Tensor::from_slice(&values).view([r, c])
    };
    let mut seconds = BTreeMap::new();
    for [m, k, n] in shapes {
        if seconds.contains_key(&[m, k, n]) {
            continue;
        }
        let (a, b, out) = (random(m, k), random(k, n), Tensor::zeros([m, n], (Kind::Float, tch::Device::Cpu)));
        let round = || {
            let start = Instant::now();
            for _ in 0..200 {
                let _ = a.mm_out(&out, &b);
            }
            start.elapsed().as_secs_f64() / 200.0
        };
        round();
        let mut rounds: Vec<f64> = (0..5).map(|_| round()).collect();
        rounds.sort_by(f64::total_cmp);
        seconds.insert([m, k, n], rounds[2]);
    }
    seconds
}
