//! The `rewardmux` binary (foundation stub).

fn main() {
    rewardmux_learn::threads::init_torch_threads(Default::default());
    println!("rewardmux");
}
