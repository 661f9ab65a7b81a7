//! The written-out networks' matrix products ([`crate::mlp`]), in portable arithmetic by one
//! fixed-order kernel: `matrixmultiply`'s single-precision FMA/AVX2 kernel (bluss's crate, pure Rust,
//! no threads), the same instructions in the same order on every x86-64 CPU with AVX2 and FMA. So the
//! products repeat bit for bit across CPU kinds by construction, within 5 % of native per update
//! (`rewardmux bench arithmetic`; docs/benchmarks.md), where MKL's own ways there fall short: its
//! compatible branch (the `compatible` arithmetic) costs about 2× on a 256-wide layer, and its AVX2
//! branch gives other bytes on an Intel CPU than on an AMD one (`scripts/bench/emulated_cpus.sh`).
//! On a CPU with AVX-512 the same outputs are computed in 16-lane vectors ([`avx512`]): each output by
//! the AVX2 kernel's own operations in its own order, so with its bytes (a test compares them), at
//! up to twice its speed.
//!
//! The kernel is chosen once per process, where the arithmetic in force is portable
//! ([`Arithmetic::in_force`], which records runs, so the record and the products agree); in native and
//! compatible arithmetic, and on a CPU without AVX2 and FMA, the products are libtorch's (MKL's). The
//! crate's own unit tests run the kernel whatever the switches, so that the autograd references check it. The
//! element-wise steps between the products (bias, ReLU and its backward) are written out beside the
//! kernel: exact operations, with no libtorch operator call each (a dozen per small network's update);
//! so are the bias gradients, column sums by the additions the kernel's product with a row of ones
//! makes, in its order.
//! `matrixmultiply` must stay without its `avx512` feature, which would take its own AVX-512 kernel,
//! of other tiles and so other edge tiles, not checked to give these bytes (a test reads the build's
//! features).

use std::sync::OnceLock;

use tch::Tensor;

mod avx512;

use crate::arithmetic::Arithmetic;

/// Whether this process computes the products with the fixed-order kernel.
pub(crate) fn fixed_order() -> bool {
    static FIXED: OnceLock<bool> = OnceLock::new();
    *FIXED.get_or_init(|| {
        if cfg!(test) {
            return crate::arithmetic::has_fixed_order_kernel();
        }
        Arithmetic::in_force() == Arithmetic::Portable
    })
}

/// `out = a · b` for 2-D float CPU tensors of any strides (a transposed view is read in place).
pub(crate) fn mm_out(out: &Tensor, a: &Tensor, b: &Tensor) {
    if fixed_order() {
        gemm(Mat::of(out), Mat::of(a), Mat::of(b), 0.0);
    } else {
        let _ = a.mm_out(out, b);
    }
}

/// `out = aᵀ · b`: a weight gradient, gᵀ · input, without a transposed view to make.
pub(crate) fn mm_tn_out(out: &Tensor, a: &Tensor, b: &Tensor) {
    if fixed_order() {
        gemm(Mat::of(out), Mat::of(a).t(), Mat::of(b), 0.0);
    } else {
        let _ = a.tr().mm_out(out, b);
    }
}

/// `out = 1ᵀ · g` into the one-dimensional `out`: a bias gradient, the column sums of `g` in the kernel's
/// fixed order. `ones` (a row of ones, as long as `g` is tall) is multiplied only by libtorch, and by the
/// kernel where `g` is not packed; a packed `g` is summed without the product ([`column_sums`]).
#[allow(unsafe_code)]
pub(crate) fn column_sums_out(out: &Tensor, ones: &Tensor, g: &Tensor) {
    if !fixed_order() {
        let _ = ones.mm_out(&out.view([1, -1]), g);
        return;
    }
    let (sums, rows) = (Mat::row(out), Mat::of(g));
    if !rows.packed() || rows.rows == 0 || rows.cols == 0 || sums.cols != rows.cols || !sums.disjoint(&rows) {
        return gemm(sums, Mat::of(ones), rows, 0.0);
    }
    // SAFETY: both packed (checked), `out` written only here and apart from `g` (checked).
    let (sums, rows) = unsafe { (sums.values_mut(), rows.values()) };
    column_sums(sums, rows);
}

