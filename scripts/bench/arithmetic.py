"""The switches of rewardmux's portable arithmetic (crates/learn/src/arithmetic.rs, Arithmetic::Portable,
on a CPU with AVX2), for the comparison scripts that run PyTorch in the same arithmetic: MKL, ATen and
oneDNN read them once, at their first use, so they are set before torch loads."""

PORTABLE = {"MKL_CBWR": "COMPATIBLE", "ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2"}
