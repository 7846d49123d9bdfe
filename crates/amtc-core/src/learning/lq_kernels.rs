//! Small dense kernels of the LQ sweep, on column-major arrays `[[f64; R]; C]` (`m[col][row]`,
//! nalgebra's `ArrayStorage` layout) whose sizes are all known at compile time.
//!
//! Every product is written in axpy form — an output column accumulates whole input columns
//! times a scalar — so the vector lanes run across independent output elements and each
//! element is summed in one fixed order (k = 0, 1, …). That is what lets the compiler use
//! 2-, 4- or 8-wide registers without changing a single bit of the result: the sweep gives
//! the same numbers whichever clone runs (no reduction is ever re-associated).
//!
//! `F` selects the multiply-add: `false` the unfused `a·b + c` with two roundings (what the
//! sweep uses), `true` the fused one ([`f64::mul_add`]; one instruction where the target
//! has FMA, a slow library call where it has not). Fused was measured ≈ 8 % faster in the
//! AVX2 clone — not worth results that depend on the CPU; the switch stays for that
//! measurement.

/// Column-major `R × C` matrix.
pub(crate) type Mat<const R: usize, const C: usize> = [[f64; R]; C];

#[inline(always)]
pub(crate) fn madd<const F: bool>(a: f64, b: f64, c: f64) -> f64 {
    if F {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// `out = init + A·B` (`init` = 0 when `None`), A: R×K, B: K×C. Two output columns at a time
/// so two independent accumulator sets hide the add latency.
#[inline(always)]
pub(crate) fn gemm<const F: bool, const R: usize, const K: usize, const C: usize>(
    a: &Mat<R, K>,
    b: &Mat<K, C>,
    init: Option<&Mat<R, C>>,
    out: &mut Mat<R, C>,
) {
    let mut j = 0;
    while j + 1 < C {
        let (mut c0, mut c1) = match init {
            Some(m) => (m[j], m[j + 1]),
            None => ([0.0; R], [0.0; R]),
        };
        for k in 0..K {
            let (s0, s1) = (b[j][k], b[j + 1][k]);
            let ak = &a[k];
            for i in 0..R {
                c0[i] = madd::<F>(ak[i], s0, c0[i]);
                c1[i] = madd::<F>(ak[i], s1, c1[i]);
            }
        }
        out[j] = c0;
        out[j + 1] = c1;
        j += 2;
    }
    if j < C {
        let mut c0 = match init {
            Some(m) => m[j],
            None => [0.0; R],
        };
        for k in 0..K {
            let s0 = b[j][k];
            let ak = &a[k];
            for i in 0..R {
                c0[i] = madd::<F>(ak[i], s0, c0[i]);
            }
        }
        out[j] = c0;
    }
}

/// `acc += A·x` (A: R×K), in k order.
#[inline(always)]
pub(crate) fn gemv_acc<const F: bool, const R: usize, const K: usize>(
    a: &Mat<R, K>,
    x: &[f64; K],
    acc: &mut [f64; R],
) {
    for k in 0..K {
        let s = x[k];
        let ak = &a[k];
        for i in 0..R {
            acc[i] = madd::<F>(ak[i], s, acc[i]);
        }
    }
}

/// `acc −= A·x` (A: R×K), in k order.
#[inline(always)]
pub(crate) fn gemv_sub<const F: bool, const R: usize, const K: usize>(
    a: &Mat<R, K>,
    x: &[f64; K],
    acc: &mut [f64; R],
) {
    for k in 0..K {
        let s = -x[k];
        let ak = &a[k];
        for i in 0..R {
            acc[i] = madd::<F>(ak[i], s, acc[i]);
        }
    }
}

/// Transpose.
#[inline(always)]
pub(crate) fn transpose<const R: usize, const C: usize>(a: &Mat<R, C>, out: &mut Mat<C, R>) {
    for (j, col) in a.iter().enumerate() {
        for (i, v) in col.iter().enumerate() {
            out[i][j] = *v;
        }
    }
}

/// Lower Cholesky factor of the symmetric `m` (lower triangle read) into `l` (strictly upper
/// part left zero) and the reciprocal pivots into `inv_d`. `Err(j)` at the first pivot that
/// is not `> 0` (NaN included).
#[inline(always)]
pub(crate) fn cholesky<const N: usize>(
    m: &Mat<N, N>,
    l: &mut Mat<N, N>,
    inv_d: &mut [f64; N],
) -> Result<(), usize> {
    *l = [[0.0; N]; N];
    for j in 0..N {
        let mut d = m[j][j];
        for p in 0..j {
            d -= l[p][j] * l[p][j];
        }
        if !(d > 0.0) {
            return Err(j);
        }
        let dj = d.sqrt();
        let inv = 1.0 / dj;
        l[j][j] = dj;
        inv_d[j] = inv;
        for i in j + 1..N {
            let mut v = m[j][i];
            for p in 0..j {
                v -= l[p][i] * l[p][j];
            }
            l[j][i] = v * inv;
        }
    }
    Ok(())
}

/// `true` iff every element is finite (no NaN, no ±∞); branch-free over the slice.
#[inline(always)]
pub(crate) fn all_finite(v: &[f64]) -> bool {
    // x·0 is 0 for finite x and NaN otherwise; a sum of zeros stays 0, any NaN poisons it.
    let mut acc = [0.0f64; 4];
    let mut chunks = v.chunks_exact(4);
    for c in &mut chunks {
        for i in 0..4 {
            acc[i] += c[i] * 0.0;
        }
    }
    let mut tail = 0.0;
    for x in chunks.remainder() {
        tail += x * 0.0;
    }
    (acc[0] + acc[1] + acc[2] + acc[3] + tail) == 0.0
}