/// The column sums of the packed rows `g` (`sums.len()` wide) into `sums`, by the kernel's arithmetic
/// for a product with a row of ones, without the product: in each depth block of 256 rows, every row
/// fused into a sum from +0.0 (fma(1, g, s) is g + s rounded once, an add), and the blocks' sums added
/// in order, as a one-row product's edge tiles add them (avx512.rs: c·1 + (s + 0.0), where c·1 = c
/// and a sum begun at +0.0 is never −0.0). The product computed its one row in a tile of eight.
fn column_sums(sums: &mut [f32], g: &[f32]) {
    let mut blocks = g.chunks(avx512::DEPTH_BLOCK * sums.len());
    block_sums(sums, blocks.next().unwrap_or_default());
    let mut block = Vec::new();
    for rows in blocks {
        block.resize(sums.len(), 0.0);
        block_sums(&mut block, rows);
        sums.iter_mut().zip(&block).for_each(|(c, &s)| *c += s);
    }
}

/// Each column of `rows` summed in row order from +0.0 into `into`, its width.
fn block_sums(into: &mut [f32], rows: &[f32]) {
    into.fill(0.0);
    for row in rows.chunks_exact(into.len()) {
        for (s, &x) in into.iter_mut().zip(row) {
            *s += x;
        }
    }
}

/// `out = bias + input · wᵀ`, the bias (one row) added to every row: a linear layer's forward.
#[allow(unsafe_code)]
pub(crate) fn linear_out(out: &mut Tensor, bias: &Tensor, input: &Tensor, w: &Tensor) {
    if !fixed_order() {
        let _ = bias.addmm_out(out, input, &w.tr());
        return;
    }
    let (target, bias_row) = (Mat::of(out), Mat::row(bias));
    assert!(target.disjoint(&bias_row), "a layer's output overlaps its bias");
    // SAFETY: both packed (checked), `out` written only here and apart from the bias (checked).
    let (rows, bias_values) = unsafe { (target.values_mut(), bias_row.values()) };
    for row in rows.chunks_exact_mut(target.cols) {
        row.copy_from_slice(bias_values);
    }
    gemm(target, Mat::of(input), Mat::of(w).t(), 1.0);
}

/// ReLU in place (NaN stays NaN, as in libtorch).
#[allow(unsafe_code)]
pub(crate) fn relu_(t: &mut Tensor) {
    if !fixed_order() {
        let _ = t.relu_();
        return;
    }
    // A select stored every time, not a branch: the loop vectorises (a branch per element mispredicted
    // on half of them and cost more than the products of a 64-wide layer).
    // SAFETY: packed (checked); `t` is borrowed mutably, so nothing else reads it meanwhile.
    for x in unsafe { Mat::of(t).values_mut() } {
        *x = if *x < 0.0 { 0.0 } else { *x };
    }
}

/// ReLU's backward: `grad_input = grad_output` where `output > 0`, else 0 (libtorch's
/// `threshold_backward` at 0), into a buffer apart from both.
#[allow(unsafe_code)]
pub(crate) fn relu_backward_out(grad_input: &Tensor, grad_output: &Tensor, output: &Tensor) {
    if !fixed_order() {
        let _ = output.threshold_backward_grad_input(grad_input, grad_output, 0.0);
        return;
    }
    let (into, from, out) = (Mat::of(grad_input), Mat::of(grad_output), Mat::of(output));
    assert!(from.rows == into.rows && out.rows == into.rows && from.cols == into.cols && out.cols == into.cols);
    assert!(into.disjoint(&from) && into.disjoint(&out), "ReLU's backward in place");
    // SAFETY: all packed (checked); the one written overlaps neither read (checked).
    let (into, from, out) = unsafe { (into.values_mut(), from.values(), out.values()) };
    for ((g, &above), &y) in into.iter_mut().zip(from).zip(out) {
        *g = if y <= 0.0 { 0.0 } else { above };
    }
}

