//! The replay buffer: a preallocated ring of transitions with their shaping potentials.

use rand::Rng;
use rewardmux_actor::Transitions;
use rewardmux_envs::potential_difference;

/// One stored transition, borrowed from the buffer's columns.
#[derive(Debug, Clone, Copy)]
pub struct Transition<'a> {
    /// State acted in.
    pub obs: &'a [f32],
    /// Action taken (a discrete action is one value holding its index).
    pub action: &'a [f32],
    /// Environment reward.
    pub reward: f32,
    /// State reached.
    pub next_obs: &'a [f32],
    /// Whether the state reached is terminal (only this masks the bootstrap; truncation does not).
    pub terminated: bool,
    /// φᵢ(s) per signal.
    pub phi: &'a [f32],
    /// φᵢ(s′) per signal.
    pub next_phi: &'a [f32],
}

/// Widths of one transition's fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TransitionShape {
    /// Observation width.
    pub obs_dim: usize,
    /// Action width (1 for a discrete action).
    pub action_dim: usize,
    /// Number of shaping signals n.
    pub num_signals: usize,
}

impl TransitionShape {
    /// Raw bytes of one transition: the floats of every field plus one byte for the terminal flag.
    pub fn raw_bytes(&self) -> usize {
        4 * (2 * self.obs_dim + self.action_dim + 1 + 2 * self.num_signals) + 1
    }
}

/// A ring of `capacity` transitions, stored column by column in vectors allocated once.
/// Insertion is O(1); when full, the oldest transition is overwritten.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayBuffer {
    shape: TransitionShape,
    capacity: usize,
    obs: Vec<f32>,
    action: Vec<f32>,
    reward: Vec<f32>,
    next_obs: Vec<f32>,
    terminated: Vec<u8>,
    phi: Vec<f32>,
    next_phi: Vec<f32>,
    len: usize,
    cursor: usize,
    inserted: u64,
}

impl ReplayBuffer {
    /// An empty buffer for `capacity` transitions of `shape` (all memory allocated now).
    pub fn new(shape: TransitionShape, capacity: usize) -> Self {
        assert!(capacity > 0, "replay capacity must be positive");
        let TransitionShape { obs_dim, action_dim, num_signals } = shape;
        Self {
            shape,
            capacity,
            obs: vec![0.0; capacity * obs_dim],
            action: vec![0.0; capacity * action_dim],
            reward: vec![0.0; capacity],
            next_obs: vec![0.0; capacity * obs_dim],
            terminated: vec![0; capacity],
            phi: vec![0.0; capacity * num_signals],
            next_phi: vec![0.0; capacity * num_signals],
            len: 0,
            cursor: 0,
            inserted: 0,
        }
    }

    /// Field widths.
    pub fn shape(&self) -> TransitionShape {
        self.shape
    }

    /// Transitions held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no transition is held.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Most transitions held.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Transitions inserted since creation (including overwritten ones).
    pub fn inserted(&self) -> u64 {
        self.inserted
    }

    /// Bytes of transition storage (what [`TransitionShape::raw_bytes`] × capacity comes to).
    pub fn storage_bytes(&self) -> usize {
        4 * (self.obs.len()
            + self.action.len()
            + self.reward.len()
            + self.next_obs.len()
            + self.phi.len()
            + self.next_phi.len())
            + self.terminated.len()
    }

    /// Inserts transitions column by column, overwriting the oldest when full (Acme's adder into the
    /// replay table). Column widths must match the shape.
    pub fn add(&mut self, t: &Transitions<'_>) {
        let TransitionShape { obs_dim: d, action_dim: a, num_signals: n } = self.shape;
        let rows = t.len();
        debug_assert!(t.obs.len() == rows * d && t.next_obs.len() == rows * d && t.action.len() == rows * a);
        debug_assert!(t.phi.len() == rows * n && t.next_phi.len() == rows * n && t.terminated.len() == rows);
        let mut done = 0;
        while done < rows {
            // The rows up to the ring's end, then the rest from its start.
            let (at, count) = (self.cursor, (rows - done).min(self.capacity - self.cursor));
            let copy = |dst: &mut [f32], src: &[f32], width: usize| {
                dst[at * width..(at + count) * width].copy_from_slice(&src[done * width..(done + count) * width]);
            };
            copy(&mut self.obs, t.obs, d);
            copy(&mut self.action, t.action, a);
            copy(&mut self.reward, t.reward, 1);
            copy(&mut self.next_obs, t.next_obs, d);
            copy(&mut self.phi, t.phi, n);
            copy(&mut self.next_phi, t.next_phi, n);
            for (flag, &terminated) in self.terminated[at..at + count].iter_mut().zip(&t.terminated[done..done + count])
            {
                *flag = u8::from(terminated);
            }
            self.cursor = (self.cursor + count) % self.capacity;
            self.len = (self.len + count).min(self.capacity);
            self.inserted += count as u64;
            done += count;
        }
    }

