//! Loads the real libtorch: a forward and backward pass with values checked by hand.

use rewardmux_learn::threads::{TorchThreads, init_torch_threads};
use tch::{Kind, Tensor};

#[test]
fn forward_and_backward_give_hand_computed_values() {
    init_torch_threads(TorchThreads::default());
    assert_eq!(tch::get_num_threads(), 1);

    // y = sum(w · x) + b with w = [1, 2, 3], x = [4, 5, 6], b = 0.5 → 32.5; dy/dw = x, dy/db = 1.
    let w = Tensor::from_slice(&[1.0f32, 2.0, 3.0]).set_requires_grad(true);
    let b = Tensor::from_slice(&[0.5f32]).set_requires_grad(true);
    let x = Tensor::from_slice(&[4.0f32, 5.0, 6.0]);
    let y = ((&w * &x).sum(Kind::Float) + &b).sum(Kind::Float);
    assert_eq!(y.double_value(&[]), 32.5);
    y.backward();
    assert_eq!(Vec::<f32>::try_from(w.grad()).unwrap(), vec![4.0, 5.0, 6.0]);
    assert_eq!(Vec::<f32>::try_from(b.grad()).unwrap(), vec![1.0]);
}