/// Copies `values` into the packed float CPU tensor `t` (a matrix or a vector) of as many elements,
/// with no libtorch operator call (a gradient handed to a backward pass once per update, the parameters
/// after an Adam step).
#[allow(unsafe_code)]
pub(crate) fn copy_into(t: &Tensor, values: &[f32]) {
    let target = Mat::of_any(t);
    let range = values.as_ptr_range();
    let (start, end) = target.span();
    assert!(range.end as usize <= start || end <= range.start as usize, "values copied onto themselves");
    // SAFETY: packed (checked), and apart from `values` (checked).
    let into = unsafe { target.values_mut() };
    assert_eq!(into.len(), values.len(), "{} values into a tensor of {}", values.len(), into.len());
    into.copy_from_slice(values);
}

/// Calls `read` with the elements of the packed float CPU tensors `tensors` (matrices or vectors), read
/// in place: no copy out of libtorch. `read` must not write the tensors' storage through libtorch.
#[allow(unsafe_code)]
pub(crate) fn read_in_place<R, const N: usize>(tensors: [&Tensor; N], read: impl FnOnce([&[f32]; N]) -> R) -> R {
    // SAFETY: packed (checked by `values`); the tensors are borrowed for the whole call, and the slices
    // end with it; `read` writes no storage of theirs (the caller's word).
    read(tensors.map(|t| unsafe { Mat::of_any(t).values() }))
}

/// A float CPU matrix as the kernel reads and writes it: its first element, shape and strides (in
/// elements), taken from a tensor by accessors that go through no libtorch operator. It does not keep
/// the tensor alive: each function here makes its matrices from tensors it holds for its whole call.
#[derive(Debug, Clone, Copy)]
struct Mat {
    ptr: *mut f32,
    rows: usize,
    cols: usize,
    row_stride: isize,
    col_stride: isize,
}

#[allow(unsafe_code)]
impl Mat {
    /// A 2-D float CPU tensor.
    fn of(t: &Tensor) -> Self {
        Self::described(t, Some(2))
    }

    /// A 2-D float CPU tensor, or a 1-D one as one row.
    fn of_any(t: &Tensor) -> Self {
        Self::described(t, None)
    }

    /// A 1-D float CPU tensor as one row.
    fn row(t: &Tensor) -> Self {
        Self::described(t, Some(1))
    }

    /// A 1-D or 2-D float CPU tensor (of `dims` dimensions where given), a vector as one row. Read by
    /// torch-sys's accessors with libtorch's error slot checked once after them all (a failed call
    /// answers -1 or null, which nothing uses before the check): tch's wrappers check it after each and
    /// allocate the shape and strides, which was ~5 % of a 64-wide training run in `perf record`.
    fn described(t: &Tensor, dims: Option<usize>) -> Self {
        let c = t.as_ptr().cast_mut();
        let (mut size, mut stride) = ([0i64; 2], [0i64; 2]);
        // SAFETY: `t` is a live tensor; shape and strides are written only for at most two dimensions,
        // so within the arrays; a call that fails leaves its message in the error slot (checked).
        let (found, kind, device, ptr) = unsafe {
            let found = torch_sys::at_dim(c);
            if found <= 2 {
                torch_sys::at_shape(c, size.as_mut_ptr());
                torch_sys::at_stride(c, stride.as_mut_ptr());
            }
            (found, torch_sys::at_scalar_type(c), torch_sys::at_device(c), torch_sys::at_data_ptr(c))
        };
        check_torch_error("reading a tensor's shape and storage");
        let wanted = match dims {
            Some(1) => "a vector",
            Some(_) => "a matrix",
            None => "a matrix or a vector",
        };
        let fits = dims.map_or(found == 1 || found == 2, |d| d == found);
        assert!(fits, "{wanted}, not a tensor of shape {:?}", t.size());
        assert!(kind == FLOAT && device == CPU, "the kernel takes float CPU tensors, not {:?}", t.kind());
        let (size, stride) = if found == 1 { ([1, size[0]], [size[0], stride[0]]) } else { (size, stride) };
        assert!(stride.iter().all(|&s| s >= 0), "negative strides");
        let [rows, cols] = size.map(|v| v as usize);
        Self { ptr: ptr.cast(), rows, cols, row_stride: stride[0] as isize, col_stride: stride[1] as isize }
    }

    /// The transpose, read in place.
    fn t(self) -> Self {
        Self { rows: self.cols, cols: self.rows, row_stride: self.col_stride, col_stride: self.row_stride, ..self }
    }