    /// Draws `batch` indices uniformly, with replacement, from the transitions held.
    pub fn sample_indices(&self, rng: &mut impl Rng, batch: usize, out: &mut Vec<usize>) {
        assert!(self.len > 0, "cannot sample an empty replay buffer");
        out.clear();
        out.extend((0..batch).map(|_| rng.random_range(0..self.len)));
    }

    /// The transition at `index` (0 ≤ index < len, in storage order).
    pub fn get(&self, index: usize) -> Transition<'_> {
        let TransitionShape { obs_dim: d, action_dim: a, num_signals: n } = self.shape;
        let i = index;
        Transition {
            obs: &self.obs[i * d..(i + 1) * d],
            action: &self.action[i * a..(i + 1) * a],
            reward: self.reward[i],
            next_obs: &self.next_obs[i * d..(i + 1) * d],
            terminated: self.terminated[i] != 0,
            phi: &self.phi[i * n..(i + 1) * n],
            next_phi: &self.next_phi[i * n..(i + 1) * n],
        }
    }

    /// Every stored column, for checkpoints: `(name, values)`; terminal flags as 0/1 bytes.
    pub fn columns(&self) -> (Vec<(&'static str, &[f32])>, &[u8]) {
        (
            vec![
                ("obs", &self.obs[..]),
                ("action", &self.action[..]),
                ("reward", &self.reward[..]),
                ("next_obs", &self.next_obs[..]),
                ("phi", &self.phi[..]),
                ("next_phi", &self.next_phi[..]),
            ],
            &self.terminated,
        )
    }

    /// Ring position, fill and insert count, for checkpoints.
    pub fn counters(&self) -> (usize, usize, u64) {
        (self.cursor, self.len, self.inserted)
    }

    /// Rebuilds a buffer from [`ReplayBuffer::columns`] and [`ReplayBuffer::counters`].
    pub fn from_columns(
        shape: TransitionShape,
        capacity: usize,
        mut column: impl FnMut(&str, usize) -> Result<Vec<f32>, crate::LearnError>,
        terminated: Vec<u8>,
        (cursor, len, inserted): (usize, usize, u64),
    ) -> Result<Self, crate::LearnError> {
        let TransitionShape { obs_dim: d, action_dim: a, num_signals: n } = shape;
        if terminated.len() != capacity || cursor >= capacity || len > capacity {
            return Err(crate::LearnError::Checkpoint("replay checkpoint does not match its capacity".into()));
        }
        Ok(Self {
            shape,
            capacity,
            obs: column("obs", capacity * d)?,
            action: column("action", capacity * a)?,
            reward: column("reward", capacity)?,
            next_obs: column("next_obs", capacity * d)?,
            terminated,
            phi: column("phi", capacity * n)?,
            next_phi: column("next_phi", capacity * n)?,
            len,
            cursor,
            inserted,
        })
    }
}

/// How actions enter the selector's (and the critic's) input next to the observation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionEncoding {
    /// A discrete action of `n` as a one-hot row.
    OneHot(usize),
    /// A continuous action as it is.
    Raw,
}

impl ActionEncoding {
    /// Width of the encoded action.
    pub fn width(&self, action_dim: usize) -> usize {
        match self {
            ActionEncoding::OneHot(n) => *n,
            ActionEncoding::Raw => action_dim,
        }
    }
}

/// What staging computes on the CPU besides copying: everything about shaping that needs no network.
#[derive(Debug, Clone, Copy)]
pub struct StageSpec<'a> {
    /// Discount factor γ.
    pub gamma: f32,
    /// How actions are laid next to observations.
    pub encoding: ActionEncoding,
    /// Shaping scale factor λ: staged potential differences are λ·ΔΦᵢ.
    pub scale: f32,
    /// Weights wᵢ of a fixed combination (`sum`, `asr`): the fixed shaping is Σᵢ wᵢ·λΔΦᵢ.
    pub weights: Option<&'a [f32]>,
    /// Whether φ(s′) counts as zero at a terminal s′ (`potential.terminal = "zero"`).
    pub zero_terminal_potential: bool,
    /// The discount of Eq. 6's denominator difference λ(γ_D·φᵢ(s′) − φᵢ(s)): γ by default, 1 as printed.
    pub denominator_gamma: f32,
}

