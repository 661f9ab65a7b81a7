//! The policy network's affine layers, evaluated for one observation.
//!
//! Every output is b + Σₖ wₖ·xₖ with the sum taken in k's order from −0.0, one rounding per product and
//! per addition: the operations, in the order, of summing a row of the `out × in` weights as an
//! iterator (`f32`'s `Sum`), which is how acting was computed before; runs trained then act bit for bit
//! as they did. A row's sum is a chain of dependent additions, and one chain at a time waited on each
//! addition's latency (a third of a HalfCheetah worker's time in `perf`); eight rows' chains advance
//! side by side instead. Transposing the weights for SIMD lanes acted faster still, but transposing
//! each new policy costs more than it saves where the policy is new at every update, as in one process.

/// Rows whose sums advance together.
const ROWS: usize = 8;

/// `output = bias + weights · input` (ReLU'd when `relu`), `weights` one layer's `out × in` matrix.
pub(super) fn affine(weights: &[f32], bias: &[f32], input: &[f32], relu: bool, output: &mut Vec<f32>) {
    let (n_in, n_out) = (input.len(), bias.len());
    debug_assert_eq!(weights.len(), n_in * n_out);
    output.clear();
    output.resize(n_out, 0.0);
    let finish = |b: f32, sum: f32| {
        let z = b + sum;
        if relu { z.max(0.0) } else { z }
    };
    let blocks = weights.chunks_exact(n_in * ROWS);
    let left = blocks.remainder();
    for ((block, b), o) in blocks.zip(bias.chunks_exact(ROWS)).zip(output.chunks_exact_mut(ROWS)) {
        let rows: [&[f32]; ROWS] = std::array::from_fn(|r| &block[r * n_in..(r + 1) * n_in]);
        let mut sums = [-0.0f32; ROWS];
        for (k, &x) in input.iter().enumerate() {
            for (sum, row) in sums.iter_mut().zip(rows) {
                *sum += row[k] * x;
            }
        }
        for ((o, &b), sum) in o.iter_mut().zip(b).zip(sums) {
            *o = finish(b, sum);
        }
    }
    let done = n_out - n_out % ROWS;
    for ((row, &b), o) in left.chunks_exact(n_in).zip(&bias[done..]).zip(&mut output[done..]) {
        *o = finish(b, row.iter().zip(input).map(|(w, x)| w * x).sum::<f32>());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Every width around the block size, against each row summed as an iterator, compared by bits.
    #[test]
    fn each_output_is_its_rows_iterator_sum_bit_for_bit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for (n_in, n_out) in [(1, 8), (3, 7), (17, 16), (5, 17), (256, 256), (64, 33), (4, 2)] {
            let mut weights: Vec<f32> = (0..n_in * n_out).map(|_| rng.random_range(-1.0..1.0)).collect();
            let mut bias: Vec<f32> = (0..n_out).map(|_| rng.random_range(-1.0..1.0)).collect();
            let mut input: Vec<f32> = (0..n_in).map(|_| rng.random_range(-3.0..3.0)).collect();
            // Output 0 of a one-input layer is −0.0 + 1·(−0.0), whose sign shows the sum's start value.
            (weights[0], bias[0], input[0]) = (1.0, -0.0, -0.0);
            for relu in [false, true] {
                let mut output = Vec::new();
                affine(&weights, &bias, &input, relu, &mut output);
                assert_eq!(output.len(), n_out);
                for (j, row) in weights.chunks_exact(n_in).enumerate() {
                    let z = bias[j] + row.iter().zip(&input).map(|(w, x)| w * x).sum::<f32>();
                    let z = if relu { z.max(0.0) } else { z };
                    assert_eq!(output[j].to_bits(), z.to_bits(), "{n_in}→{n_out} output {j} relu {relu}");
                }
            }
        }
    }
}
