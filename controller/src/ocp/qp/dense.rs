//! The small dense linear algebra of the QP solvers: row-major `n x n` matrices of a few dozen
//! rows, factorised in place, nothing allocated.
//!
//! Two Cholesky factorisations live here, and they differ on purpose: the box QP's
//! ([`cholesky_solve_serial`]) sums serially and divides by each pivot; the dense interior
//! point's ([`cholesky_lower`], [`cholesky_lower_solve`]) sums with four partial sums ([`dot`]:
//! a serial sum is latency-bound) and multiplies by the inverse diagonal, which its two solves
//! per iteration reuse. Their results differ in the last bits, and the pinned campaign figures
//! (the closed loops' costs, byte for byte) rest on each one's rounding, so neither replaces the
//! other without moving those figures.

/// In-place Cholesky factorisation of the `m x m` row-major `a` and solve of `a x = b`, with
/// serial sums and divisions by the diagonal; `None` unless `a` is positive definite (a pivot
/// below `1e-14` of its entry). The box QP's factorisation.
pub(crate) fn cholesky_solve_serial(a: &mut [f64], b: &mut [f64], m: usize) -> Option<()> {
    for j in 0..m {
        let mut diag = a[j * m + j];
        for k in 0..j {
            diag -= a[j * m + k] * a[j * m + k];
        }
        if diag.is_nan() || diag <= 1e-14 * (1.0 + a[j * m + j].abs()) {
            return None;
        }
        let l = diag.sqrt();
        a[j * m + j] = l;
        for i in j + 1..m {
            let mut v = a[i * m + j];
            for k in 0..j {
                v -= a[i * m + k] * a[j * m + k];
            }
            a[i * m + j] = v / l;
        }
    }
    for i in 0..m {
        let mut v = b[i];
        for k in 0..i {
            v -= a[i * m + k] * b[k];
        }
        b[i] = v / a[i * m + i];
    }
    for i in (0..m).rev() {
        let mut v = b[i];
        for k in i + 1..m {
            v -= a[k * m + i] * b[k];
        }
        b[i] = v / a[i * m + i];
    }
    Some(())
}

/// `a^T b` on the shorter length, with four partial sums (a serial sum is latency-bound).
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let len = a.len().min(b.len());
    let (a, b) = (&a[..len], &b[..len]);
    let mut acc = [0.0; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    let tail: f64 = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// The Euclidean norm (through [`dot`]).
pub(crate) fn norm2(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

/// The largest magnitude.
pub(crate) fn norm_inf(a: &[f64]) -> f64 {
    a.iter().fold(0.0, |m, v| m.max(v.abs()))
}

/// `y += a x` on `x`'s length.
pub(crate) fn axpy(a: f64, x: &[f64], y: &mut [f64]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += a * x;
    }
}

/// `K += c v v^T` on the lower triangle of the leading `len x len` block (`K` is `n x n`,
/// row-major), `len = v.len()`.
pub(crate) fn rank_one_lower(k: &mut [f64], n: usize, c: f64, v: &[f64]) {
    for (i, vi) in v.iter().enumerate() {
        let cv = c * vi;
        for (kk, vj) in k[i * n..i * n + i + 1].iter_mut().zip(v) {
            *kk += cv * vj;
        }
    }
}

/// In-place Cholesky factor `L` of the lower triangle of `k` (`n x n`, row-major) and the
/// inverse of its diagonal; `None` unless positive definite.
pub(crate) fn cholesky_lower(k: &mut [f64], n: usize, inv: &mut [f64]) -> Option<()> {
    for j in 0..n {
        let row_j = &k[j * n..j * n + j];
        let d = k[j * n + j] - dot(row_j, row_j);
        if !(d > 0.0 && d.is_finite()) {
            return None;
        }
        let d = d.sqrt();
        k[j * n + j] = d;
        inv[j] = 1.0 / d;
        for i in j + 1..n {
            let (head, tail) = k.split_at_mut(i * n);
            let v = tail[j] - dot(&tail[..j], &head[j * n..j * n + j]);
            tail[j] = v * inv[j];
        }
    }
    Some(())
}

/// Solves `L L^T x = b` in place (`inv`: the inverse diagonal of `L`).
pub(crate) fn cholesky_lower_solve(l: &[f64], inv: &[f64], n: usize, b: &mut [f64]) {
    for i in 0..n {
        b[i] = (b[i] - dot(&l[i * n..i * n + i], &b[..i])) * inv[i];
    }
    // L^T x = y by columns of L^T, that is rows of L (contiguous).
    for i in (0..n).rev() {
        b[i] *= inv[i];
        let (head, tail) = b.split_at_mut(i);
        axpy(-tail[0], &l[i * n..i * n + i], head);
    }
}
