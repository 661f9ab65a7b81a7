"""The switches of rewardmux's portable and compatible arithmetic (crates/learn/src/arithmetic.rs, on a
CPU with AVX2), for the comparison scripts that run PyTorch under them: MKL, ATen and oneDNN read them
once, at their first use, so they are set before torch loads. (rewardmux's portable products are its own
kernel's, which PyTorch has not: under these switches PyTorch runs what rewardmux calls compatible.)"""

PORTABLE = {"MKL_CBWR": "COMPATIBLE", "ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2"}
