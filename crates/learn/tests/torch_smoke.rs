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

/// Threads of this process named `name` (OpenMP's workers take the name of the thread that made them).
fn threads_named(name: &str) -> usize {
    std::fs::read_dir("/proc/self/task")
        .unwrap()
        .filter(|task| {
            let comm = std::fs::read_to_string(task.as_ref().unwrap().path().join("comm")).unwrap_or_default();
            comm.trim() == name
        })
        .count()
}

/// A product of a minibatch's size (64 × 64: MKL splits it over OpenMP threads where it may; a 512 × 512
/// one it did not), then the threads named like the caller.
fn threads_after_a_product(name: &'static str) -> usize {
    let a = Tensor::ones([64, 64], (Kind::Float, tch::Device::Cpu));
    let _ = a.mm(&a).sum(Kind::Float).double_value(&[]);
    threads_named(name)
}

#[test]
fn a_thread_spawned_for_libtorch_runs_it_on_one_thread() {
    init_torch_threads(TorchThreads::default());
    let pinned =
        rewardmux_learn::threads::spawn_torch_thread("torch-pinned", || threads_after_a_product("torch-pinned"));
    assert_eq!(pinned.unwrap().join().unwrap(), 1, "an OpenMP team ran the pinned thread's product");
    // The control: a plain thread gets OpenMP's default, a team of one thread per core, so this test can
    // tell the two apart wherever there is more than one core.
    if std::thread::available_parallelism().map_or(1, |n| n.get()) > 1 {
        let plain =
            std::thread::Builder::new().name("torch-plain".into()).spawn(|| threads_after_a_product("torch-plain"));
        assert!(plain.unwrap().join().unwrap() > 1, "libtorch no longer makes a team on a plain thread");
    }
}
