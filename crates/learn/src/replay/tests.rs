//! Replay and staging by hand.

use super::*;
use rand::SeedableRng;

fn shape() -> TransitionShape {
    TransitionShape { obs_dim: 2, action_dim: 1, num_signals: 2 }
}

fn insert_numbered(buf: &mut ReplayBuffer, k: usize) {
    let v = k as f32;
    buf.add(&Transitions {
        obs: &[v, v],
        action: &[(k % 3) as f32],
        reward: &[v],
        next_obs: &[v + 0.5, v + 0.5],
        terminated: &[k.is_multiple_of(2)],
        truncated: &[false],
        phi: &[v, -v],
        next_phi: &[v + 1.0, 1.0 - v],
    });
}

#[test]
fn a_column_batch_wraps_like_rows_one_by_one() {
    let (mut by_rows, mut by_columns) = (ReplayBuffer::new(shape(), 5), ReplayBuffer::new(shape(), 5));
    for k in 0..3 {
        insert_numbered(&mut by_rows, k);
        insert_numbered(&mut by_columns, k);
    }
    // Seven rows in one call: past the ring's end twice over.
    let rows: Vec<usize> = (3..10).collect();
    let f = |g: &dyn Fn(usize) -> Vec<f32>| rows.iter().flat_map(|&k| g(k)).collect::<Vec<f32>>();
    let (obs, action, reward) = (f(&|k| vec![k as f32; 2]), f(&|k| vec![(k % 3) as f32]), f(&|k| vec![k as f32]));
    let next_obs = f(&|k| vec![k as f32 + 0.5; 2]);
    let (phi, next_phi) = (f(&|k| vec![k as f32, -(k as f32)]), f(&|k| vec![k as f32 + 1.0, 1.0 - k as f32]));
    let terminated: Vec<bool> = rows.iter().map(|k| k.is_multiple_of(2)).collect();
    by_columns.add(&Transitions {
        obs: &obs,
        action: &action,
        reward: &reward,
        next_obs: &next_obs,
        terminated: &terminated,
        truncated: &vec![false; rows.len()],
        phi: &phi,
        next_phi: &next_phi,
    });
    for k in rows {
        insert_numbered(&mut by_rows, k);
    }
    assert_eq!(by_columns, by_rows);
    assert_eq!(by_columns.counters(), (0, 5, 10));
}

#[test]
fn ring_wraps_and_keeps_the_newest() {
    let mut buf = ReplayBuffer::new(shape(), 4);
    for k in 0..6 {
        insert_numbered(&mut buf, k);
    }
    assert_eq!(buf.len(), 4);
    assert_eq!(buf.inserted(), 6);
    let mut rewards: Vec<f32> = (0..4).map(|i| buf.get(i).reward).collect();
    rewards.sort_by(f32::total_cmp);
    assert_eq!(rewards, vec![2.0, 3.0, 4.0, 5.0]);
    assert_eq!(buf.get(0).obs, &[4.0, 4.0]);
    assert!(buf.get(0).terminated && !buf.get(1).terminated);
}

#[test]
fn storage_is_the_raw_bytes() {
    let buf = ReplayBuffer::new(TransitionShape { obs_dim: 4, action_dim: 1, num_signals: 2 }, 1000);
    assert_eq!(buf.storage_bytes(), 1000 * buf.shape().raw_bytes());
}

#[test]
fn sampling_is_uniform() {
    let mut buf = ReplayBuffer::new(shape(), 10);
    for k in 0..10 {
        insert_numbered(&mut buf, k);
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut counts = [0usize; 10];
    let mut idx = Vec::new();
    for _ in 0..2000 {
        buf.sample_indices(&mut rng, 50, &mut idx);
        for &i in &idx {
            counts[i] += 1;
        }
    }
    // 100 000 draws, 10 000 expected per slot; chi-square with 9 dof below 27.9 (p = 0.001).
    let chi2: f64 = counts.iter().map(|&c| (c as f64 - 10_000.0).powi(2) / 10_000.0).sum();
    assert!(chi2 < 27.9, "chi2 = {chi2}, counts = {counts:?}");
}

#[test]
fn staging_computes_discounts_and_potential_differences() {
    let mut buf = ReplayBuffer::new(shape(), 8);
    insert_numbered(&mut buf, 1); // not terminal: φ = [1, -1], φ′ = [2, 0]
    insert_numbered(&mut buf, 2); // terminal: φ = [2, -2]
    let mut staged = StagedBatch::default();
    let spec = StageSpec { gamma: 0.5, encoding: ActionEncoding::OneHot(3), zero_terminal_potential: true };
    buf.stage(&[0, 1], &spec, &mut staged);
    let [o_obs, o_next, o_oa, o_rew, o_disc, ..] = staged.offsets();
    let f = &staged.floats;
    assert_eq!(&f[o_obs..o_next], &[1.0, 1.0, 2.0, 2.0]);
    assert_eq!(&f[o_oa..o_oa + 5], &[1.0, 1.0, 0.0, 1.0, 0.0], "obs then one-hot of action 1");
    assert_eq!(&f[o_rew..o_rew + 2], &[1.0, 2.0]);
    assert_eq!(&f[o_disc..o_disc + 2], &[0.5, 0.0]);
    // ΔΦ = γφ′ − φ: [0.5·2 − 1, 0.5·0 + 1] = [0, 1]; terminal: φ′ = 0 → [−2, 2].
    assert_eq!(staged.field(field::DPHI), &[0.0, 1.0, -2.0, 2.0]);
    assert_eq!(staged.field(field::PHI), &[1.0, -1.0, 2.0, -2.0]);
    assert_eq!(staged.field(field::NEXT_PHI), &[2.0, 0.0, 0.0, 0.0], "φ′ is zero at the terminal");
    assert_eq!(staged.action_index, vec![1, 2]);
}

#[test]
fn staging_keeps_an_observed_terminal_potential() {
    let mut buf = ReplayBuffer::new(shape(), 8);
    insert_numbered(&mut buf, 1); // not terminal: φ = [1, -1], φ′ = [2, 0]
    insert_numbered(&mut buf, 2); // terminal: φ = [2, -2], φ′ = [3, -1]
    let mut staged = StagedBatch::default();
    let spec = StageSpec { gamma: 0.5, encoding: ActionEncoding::OneHot(3), zero_terminal_potential: false };
    buf.stage(&[0, 1], &spec, &mut staged);
    // Terminal row with φ′ observed: [0.5·3 − 2, 0.5·(−1) + 2] = [−0.5, 1.5].
    assert_eq!(staged.field(field::DPHI), &[0.0, 1.0, -0.5, 1.5]);
    assert_eq!(staged.field(field::NEXT_PHI), &[2.0, 0.0, 3.0, -1.0]);
    assert_eq!(staged.field(field::DISCOUNT)[1], 0.0, "the TD target still does not bootstrap");
}
