//! Tests of params.rs.

use super::*;
use rand::SeedableRng;
use tch::Kind;

/// A store of one `inputs → outputs` layer (segment 0 its weight, 1 its bias) drawn from `seed`, at
/// learning rate `lr`, with target networks where `targets`.
fn one_layer(seed: u64, [inputs, outputs]: [i64; 2], lr: f32, targets: bool) -> ParamStore {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut layout = ParamLayout::default();
    layout.add_linear("l", inputs, outputs, lr, &mut rng);
    ParamStore::new(layout, AdamConfig::default(), targets)
}

/// One parameter, loss = θ·g so the gradient is g; compares with Adam computed by hand.
#[test]
fn adam_matches_hand_computed_steps() {
    let mut store = one_layer(0, [1, 1], 0.1, false);
    let theta0 = Vec::<f32>::try_from(store.flat().detach()).unwrap();
    let grads = [0.5f32, -1.0];
    let (mut m, mut v, mut theta) =
        ([0.0f64; 2], [0.0f64; 2], theta0.iter().map(|&t| f64::from(t)).collect::<Vec<_>>());
    for (t, &g) in grads.iter().enumerate() {
        let loss = (store.flat() * f64::from(g)).sum(Kind::Float);
        store.minimize(&loss);
        let step = (t + 1) as i32;
        for i in 0..2 {
            m[i] = 0.9 * m[i] + 0.1 * f64::from(g);
            v[i] = 0.999 * v[i] + 0.001 * f64::from(g) * f64::from(g);
            let m_hat = m[i] / (1.0 - 0.9f64.powi(step));
            let v_hat = v[i] / (1.0 - 0.999f64.powi(step));
            theta[i] -= 0.1 * m_hat / (v_hat.sqrt() + 1e-8);
        }
    }
    let got = Vec::<f32>::try_from(store.flat().detach()).unwrap();
    for (g, e) in got.iter().zip(&theta) {
        assert!((f64::from(*g) - e).abs() < 1e-6, "{got:?} vs {theta:?}");
    }
}

#[test]
fn a_held_segment_keeps_its_values_and_its_own_step_count() {
    // Weight (segment 0) and bias (segment 1) of one 1 → 1 layer; the weight is held for one step.
    let mut store = one_layer(0, [1, 1], 0.1, false);
    let values = |store: &ParamStore| Vec::<f32>::try_from(store.flat().detach()).unwrap();
    let before = values(&store);
    let _ = store.grad().shallow_clone().fill_(0.5);
    assert!(store.adam_step(0..1));
    let held = values(&store);
    assert_eq!(held[0], before[0], "the held weight does not move");
    assert_ne!(held[1], before[1], "the bias steps");
    assert!(store.adam_step(0..0));
    // The weight's first step, bias-corrected as a first step (m̂/√v̂ = 1): −lr, not a second step's.
    let first = f64::from(values(&store)[0] - held[0]);
    assert!((first + 0.1).abs() < 1e-6, "{first}");
    let steps: Vec<i64> = store
        .named_tensors()
        .into_iter()
        .find(|(n, _)| n == "adam/segment_steps")
        .map(|(_, t)| Vec::try_from(t).unwrap())
        .unwrap();
    assert_eq!(steps, [1, 2]);
}

#[test]
fn cached_views_follow_in_place_steps_and_carry_gradients() {
    let mut store = one_layer(2, [3, 2], 0.5, false);
    let x = Tensor::from_slice(&[1.0f32, -2.0, 0.5]).view([1, 3]);
    for _ in 0..3 {
        let cached = x.linear(&store.online_views()[0], Some(&store.online_views()[1])).square().sum(Kind::Float);
        let fresh_w = store.segment(0).view(store.flat());
        let fresh_b = store.segment(1).view(store.flat());
        let fresh = x.linear(&fresh_w, Some(&fresh_b)).square().sum(Kind::Float);
        assert_eq!(cached.double_value(&[]), fresh.double_value(&[]));
        let fresh_grad = Tensor::run_backward(&[fresh], &[store.flat()], false, false).remove(0);
        store.minimize(&cached);
        assert!(store.flat().grad().allclose(&fresh_grad, 0.0, 0.0, false));
    }
}

#[test]
fn glorot_uniform_has_zero_biases_and_weights_within_its_bound() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut layout = ParamLayout::new(NetworkInit::GlorotUniform);
    layout.add_linear("l", 40, 24, 0.1, &mut rng);
    let store = ParamStore::new(layout, AdamConfig::default(), false);
    let weight = Vec::<f32>::try_from(store.online_views()[0].flatten(0, -1)).unwrap();
    let bias = Vec::<f32>::try_from(&store.online_views()[1]).unwrap();
    assert!(bias.iter().all(|&b| b == 0.0), "{bias:?}");
    let bound = (6.0f32 / 64.0).sqrt();
    let largest = weight.iter().fold(0.0f32, |m, w| m.max(w.abs()));
    // Above PyTorch's 1/√40 ≈ 0.158 and near Glorot's √(6/64) ≈ 0.306 with 960 draws.
    assert!(largest <= bound && largest > 0.95 * bound, "largest |w| {largest}, bound {bound}");
}

#[test]
fn hard_target_update_copies_the_online_parameters() {
    let mut store = one_layer(4, [2, 1], 1.0, true);
    store.minimize(&store.flat().square().sum(Kind::Float));
    assert!(!store.target.as_ref().unwrap().equal(&store.flat().detach()), "the step moved the online copy");
    store.copy_to_target();
    assert!(store.target.as_ref().unwrap().equal(&store.flat().detach()));
}

#[test]
fn polyak_moves_targets_by_tau() {
    let mut store = one_layer(1, [2, 1], 1.0, true);
    let target_of = |store: &ParamStore| {
        store.target_views().iter().flat_map(|v| Vec::<f32>::try_from(v.flatten(0, -1)).unwrap()).collect::<Vec<_>>()
    };
    let before = target_of(&store);
    store.minimize(&store.flat().sum(Kind::Float));
    let online = Vec::<f32>::try_from(store.flat().detach()).unwrap();
    store.polyak_update(0.25);
    let after = target_of(&store);
    for i in 0..3 {
        let expected = before[i] + 0.25 * (online[i] - before[i]);
        assert!((after[i] - expected).abs() < 1e-6);
    }
}

#[test]
fn a_held_segment_keeps_its_moments_and_a_refused_step_changes_nothing() {
    let mut store = one_layer(0, [2, 2], 0.1, false);
    let state = |store: &ParamStore| -> Vec<(String, Vec<f32>)> {
        let named = store.named_tensors().into_iter().filter(|(n, _)| n != "adam/segment_steps");
        named.map(|(n, t)| (n, Vec::try_from(t.flatten(0, -1)).unwrap())).collect()
    };
    let _ = store.grad().shallow_clone().fill_(0.5);
    assert!(store.adam_step(0..0));
    let _ = store.grad().shallow_clone().fill_(-0.25);
    assert!(store.adam_step(0..0));
    let after_two = state(&store);
    let _ = store.grad().shallow_clone().fill_(2.0);
    assert!(store.adam_step(0..1));
    let held = state(&store);
    for ((name, was), (_, now)) in after_two.iter().zip(&held) {
        let of_weight = name.ends_with("l.weight");
        assert_eq!(was == now, of_weight, "{name}: only the held weight's numbers stay");
    }
    let _ = store.grad().shallow_clone().fill_(1.0).get(3).fill_(f64::INFINITY);
    assert!(!store.adam_step(0..0), "an infinite gradient is refused");
    assert_eq!(state(&store), held, "a refused step changes no parameter and no moment");
}
