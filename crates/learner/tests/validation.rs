//! Property: a batch mutated at random from a good one is refused by `validate_batch` exactly when an
//! independent reference check finds it malformed, and an accepted one is stored in replay exactly as
//! sent (so a refusal inserts nothing, and nothing is inserted that was not sent).

use proptest::prelude::*;
use rewardmux_envs::Space;
use rewardmux_learn::{ReplayBuffer, TransitionShape};
use rewardmux_learner::validate::{BatchShape, validate_batch};
use rewardmux_proto::v1;
use rewardmux_service::convert::transitions;

const N: usize = 6;
const OBS: usize = 4;
const SIGNALS: usize = 2;
const BOUND: f32 = 1e6;
const PUBLISHED: u64 = 5;

fn shape() -> BatchShape {
    let action_space = Space::Discrete { n: 2 };
    BatchShape { obs_dim: OBS, action_space, num_signals: SIGNALS, max_transitions: 8, max_abs_value: BOUND }
}

fn good() -> v1::TransitionBatch {
    let mut terminated = vec![false; N];
    terminated[N - 1] = true;
    v1::TransitionBatch {
        worker_id: 1,
        len: N as u32,
        obs: (0..N * OBS).map(|i| i as f32 * 0.01).collect(),
        action: (0..N).map(|i| (i % 2) as f32).collect(),
        reward: vec![1.0; N],
        next_obs: (0..N * OBS).map(|i| i as f32 * 0.02).collect(),
        terminated,
        truncated: vec![false; N],
        phi: vec![-0.1; N * SIGNALS],
        next_phi: vec![-0.2; N * SIGNALS],
        weights_version: vec![PUBLISHED; N],
        episodes: vec![v1::EpisodeSummary {
            env_return: 6.0,
            length: 6,
            weights_version: PUBLISHED,
            exploration: 0.1,
            env_index: 0,
            incomplete: false,
        }],
        env_index: vec![0; N],
    }
}

/// One random change to a batch.
#[derive(Debug, Clone)]
enum Mutation {
    Value { column: usize, index: usize, value: f32 },
    Action { index: usize, value: f32 },
    Len(u32),
    DropLast(usize),
    Flag { index: usize, terminated: bool },
    Episodes { count: usize, length: u32, env_return: f64, exploration: f64 },
    Version { index: usize, version: u64 },
}

fn value() -> impl Strategy<Value = f32> {
    prop_oneof![
        Just(f32::NAN),
        Just(f32::INFINITY),
        Just(f32::NEG_INFINITY),
        Just(1e30f32),
        Just(-2e6f32),
        Just(BOUND),
        -10.0f32..10.0,
    ]
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (0..5usize, 0..N * OBS, value()).prop_map(|(column, index, value)| Mutation::Value { column, index, value }),
        (0..N, prop_oneof![Just(0.0f32), Just(1.0), Just(2.0), Just(0.5), Just(-1.0)])
            .prop_map(|(index, value)| Mutation::Action { index, value }),
        (0..12u32).prop_map(Mutation::Len),
        (0..8usize).prop_map(Mutation::DropLast),
        (0..N, any::<bool>()).prop_map(|(index, terminated)| Mutation::Flag { index, terminated }),
        (
            0..4usize,
            0..8u32,
            prop_oneof![Just(f64::NAN), Just(1e12), -50.0f64..50.0],
            prop_oneof![Just(f64::NAN), 0.0f64..1.0]
        )
            .prop_map(|(count, length, env_return, exploration)| Mutation::Episodes {
                count,
                length,
                env_return,
                exploration
            }),
        (0..N, 0..8u64).prop_map(|(index, version)| Mutation::Version { index, version }),
    ]
}

