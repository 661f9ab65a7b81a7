//! The fixed-order products on a CPU with AVX-512: every output computed by the arithmetic that
//! `matrixmultiply`'s FMA/AVX2 kernel gives it, in 16-lane vectors.
//!
//! What fixes an output's bits in that kernel (matrixmultiply 0.3.11: `gemm.rs`, `sgemm_kernel.rs`) is
//! kept here exactly: k is cut into blocks of 256 (its `S_KC`); in each block the products a_ik·b_kj
//! are fused into one sum s in k's order from +0.0; the block is then added to the output as
//! fl(s + fl(β·c)) (+0.0 for β·c where β = 0), the first block with the caller's β and the others with
//! 1; except in its edge tiles (it cuts C into 8×8 tiles from the top left: the last m mod 8 rows and
//! n mod 8 columns), which add fl(s + 0.0) to fl(β·c), or store it where β = 0 — a difference only in
//! the sign of an underflowed zero. Which outputs are computed together, and in vectors of which
//! width, changes no output, so this kernel gives that kernel's bytes for every input (the tests compare
//! them around every block and tile edge, signed zeros included), and the record's `portable` stays
//! true; it is used because a CPU whose 512-bit units run at full width does twice the multiply-adds
//! per cycle.

// Intrinsics and raw operands: the kernel reads matrices of any strides from libtorch's storage.
#![allow(unsafe_code)]

use std::arch::x86_64::*;
use std::cell::RefCell;
use std::sync::OnceLock;

use super::Mat;

/// matrixmultiply's depth block (`S_KC` for f32).
pub(super) const DEPTH_BLOCK: usize = 256;
/// matrixmultiply's AVX2 tile (`MR` = `NR` = 8), whose last partial rows and columns are its edge tiles.
const ITS_TILE: usize = 8;
/// A tile here: rows of A broadcast, and columns of B in two vectors.
const ROWS: usize = 8;
const COLS: usize = 32;
const LANES: usize = 16;

/// Whether this process computes `m × k × n` products here, and how: the CPU has AVX-512F and
/// `REWARDMUX_AVX512=0` does not turn it off (to time or check the AVX2 kernel on the same machine);
/// a product at least a vector wide is computed as it is, one narrower but at least a vector tall as
/// its transpose (Cᵀ = Bᵀ·Aᵀ: the same sums, and matrixmultiply's edge tiles are its transpose's), and
/// a smaller one not here (it gains nothing).
pub(super) fn takes(m: usize, k: usize, n: usize) -> Option<Orientation> {
    static AVAILABLE: OnceLock<bool> = OnceLock::new();
    let available = *AVAILABLE.get_or_init(|| {
        std::arch::is_x86_feature_detected!("avx512f") && std::env::var("REWARDMUX_AVX512").as_deref() != Ok("0")
    });
    match () {
        _ if !available || k == 0 => None,
        _ if n >= LANES => Some(Orientation::AsIs),
        _ if m >= LANES => Some(Orientation::Transposed),
        _ => None,
    }
}

/// How [`takes`] computes a product.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Orientation {
    /// C = A·B.
    AsIs,
    /// Cᵀ = Bᵀ·Aᵀ.
    Transposed,
}