    /// Whether it is stored row after row without gaps (the passes' buffers, a layer's bias and
    /// gradients; not a transposed or expanded view).
    fn packed(&self) -> bool {
        (self.col_stride == 1 || self.cols <= 1) && (self.row_stride == self.cols as isize || self.rows <= 1)
    }

    /// The addresses its elements lie between, `[start, end)`.
    fn span(&self) -> (usize, usize) {
        let start = self.ptr as usize;
        if self.rows == 0 || self.cols == 0 {
            return (start, start);
        }
        let last = (self.rows - 1) as isize * self.row_stride + (self.cols - 1) as isize * self.col_stride;
        (start, start + (last as usize + 1) * std::mem::size_of::<f32>())
    }

    /// Whether the two lie in separate memory.
    fn disjoint(&self, other: &Mat) -> bool {
        let ((a0, a1), (b0, b1)) = (self.span(), other.span());
        a1 <= b0 || b1 <= a0
    }

    fn packed_len(&self) -> usize {
        assert!(
            self.packed(),
            "a {}×{} matrix of strides ({}, {}) is not stored row after row",
            self.rows,
            self.cols,
            self.row_stride,
            self.col_stride
        );
        self.rows * self.cols
    }

    /// Its elements in row order.
    ///
    /// # Safety
    /// The tensor it was made from outlives the slice, and nothing writes its storage meanwhile.
    unsafe fn values<'t>(self) -> &'t [f32] {
        let len = self.packed_len();
        // SAFETY: packed, its elements are one run of the tensor's storage (the caller's word for the rest).
        unsafe { std::slice::from_raw_parts(self.ptr, len) }
    }

    /// Its elements in row order, to write.
    ///
    /// # Safety
    /// The tensor it was made from outlives the slice, and nothing else reads or writes its storage
    /// meanwhile.
    unsafe fn values_mut<'t>(self) -> &'t mut [f32] {
        let len = self.packed_len();
        // SAFETY: as in `values`; exclusive by the caller's word.
        unsafe { std::slice::from_raw_parts_mut(self.ptr, len) }
    }
}

/// libtorch's number for float elements (`c10::ScalarType::Float`), and torch-sys's for the CPU device.
const FLOAT: std::ffi::c_int = 6;
const CPU: std::ffi::c_int = -1;

/// Panics with libtorch's message if the accessor calls before it failed.
#[allow(unsafe_code)]
fn check_torch_error(doing: &str) {
    // SAFETY: torch-sys's error slot: null, or a C string this thread now owns (left unfreed on the
    // panic, which ends the update).
    let message = unsafe { torch_sys::get_and_reset_last_err() };
    if !message.is_null() {
        // SAFETY: a NUL-terminated string from libtorch.
        panic!("{doing}: {}", unsafe { std::ffi::CStr::from_ptr(message) }.to_string_lossy());
    }
}

/// `out = a · b + beta · out` by the fixed-order kernel.
#[allow(unsafe_code)]
fn gemm(out: Mat, a: Mat, b: Mat, beta: f32) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    assert!(
        b.rows == k && out.rows == m && out.cols == n,
        "a product of {m}×{k} by {}×{n} into {}×{}",
        b.rows,
        out.rows,
        out.cols
    );
    assert!(out.packed() && out.disjoint(&a) && out.disjoint(&b), "a product written over its operands");
    // SAFETY: each matrix came from a float CPU tensor of the checked shape, so every element its strides
    // address lies within that tensor's storage; `out` is packed, so no two of its elements share memory,
    // and apart from both operands (checked).
    if let Some(orientation) = avx512::takes(m, k, n) {
        // SAFETY: as above; `takes` checked the CPU's AVX-512F.
        unsafe {
            match orientation {
                avx512::Orientation::AsIs => avx512::gemm(a, b, beta, out),
                avx512::Orientation::Transposed => avx512::gemm(b.t(), a.t(), beta, out.t()),
            }
        }
        return;
    }
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.ptr,
            a.row_stride,
            a.col_stride,
            b.ptr,
            b.row_stride,
            b.col_stride,
            beta,
            out.ptr,
            out.row_stride,
            out.col_stride,
        );
    }
}

#[cfg(test)]
mod tests;
