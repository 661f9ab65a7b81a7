//! Learning core of rewardmux (placeholder during foundation).

pub mod threads;
