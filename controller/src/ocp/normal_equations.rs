//! Accumulation of the Gauss-Newton normal equations `J^T J` and `J^T rho` from residual rows,
//! batched per control interval so that each Hessian row stays in cache across the batch.

/// Width of the vector kernels: rows of knots are padded to a multiple of it so that every
/// inner loop runs on whole AVX2 registers.
pub(crate) const LANES: usize = 4;

/// `x` rounded up to a multiple of [`LANES`].
#[inline]
pub(crate) fn round_up(x: usize) -> usize {
    x.div_ceil(LANES) * LANES
}

/// `y += a x` on slices whose length is a multiple of [`LANES`].
#[inline]
pub(crate) fn axpy_lanes(y: &mut [f64], a: f64, x: &[f64]) {
    for (y4, x4) in y.chunks_exact_mut(LANES).zip(x.chunks_exact(LANES)) {
        for l in 0..LANES {
            y4[l] += a * x4[l];
        }
    }
}

/// Residual rows of one batch and the running `J^T J` (upper triangle, padded) and `J^T rho`.
#[derive(Clone, Debug)]
pub(crate) struct NormalEquations {
    n: usize,
    stride: usize,
    rows: Vec<f64>,
    resid: Vec<f64>,
    count: usize,
    hess_wide: Vec<f64>,
    /// `J^T rho`.
    pub grad: Vec<f64>,
    /// `J^T J`, row-major `n x n`, valid after [`NormalEquations::finish`].
    pub hess: Vec<f64>,
}

impl NormalEquations {
    /// Buffers for `n` unknowns and batches of up to `batch` rows.
    pub fn new(n: usize, batch: usize) -> Self {
        let stride = round_up(n);
        Self {
            n,
            stride,
            rows: vec![0.0; batch * stride],
            resid: vec![0.0; batch],
            count: 0,
            hess_wide: vec![0.0; stride * stride],
            grad: vec![0.0; n],
            hess: vec![0.0; n * n],
        }
    }

    /// Row stride of padded rows.
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// Clears the sums.
    pub fn reset(&mut self) {
        self.hess_wide.fill(0.0);
        self.grad.fill(0.0);
        self.count = 0;
    }

    /// A zeroed padded row of `width` (a multiple of [`LANES`]) to fill, with residual `rho`.
    pub fn push(&mut self, rho: f64, width: usize) -> &mut [f64] {
        let k = self.count;
        self.resid[k] = rho;
        self.count += 1;
        let row = &mut self.rows[k * self.stride..k * self.stride + width];
        row.fill(0.0);
        row
    }

    /// Adds the batch over the first `active` unknowns and empties it.
    pub fn flush(&mut self, active: usize) {
        let (n, w, m) = (self.stride, round_up(active), self.count);
        let Self {
            rows,
            resid,
            hess_wide,
            grad,
            ..
        } = self;
        for a in 0..active {
            let mut g = 0.0;
            for r in 0..m {
                g += rows[r * n + a] * resid[r];
            }
            grad[a] += g;
            // Upper triangle from the lane block holding the diagonal, one register at a time.
            for b in (a / LANES * LANES..w).step_by(LANES) {
                let mut acc = [0.0; LANES];
                for r in 0..m {
                    let ra = rows[r * n + a];
                    let rb = &rows[r * n + b..r * n + b + LANES];
                    for l in 0..LANES {
                        acc[l] += ra * rb[l];
                    }
                }
                let h = &mut hess_wide[a * n + b..a * n + b + LANES];
                for l in 0..LANES {
                    h[l] += acc[l];
                }
            }
        }
        self.count = 0;
    }

    /// Mirrors the upper triangle into the row-major `hess`.
    pub fn finish(&mut self) {
        let (n, w) = (self.n, self.stride);
        for a in 0..n {
            for b in 0..n {
                let (i, j) = if a <= b { (a, b) } else { (b, a) };
                self.hess[a * n + b] = self.hess_wide[i * w + j];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_sum_to_the_dense_normal_equations() {
        let n = 7;
        let mut ne = NormalEquations::new(n, 5);
        ne.reset();
        let rows: Vec<Vec<f64>> = (0..9)
            .map(|r| {
                (0..n)
                    .map(|c| ((r * 7 + c * 3) % 11) as f64 - 5.0)
                    .collect()
            })
            .collect();
        let rho: Vec<f64> = (0..9).map(|r| r as f64 * 0.5 - 2.0).collect();
        for (batch, active) in [(0..4, n), (4..9, n)] {
            for r in batch {
                let row = ne.push(rho[r], round_up(active));
                row[..n].copy_from_slice(&rows[r]);
            }
            ne.flush(active);
        }
        ne.finish();
        for a in 0..n {
            let g: f64 = (0..9).map(|r| rows[r][a] * rho[r]).sum();
            assert!((ne.grad[a] - g).abs() < 1e-12);
            for b in 0..n {
                let h: f64 = (0..9).map(|r| rows[r][a] * rows[r][b]).sum();
                assert!((ne.hess[a * n + b] - h).abs() < 1e-12);
            }
        }
    }
}
