//! Environments of rewardmux (placeholder during foundation).