fn apply(batch: &mut v1::TransitionBatch, m: &Mutation) {
    match *m {
        Mutation::Value { column, index, value } => {
            let column = match column {
                0 => &mut batch.obs,
                1 => &mut batch.next_obs,
                2 => &mut batch.reward,
                3 => &mut batch.phi,
                _ => &mut batch.next_phi,
            };
            set(column, index, value);
        }
        Mutation::Action { index, value } => set(&mut batch.action, index, value),
        Mutation::Len(len) => batch.len = len,
        Mutation::DropLast(column) => match column {
            0 => drop(batch.obs.pop()),
            1 => drop(batch.action.pop()),
            2 => drop(batch.reward.pop()),
            3 => drop(batch.terminated.pop()),
            4 => drop(batch.truncated.pop()),
            5 => drop(batch.phi.pop()),
            6 => drop(batch.weights_version.pop()),
            _ => drop(batch.next_phi.pop()),
        },
        Mutation::Flag { index, terminated } => set(&mut batch.terminated, index, terminated),
        Mutation::Episodes { count, length, env_return, exploration } => {
            let summary = v1::EpisodeSummary {
                env_return,
                length,
                weights_version: PUBLISHED,
                exploration,
                env_index: 0,
                incomplete: false,
            };
            batch.episodes = vec![summary; count];
        }
        Mutation::Version { index, version } => set(&mut batch.weights_version, index, version),
    }
}

/// Sets entry `index` (modulo the length) of a non-empty column.
fn set<T>(column: &mut [T], index: usize, value: T) {
    if !column.is_empty() {
        let at = index % column.len();
        column[at] = value;
    }
}

/// What a well-formed batch is, written out plainly and apart from the code under test.
fn well_formed(b: &v1::TransitionBatch) -> bool {
    let n = b.len as usize;
    let lengths = n <= 8
        && [b.obs.len(), b.next_obs.len()] == [n * OBS; 2]
        && [b.action.len(), b.reward.len(), b.terminated.len(), b.truncated.len(), b.weights_version.len()] == [n; 5]
        && [b.phi.len(), b.next_phi.len()] == [n * SIGNALS; 2];
    if !lengths {
        return false;
    }
    let values = [&b.obs, &b.next_obs, &b.reward, &b.phi, &b.next_phi]
        .iter()
        .all(|c| c.iter().all(|v| v.is_finite() && v.abs() <= BOUND));
    let actions = b.action.iter().all(|&a| a == 0.0 || a == 1.0);
    let versions =
        b.weights_version.iter().chain(b.episodes.iter().map(|e| &e.weights_version)).all(|&v| v <= PUBLISHED);
    let ends = (0..n).filter(|&t| b.terminated[t] || b.truncated[t]).count();
    let episodes = b.episodes.len() <= ends
        && b.episodes.iter().all(|e| {
            e.length > 0
                && e.env_return.is_finite()
                && e.env_return.abs() <= f64::from(BOUND) * f64::from(e.length)
                && e.exploration.is_finite()
        });
    values && actions && versions && episodes
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn refused_exactly_when_malformed_and_stored_exactly_as_sent(mutations in proptest::collection::vec(mutation(), 0..4)) {
        let mut batch = good();
        for m in &mutations {
            apply(&mut batch, m);
        }
        let checked = validate_batch(&batch, &shape(), PUBLISHED);
        prop_assert_eq!(checked.is_ok(), well_formed(&batch), "{:?} → {:?}", mutations, checked.err().map(|e| e.to_string()));
        let mut replay = ReplayBuffer::new(TransitionShape { obs_dim: OBS, action_dim: 1, num_signals: SIGNALS }, 64);
        if let Ok(n) = checked {
            // The learner inserts only what validation admitted, column by column.
            replay.add(&transitions(&batch));
            prop_assert_eq!(replay.len(), n);
            let (columns, terminated) = replay.columns();
            for (name, stored) in columns {
                let sent: &[f32] = match name {
                    "obs" => &batch.obs,
                    "action" => &batch.action,
                    "reward" => &batch.reward,
                    "next_obs" => &batch.next_obs,
                    "phi" => &batch.phi,
                    _ => &batch.next_phi,
                };
                prop_assert_eq!(&stored[..sent.len()], sent, "{}", name);
            }
            let flags: Vec<u8> = batch.terminated.iter().map(|&t| u8::from(t)).collect();
            prop_assert_eq!(&terminated[..n], &flags[..]);
        }
    }
}