/// A sampled batch laid out for one upload to libtorch: every float field of the B transitions in one
/// vector, field after field (so `obs` and `next_obs` are adjacent), and the discrete action indices in
/// another. Reused across updates.
#[derive(Debug, Default, Clone)]
pub struct StagedBatch {
    /// Batch size B.
    pub batch: usize,
    /// Observation width d.
    pub obs_dim: usize,
    /// Encoded-action width.
    pub action_width: usize,
    /// Number of signals n.
    pub num_signals: usize,
    /// The fields, in the order of [`StagedBatch::field_sizes`].
    pub floats: Vec<f32>,
    /// Discrete action indices (B), empty for continuous actions.
    pub action_index: Vec<i64>,
}

/// Index of each field in [`StagedBatch::field_sizes`].
pub mod field {
    /// Observations s, `B × d`.
    pub const OBS: usize = 0;
    /// Next observations s′, `B × d`.
    pub const NEXT_OBS: usize = 1;
    /// s with the encoded action, `B × (d + action_width)`: the selector's and the critic's input.
    pub const OBS_ACTION: usize = 2;
    /// Environment reward r, `B`.
    pub const REWARD: usize = 3;
    /// γ·(1 − terminated), `B`.
    pub const DISCOUNT: usize = 4;
    /// λ·ΔΦᵢ, `B × n`.
    pub const DPHI: usize = 5;
    /// Σᵢ wᵢ·λΔΦᵢ, `B` (zero without fixed weights).
    pub const FIXED_SHAPING: usize = 6;
    /// The difference in Eq. 6's denominator, `B × n` (λΔΦᵢ itself unless it is printed's undiscounted one).
    pub const DENOMINATOR: usize = 7;
}

impl StagedBatch {
    /// Number of floats of each field, in layout order (see [`field`]).
    pub fn field_sizes(&self) -> [usize; 8] {
        let (b, d, w, n) = (self.batch, self.obs_dim, self.action_width, self.num_signals);
        [b * d, b * d, b * (d + w), b, b, b * n, b, b * n]
    }

    /// Offset of each field in `floats`.
    pub fn offsets(&self) -> [usize; 8] {
        let mut offsets = [0; 8];
        let mut at = 0;
        for (o, size) in offsets.iter_mut().zip(self.field_sizes()) {
            *o = at;
            at += size;
        }
        offsets
    }
}

impl ReplayBuffer {
    /// Gathers the transitions at `indices` into `out`, computing on the CPU what needs no network
    /// (see [`StageSpec`]): γ·(1 − terminated), λΔΦᵢ with ΔΦᵢ = γ·φᵢ(s′)·(1 − terminated) − φᵢ(s)
    /// (Eq. 3), and the fixed shaping.
    pub fn stage(&self, indices: &[usize], spec: &StageSpec<'_>, out: &mut StagedBatch) {
        let TransitionShape { obs_dim: d, action_dim: a, num_signals: n } = self.shape;
        let w = spec.encoding.width(a);
        *out = StagedBatch {
            batch: indices.len(),
            obs_dim: d,
            action_width: w,
            num_signals: n,
            floats: std::mem::take(&mut out.floats),
            action_index: std::mem::take(&mut out.action_index),
        };
        let total: usize = out.field_sizes().iter().sum();
        let [o_obs, o_next, o_oa, o_rew, o_disc, o_dphi, o_fixed, o_den] = out.offsets();
        out.floats.clear();
        out.floats.resize(total, 0.0);
        out.action_index.clear();
        let f = &mut out.floats;
        for (row, &i) in indices.iter().enumerate() {
            let t = self.get(i);
            f[o_obs + row * d..o_obs + (row + 1) * d].copy_from_slice(t.obs);
            f[o_next + row * d..o_next + (row + 1) * d].copy_from_slice(t.next_obs);
            let oa = &mut f[o_oa + row * (d + w)..o_oa + (row + 1) * (d + w)];
            oa[..d].copy_from_slice(t.obs);
            match spec.encoding {
                ActionEncoding::OneHot(_) => {
                    let k = t.action[0] as usize;
                    oa[d + k] = 1.0;
                    out.action_index.push(k as i64);
                }
                ActionEncoding::Raw => oa[d..].copy_from_slice(t.action),
            }
            f[o_rew + row] = t.reward;
            f[o_disc + row] = if t.terminated { 0.0 } else { spec.gamma };
            let mut fixed = 0.0;
            let zero_next = t.terminated && spec.zero_terminal_potential;
            for s in 0..n {
                let dphi = spec.scale * potential_difference(t.phi[s], t.next_phi[s], spec.gamma, zero_next);
                f[o_dphi + row * n + s] = dphi;
                f[o_den + row * n + s] = if spec.denominator_gamma == spec.gamma {
                    dphi
                } else {
                    spec.scale * potential_difference(t.phi[s], t.next_phi[s], spec.denominator_gamma, zero_next)
                };
                if let Some(weights) = spec.weights {
                    fixed += weights[s] * dphi;
                }
            }
            f[o_fixed + row] = fixed;
        }
    }
}