thread_local! {
    /// A panel of B packed row after row, `COLS` wide and zero-padded, reused by each product here.
    static PANEL: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Where matrixmultiply's edge tiles start: outputs at or beyond either are added as they add them.
#[derive(Clone, Copy)]
struct Edges {
    row: usize,
    col: usize,
}

/// The outputs one call of [`block_sums`] gives.
#[derive(Clone, Copy)]
struct Tile {
    i0: usize,
    j0: usize,
    rows: usize,
    width: usize,
}

/// `c = a · b + beta · c`, `a` `m × k`, `b` `k × n`, `c` `m × n` (shapes checked by the caller).
///
/// # Safety
/// The CPU has AVX-512F; every element `a` and `b` address by their strides is readable; `c`'s `m · n`
/// elements are writable, distinct and apart from both.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn gemm(a: Mat, b: Mat, beta: f32, c: Mat) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    let edges = Edges { row: m - m % ITS_TILE, col: n - n % ITS_TILE };
    // Taken out of the thread's slot for the call (no closure: it would not inherit the feature).
    let mut panel = PANEL.take();
    panel.resize(DEPTH_BLOCK * COLS, 0.0);
    for k0 in (0..k).step_by(DEPTH_BLOCK) {
        let depth = DEPTH_BLOCK.min(k - k0);
        let beta = if k0 == 0 { beta } else { 1.0 };
        for j0 in (0..n).step_by(COLS) {
            let width = COLS.min(n - j0);
            // SAFETY (all below): within the operands by the caller's word; rows past `m` read row m − 1.
            let (panel_ptr, panel_stride) = if b.col_stride == 1 && width == COLS {
                (unsafe { b.ptr.cast_const().offset(k0 as isize * b.row_stride + j0 as isize) }, b.row_stride)
            } else {
                unsafe { pack(&mut panel, b, k0, depth, j0, width) };
                (panel.as_ptr(), COLS as isize)
            };
            for i0 in (0..m).step_by(ROWS) {
                let tile = Tile { i0, j0, rows: ROWS.min(m - i0), width };
                let mut rows = [a.ptr.cast_const(); ROWS];
                for (r, row) in rows.iter_mut().enumerate() {
                    let i = (i0 + r).min(m - 1) as isize;
                    *row = unsafe { a.ptr.offset(i * a.row_stride + k0 as isize * a.col_stride) };
                }
                let sums = unsafe { block_sums(rows, a.col_stride, panel_ptr, panel_stride, depth) };
                unsafe { add_into(c, tile, &sums, beta, edges) };
            }
        }
    }
    PANEL.set(panel);
}

/// Columns `j0 .. j0 + width` of rows `k0 .. k0 + depth` of `b` into `panel`, `COLS` a row, zeros after.
/// A `b` stored column after column (the transpose of a weight matrix, as a layer's forward reads it)
/// is packed 16 × 16 at a time through a transpose in registers: element by element it cost a 256-wide
/// forward product as much as its multiply-adds.
#[target_feature(enable = "avx512f")]
unsafe fn pack(panel: &mut [f32], b: Mat, k0: usize, depth: usize, j0: usize, width: usize) {
    let by_blocks = b.row_stride == 1;
    let (block_depth, block_width) = if by_blocks { (depth - depth % LANES, width - width % LANES) } else { (0, 0) };
    for kb in (0..block_depth).step_by(LANES) {
        for jb in (0..block_width).step_by(LANES) {
            // SAFETY: the block's 16 columns of b are 16 runs of 16 elements within b (the caller's word).
            let first = unsafe { b.ptr.offset((k0 + kb) as isize + (j0 + jb) as isize * b.col_stride) };
            let columns: [__m512; LANES] =
                std::array::from_fn(|jj| unsafe { _mm512_loadu_ps(first.offset(jj as isize * b.col_stride)) });
            for (kk, row) in transpose(columns).into_iter().enumerate() {
                let at = (kb + kk) * COLS + jb;
                unsafe { _mm512_storeu_ps(panel[at..at + LANES].as_mut_ptr(), row) };
            }
        }
    }
    for (kk, row) in panel.chunks_exact_mut(COLS).take(depth).enumerate() {
        let start = (k0 + kk) as isize * b.row_stride + j0 as isize * b.col_stride;
        let done = if kk < block_depth { block_width } else { 0 };
        for (jj, x) in row.iter_mut().enumerate().skip(done) {
            // SAFETY: an element of `b` (the caller's word).
            *x = if jj < width { unsafe { *b.ptr.offset(start + jj as isize * b.col_stride) } } else { 0.0 };
        }
    }
}

/// The 16 × 16 transpose of `rows` (unpacks within 128-bit lanes, then lane shuffles).
#[target_feature(enable = "avx512f")]
fn transpose(rows: [__m512; LANES]) -> [__m512; LANES] {
    let pairs: [__m512; LANES] = std::array::from_fn(|i| {
        let (a, b) = (rows[i & !1], rows[i | 1]);
        if i % 2 == 0 { _mm512_unpacklo_ps(a, b) } else { _mm512_unpackhi_ps(a, b) }
    });
    // quads[4g + e]: element e of each 128-bit lane, rows 4g .. 4g + 4.
    let quads: [__m512d; LANES] = std::array::from_fn(|i| {
        let (g, e) = (i / 4, i % 4);
        let (a, b) = (_mm512_castps_pd(pairs[4 * g + e / 2]), _mm512_castps_pd(pairs[4 * g + 2 + e / 2]));
        if e % 2 == 0 { _mm512_unpacklo_pd(a, b) } else { _mm512_unpackhi_pd(a, b) }
    });
    let quad = |i: usize| _mm512_castpd_ps(quads[i]);
    let mut out = [_mm512_setzero_ps(); LANES];
    for e in 0..4 {
        // Lanes 0 and 2 (imm 0x88) or 1 and 3 (0xdd) of two quads.
        let v0 = _mm512_shuffle_f32x4::<0x88>(quad(e), quad(4 + e));
        let v1 = _mm512_shuffle_f32x4::<0xdd>(quad(e), quad(4 + e));
        let v2 = _mm512_shuffle_f32x4::<0x88>(quad(8 + e), quad(12 + e));
        let v3 = _mm512_shuffle_f32x4::<0xdd>(quad(8 + e), quad(12 + e));
        out[e] = _mm512_shuffle_f32x4::<0x88>(v0, v2);
        out[8 + e] = _mm512_shuffle_f32x4::<0xdd>(v0, v2);
        out[4 + e] = _mm512_shuffle_f32x4::<0x88>(v1, v3);
        out[12 + e] = _mm512_shuffle_f32x4::<0xdd>(v1, v3);
    }
    out
}

