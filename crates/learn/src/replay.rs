//! The replay buffer: a preallocated ring of transitions with their shaping potentials.

use rand::Rng;
use rewardmux_actor::Transitions;
use rewardmux_envs::potential_difference;

/// The most transitions a replay may hold (10⁸, a hundred times Stable-Baselines3's default): the
/// buffer is allocated whole at the start, and 10¹² aborted on allocation.
pub const MAX_CAPACITY: usize = 100_000_000;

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

/// What staging computes on the CPU besides copying: the discount and the potential differences, the
/// same for every strategy (what each makes of them is its own, see [`crate::strategy`]).
#[derive(Debug, Clone, Copy)]
pub struct StageSpec {
    /// Discount factor γ.
    pub gamma: f32,
    /// How actions are laid next to observations.
    pub encoding: ActionEncoding,
    /// Whether φ(s′) counts as zero at a terminal s′ (`potential.terminal = "zero"`).
    pub zero_terminal_potential: bool,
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
    /// ΔΦᵢ = γ·φᵢ(s′) − φᵢ(s), `B × n` (unscaled: a strategy applies its own λ).
    pub const DPHI: usize = 5;
    /// φᵢ(s), `B × n`.
    pub const PHI: usize = 6;
    /// φᵢ(s′) as ΔΦ uses it (zero at a terminal s′ unless the terminal potential is observed), `B × n`.
    pub const NEXT_PHI: usize = 7;
}

impl StagedBatch {
    /// Number of floats of each field, in layout order (see [`field`]).
    pub fn field_sizes(&self) -> [usize; 8] {
        let (b, d, w, n) = (self.batch, self.obs_dim, self.action_width, self.num_signals);
        [b * d, b * d, b * (d + w), b, b, b * n, b * n, b * n]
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

    /// The floats of field `index` (see [`field`]).
    pub fn field(&self, index: usize) -> &[f32] {
        &self.floats[self.offsets()[index]..][..self.field_sizes()[index]]
    }
}

impl ReplayBuffer {
    /// Gathers the transitions at `indices` into `out`, computing on the CPU what needs no network
    /// (see [`StageSpec`]): γ·(1 − terminated) and ΔΦᵢ = γ·φᵢ(s′) − φᵢ(s) (Eq. 3).
    pub fn stage(&self, indices: &[usize], spec: &StageSpec, out: &mut StagedBatch) {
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
        let [o_obs, o_next, o_oa, o_rew, o_disc, o_dphi, o_phi, o_next_phi] = out.offsets();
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
            let zero_next = t.terminated && spec.zero_terminal_potential;
            for s in 0..n {
                let at = row * n + s;
                f[o_dphi + at] = potential_difference(t.phi[s], t.next_phi[s], spec.gamma, zero_next);
                f[o_phi + at] = t.phi[s];
                f[o_next_phi + at] = if zero_next { 0.0 } else { t.next_phi[s] };
            }
        }
    }
}

#[cfg(test)]
mod tests;