#[cfg(test)]
mod tests {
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
        let spec = StageSpec {
            gamma: 0.5,
            encoding: ActionEncoding::OneHot(3),
            scale: 10.0,
            weights: Some(&[1.0, 2.0]),
            zero_terminal_potential: true,
            denominator_gamma: 0.5,
        };
        buf.stage(&[0, 1], &spec, &mut staged);
        let [o_obs, o_next, o_oa, o_rew, o_disc, o_dphi, o_fixed, o_den] = staged.offsets();
        let f = &staged.floats;
        assert_eq!(&f[o_obs..o_next], &[1.0, 1.0, 2.0, 2.0]);
        assert_eq!(&f[o_oa..o_oa + 5], &[1.0, 1.0, 0.0, 1.0, 0.0], "obs then one-hot of action 1");
        assert_eq!(&f[o_rew..o_rew + 2], &[1.0, 2.0]);
        assert_eq!(&f[o_disc..o_disc + 2], &[0.5, 0.0]);
        // λΔΦ = 10·(γφ′ − φ): 10·[0.5·2 − 1, 0.5·0 + 1] = [0, 10]; terminal: φ′ = 0 → 10·[−2, 2].
        assert_eq!(&f[o_dphi..o_dphi + 4], &[0.0, 10.0, -20.0, 20.0]);
        // Σ wᵢλΔΦᵢ: 0 + 2·10 = 20; −20 + 40 = 20.
        assert_eq!(&f[o_fixed..o_fixed + 2], &[20.0, 20.0]);
        assert_eq!(&f[o_den..o_den + 4], &f[o_dphi..o_dphi + 4], "the denominator is ΔΦ itself by default");
        assert_eq!(staged.action_index, vec![1, 2]);
    }

    #[test]
    fn staging_keeps_an_observed_terminal_potential_and_the_printed_denominator() {
        let mut buf = ReplayBuffer::new(shape(), 8);
        insert_numbered(&mut buf, 1); // not terminal: φ = [1, -1], φ′ = [2, 0]
        insert_numbered(&mut buf, 2); // terminal: φ = [2, -2], φ′ = [3, -1]
        let mut staged = StagedBatch::default();
        let spec = StageSpec {
            gamma: 0.5,
            encoding: ActionEncoding::OneHot(3),
            scale: 10.0,
            weights: None,
            zero_terminal_potential: false,
            denominator_gamma: 1.0,
        };
        buf.stage(&[0, 1], &spec, &mut staged);
        let offsets = staged.offsets();
        let (dphi, den) =
            (&staged.floats[offsets[field::DPHI]..][..4], &staged.floats[offsets[field::DENOMINATOR]..][..4]);
        // Terminal row with φ′ observed: 10·[0.5·3 − 2, 0.5·(−1) + 2] = [−5, 15].
        assert_eq!(dphi, &[0.0, 10.0, -5.0, 15.0]);
        // As printed, undiscounted: 10·[2 − 1, 0 + 1] and 10·[3 − 2, −1 + 2].
        assert_eq!(den, &[10.0, 10.0, 10.0, 10.0]);
        assert_eq!(staged.floats[offsets[field::DISCOUNT] + 1], 0.0, "the TD target still does not bootstrap");
    }
}