/// For `ROWS` rows of A (`rows`, k advancing by `a_step`) and `COLS` columns of B (row kk at
/// `panel + kk · panel_stride`), each output's products over `depth` fused in k's order from +0.0.
#[target_feature(enable = "avx512f")]
unsafe fn block_sums(
    rows: [*const f32; ROWS],
    a_step: isize,
    panel: *const f32,
    panel_stride: isize,
    depth: usize,
) -> [[__m512; 2]; ROWS] {
    let mut sums = [[_mm512_setzero_ps(); 2]; ROWS];
    for kk in 0..depth as isize {
        // SAFETY: within the panel and the rows (the caller's word).
        let (b0, b1) = unsafe {
            let row = panel.offset(kk * panel_stride);
            (_mm512_loadu_ps(row), _mm512_loadu_ps(row.add(LANES)))
        };
        for (sum, row) in sums.iter_mut().zip(rows) {
            let x = _mm512_set1_ps(unsafe { *row.offset(kk * a_step) });
            sum[0] = _mm512_fmadd_ps(x, b0, sum[0]);
            sum[1] = _mm512_fmadd_ps(x, b1, sum[1]);
        }
    }
    sums
}

/// Adds one depth block's `sums` into the tile's outputs of `c` as matrixmultiply does.
#[target_feature(enable = "avx512f")]
unsafe fn add_into(c: Mat, tile: Tile, sums: &[[__m512; 2]; ROWS], beta: f32, edges: Edges) {
    for (r, pair) in sums.iter().enumerate().take(tile.rows) {
        let i = tile.i0 + r;
        for (v, &sum) in pair.iter().enumerate() {
            let j = tile.j0 + v * LANES;
            if j >= tile.j0 + tile.width {
                break;
            }
            // SAFETY: (i, j) is an output of the m × n matrix `c` (the caller's word).
            let out = unsafe { c.ptr.offset(i as isize * c.row_stride + j as isize * c.col_stride) };
            if c.col_stride == 1 && i < edges.row && j + LANES <= edges.col {
                let scaled = if beta == 0.0 {
                    _mm512_setzero_ps()
                } else {
                    _mm512_mul_ps(unsafe { _mm512_loadu_ps(out) }, _mm512_set1_ps(beta))
                };
                unsafe { _mm512_storeu_ps(out, _mm512_add_ps(sum, scaled)) };
                continue;
            }
            let mut lanes = [0.0f32; LANES];
            unsafe { _mm512_storeu_ps(lanes.as_mut_ptr(), sum) };
            let valid = (tile.j0 + tile.width - j).min(LANES);
            for (l, &s) in lanes[..valid].iter().enumerate() {
                // SAFETY: within the row's valid columns.
                let o = unsafe { &mut *out.offset(l as isize * c.col_stride) };
                *o = add_block(s, *o, beta, i >= edges.row || j + l >= edges.col);
            }
        }
    }
}

/// One block's sum `s` added to an output `c`: fl(s + fl(β·c)) in matrixmultiply's complete tiles (its
/// fused α·s + β·c with α = 1), fl(fl(β·c) + fl(s + 0.0)) in its edge tiles (s computed with β = 0
/// into a buffer, then added).
fn add_block(s: f32, c: f32, beta: f32, its_edge: bool) -> f32 {
    if its_edge {
        let s = s + 0.0;
        if beta == 0.0 { s } else { c * beta + s }
    } else {
        s + if beta == 0.0 { 0.0 } else { c * beta }
    }
}

#[cfg(test)]
mod tests;
