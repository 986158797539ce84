//! Quasi-random samples of the germ (the standard variables of the uncertain parameters) and the
//! basis at them: the fixed sample set from which a quantile of an expansion is read, cheaply,
//! as often as the expansion changes (the back-offs of the `quantile` chance constraints).
//!
//! The samples are a Halton set shifted by half a cell (for one dimension and `2^k` points:
//! the midpoints of `2^k` equal cells), mapped through each dimension's quantile function, so a
//! `count`-point set resolves a tail probability down to about `1 / count` without the noise of
//! pseudo-random draws.

use super::chaos::Chaos;
use super::distribution::Distribution;
use super::normal::normal_quantile;
use nalgebra::DMatrix;

/// The first primes: the Halton bases of the first dimensions.
const PRIMES: [u32; 16] = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53];

/// The most dimensions [`halton`] serves.
pub const MAX_HALTON_DIMS: usize = PRIMES.len();

/// The radical inverse of `i` in base `b`: its digits mirrored about the point, in `[0, 1)`.
fn radical_inverse(mut i: u64, b: u32) -> f64 {
    let (base, mut scale, mut v) = (b as u64, 1.0 / b as f64, 0.0);
    while i > 0 {
        v += (i % base) as f64 * scale;
        i /= base;
        scale /= b as f64;
    }
    v
}

/// `count` points of the `dims`-dimensional Halton set in the open unit cube, each coordinate
/// shifted by `1 / (2 count)` modulo 1 (so no point lies on a face). At most
/// [`MAX_HALTON_DIMS`] dimensions.
pub fn halton(count: usize, dims: usize) -> Vec<Vec<f64>> {
    assert!(
        dims <= MAX_HALTON_DIMS,
        "at most {MAX_HALTON_DIMS} dimensions"
    );
    let shift = 0.5 / count.max(1) as f64;
    (0..count as u64)
        .map(|i| {
            PRIMES[..dims]
                .iter()
                .map(|&b| {
                    let u = radical_inverse(i, b) + shift;
                    if u >= 1.0 {
                        u - 1.0
                    } else {
                        u
                    }
                })
                .collect()
        })
        .collect()
}

/// The quantile function of `d`'s standard variable at `u` in `(0, 1)`: `2u - 1` (uniform),
/// `Phi^-1(u)` (normal), the inverse regularized incomplete beta and gamma functions.
pub fn standard_quantile(d: &Distribution, u: f64) -> f64 {
    match *d {
        Distribution::Uniform { .. } => 2.0 * u - 1.0,
        Distribution::Normal { .. } => normal_quantile(u),
        Distribution::Beta { alpha, beta, .. } => 2.0 * puruspe::invbetai(u, alpha, beta) - 1.0,
        Distribution::Gamma { shape, .. } => puruspe::invgammp(u, shape),
    }
}

/// `count` quasi-random samples of the standard variables of `dists` ([`halton`] through
/// [`standard_quantile`]).
pub fn germ_samples(dists: &[Distribution], count: usize) -> Vec<Vec<f64>> {
    halton(count, dists.len())
        .into_iter()
        .map(|u| {
            u.iter()
                .zip(dists)
                .map(|(u, d)| standard_quantile(d, *u))
                .collect()
        })
        .collect()
}

/// The basis of an expansion evaluated at fixed germ samples: `psi` is `count x p`, so the
/// expansion with coefficients `c` takes the values `psi c` at the samples.
#[derive(Clone, Debug, PartialEq)]
pub struct GermSamples {
    psi: DMatrix<f64>,
}

impl GermSamples {
    /// `count` [`germ_samples`] of `chaos`'s distributions and its basis at them.
    pub fn new(chaos: &Chaos, count: usize) -> Self {
        let basis = &chaos.basis;
        let points = germ_samples(&chaos.dists, count);
        let mut scratch = vec![0.0; basis.scratch_len()];
        let mut row = vec![0.0; basis.len()];
        let mut psi = DMatrix::zeros(count, basis.len());
        for (m, xi) in points.iter().enumerate() {
            basis.eval_into(xi, &mut scratch, &mut row);
            for (i, v) in row.iter().enumerate() {
                psi[(m, i)] = *v;
            }
        }
        Self { psi }
    }

    /// Samples.
    pub fn len(&self) -> usize {
        self.psi.nrows()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.psi.nrows() == 0
    }

    /// Basis functions.
    pub fn basis_len(&self) -> usize {
        self.psi.ncols()
    }

    /// The expansion with coefficients `coef` at every sample, into `out` (one per sample).
    /// Allocates nothing.
    pub fn values_into(&self, coef: &[f64], out: &mut [f64]) {
        debug_assert_eq!(coef.len(), self.basis_len());
        debug_assert_eq!(out.len(), self.len());
        out.fill(0.0);
        // Column by column: contiguous in nalgebra's column-major storage.
        let columns = self.psi.as_slice().chunks_exact(self.len());
        for (c, column) in coef.iter().zip(columns) {
            for (o, p) in out.iter_mut().zip(column) {
                *o += p * c;
            }
        }
    }

    /// The basis value `Psi_i` at sample `m`.
    pub fn psi(&self, m: usize, i: usize) -> f64 {
        self.psi[(m, i)]
    }
}

/// The most order statistics from either end that [`sample_quantile`] keeps on the stack
/// instead of selecting over the whole set.
const TAIL: usize = 64;

/// An empirical quantile of values at samples: the value, and the two samples whose values it
/// interpolates (`value = (1 - weight) v[lower] + weight v[upper]`), so that its derivative is
/// theirs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampleQuantile {
    /// The quantile.
    pub value: f64,
    /// The sample of the lower order statistic.
    pub lower: usize,
    /// The sample of the next one (`lower` again at an exact order statistic).
    pub upper: usize,
    /// The interpolation weight of `upper`, in `[0, 1)`.
    pub weight: f64,
}

/// The empirical `p`-quantile of `values` (Hyndman-Fan type 7, as
/// [`super::moments::quantiles_by_sampling`]) and the samples it interpolates, without sorting
/// or allocating: a tail quantile (within 64 order statistics of either end, as a chance
/// constraint's) from one pass that keeps that tail on the stack, any other by selection over
/// `order` (scratch of `values.len()` indices). `p` in `[0, 1]`; `None` for no values or a NaN
/// among them.
pub fn sample_quantile(values: &[f64], order: &mut [usize], p: f64) -> Option<SampleQuantile> {
    let n = values.len();
    if n == 0 || values.iter().any(|v| v.is_nan()) {
        return None;
    }
    let h = p.clamp(0.0, 1.0) * (n - 1) as f64;
    let lo = (h.floor() as usize).min(n - 1);
    let hi = (lo + 1).min(n - 1);
    let (lower, upper) = if n - lo < TAIL {
        // The upper tail: order statistics lo and hi counted from the top.
        let top = tail(values, n - lo, |a, b| a > b);
        (top[n - 1 - lo], top[n - 1 - hi])
    } else if hi + 1 < TAIL {
        let bottom = tail(values, hi + 1, |a, b| a < b);
        (bottom[lo], bottom[hi])
    } else {
        let order = &mut order[..n];
        for (k, o) in order.iter_mut().enumerate() {
            *o = k;
        }
        let by_value = |a: &usize, b: &usize| values[*a].total_cmp(&values[*b]);
        let (_, at, above) = order.select_nth_unstable_by(lo, by_value);
        // The next order statistic is the smallest value above the selected one.
        let next = above.iter().copied().min_by(by_value).unwrap_or(*at);
        (*at, next)
    };
    let weight = if hi == lo { 0.0 } else { h - lo as f64 };
    let value = values[lower] + weight * (values[upper] - values[lower]);
    Some(SampleQuantile {
        value,
        lower,
        upper,
        weight,
    })
}

/// The indices of the `k` (at most [`TAIL`]) values of `values` that come first under
/// `before` (`>`: the largest), in that order, by insertion in one pass.
fn tail(values: &[f64], k: usize, before: impl Fn(f64, f64) -> bool) -> [usize; TAIL] {
    let mut kept = [0usize; TAIL];
    let mut len = 0;
    for (m, &v) in values.iter().enumerate() {
        if len == k && !before(v, values[kept[k - 1]]) {
            continue;
        }
        let mut i = len.min(k - 1);
        while i > 0 && before(v, values[kept[i - 1]]) {
            kept[i] = kept[i - 1];
            i -= 1;
        }
        kept[i] = m;
        len = (len + 1).min(k);
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::super::chaos::BasisKind;
    use super::super::maps::Method;
    use super::super::moments::quantiles_by_sampling;
    use super::*;

    #[test]
    fn the_one_dimensional_set_of_a_power_of_two_is_the_cell_midpoints() {
        let mut u: Vec<f64> = halton(8, 1).into_iter().map(|p| p[0]).collect();
        u.sort_by(f64::total_cmp);
        for (k, v) in u.iter().enumerate() {
            assert!((v - (k as f64 + 0.5) / 8.0).abs() < 1e-15, "{u:?}");
        }
    }

    #[test]
    fn halton_points_fill_every_cell_of_a_two_dimensional_grid_evenly() {
        // 6^2 = 36 cells, 36 * 20 points: each cell gets 20 up to the low discrepancy.
        let pts = halton(720, 2);
        let mut counts = [0usize; 36];
        for p in &pts {
            assert!(p.iter().all(|u| *u > 0.0 && *u < 1.0));
            let (a, b) = ((p[0] * 6.0) as usize, (p[1] * 6.0) as usize);
            counts[a * 6 + b] += 1;
        }
        assert!(counts.iter().all(|c| (17..=23).contains(c)), "{counts:?}");
    }

    #[test]
    fn quantile_functions_invert_the_distribution_functions() {
        let beta = Distribution::Beta {
            alpha: 2.0,
            beta: 5.0,
            low: 0.0,
            high: 1.0,
        };
        let gamma = Distribution::Gamma {
            shape: 3.0,
            scale: 1.0,
            loc: 0.0,
        };
        let normal = Distribution::Normal {
            mean: 0.0,
            std: 1.0,
        };
        for u in [0.01, 0.2, 0.5, 0.9, 0.999] {
            // Beta: I_t(2, 5) at t = (1 + xi) / 2; gamma: P(3, x); normal: Phi.
            let t = 0.5 * (1.0 + standard_quantile(&beta, u));
            assert!((puruspe::betai(2.0, 5.0, t) - u).abs() < 1e-10);
            let x = standard_quantile(&gamma, u);
            assert!((puruspe::gammp(3.0, x) - u).abs() < 1e-10);
            let z = standard_quantile(&normal, u);
            assert!((super::super::normal::normal_cdf(z) - u).abs() < 1e-12);
        }
    }

    #[test]
    fn tail_and_middle_selection_agree_with_sorting() {
        for n in [1usize, 2, 5, 63, 64, 65, 256, 1000] {
            let values: Vec<f64> = (0..n)
                .map(|k| ((k * 7919) % 1009) as f64 * 0.5 - 17.0)
                .collect();
            let mut sorted = values.clone();
            sorted.sort_by(f64::total_cmp);
            for p in [
                0.0, 0.001, 0.01, 0.05, 0.1, 0.3, 0.5, 0.8, 0.95, 0.99, 0.999, 1.0,
            ] {
                let h = p * (n - 1) as f64;
                let lo = h.floor() as usize;
                let hi = (lo + 1).min(n - 1);
                let want = sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo]);
                let mut order = vec![0; n];
                let q = sample_quantile(&values, &mut order, p).unwrap();
                assert!(
                    (q.value - want).abs() < 1e-9,
                    "n {n}, p {p}: {} vs {want}",
                    q.value
                );
                // The samples it names interpolate to it.
                let (a, b) = (values[q.lower], values[q.upper]);
                assert_eq!(a, sorted[lo]);
                assert!((a + q.weight * (b - a) - q.value).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn no_values_or_a_nan_give_no_quantile() {
        assert_eq!(sample_quantile(&[], &mut [], 0.5), None);
        assert_eq!(sample_quantile(&[1.0, f64::NAN], &mut [0; 2], 0.5), None);
        let one = sample_quantile(&[3.0], &mut [0], 0.9).unwrap();
        assert_eq!((one.value, one.lower, one.upper), (3.0, 0, 0));
    }

    /// The quasi-random quantile of a skewed two-dimensional expansion agrees with a 200 000-draw
    /// Monte Carlo quantile of the same surrogate, and with 1024 samples lies within the Monte
    /// Carlo's own noise of it.
    #[test]
    fn sampled_quantiles_of_an_expansion_match_monte_carlo() {
        let dists = [
            Distribution::Uniform {
                low: 0.5,
                high: 1.5,
            },
            Distribution::Normal {
                mean: 0.0,
                std: 0.3,
            },
        ];
        let chaos = Chaos::new(&dists, &[BasisKind::Askey; 2], 3, 4, Method::Projection).unwrap();
        // Coefficients of x = exp(w0) + w1 w0^2, projected on the grid.
        let values: Vec<f64> = (0..chaos.nodes())
            .map(|j| {
                let w = chaos.physical_point(j);
                w[0].exp() + w[1] * w[0] * w[0]
            })
            .collect();
        let mut coef = vec![0.0; chaos.len()];
        chaos.coefficients_into(&values, &mut coef);
        let germ = GermSamples::new(&chaos, 1024);
        let mut at = vec![0.0; germ.len()];
        germ.values_into(&coef, &mut at);
        let probs = [0.05, 0.5, 0.9, 0.99];
        let mc = quantiles_by_sampling(&chaos.basis, &coef, &dists, 200_000, 7, &probs);
        let mut order = vec![0; at.len()];
        for (p, q) in probs.iter().zip(&mc) {
            let got = sample_quantile(&at, &mut order, *p).unwrap().value;
            assert!(
                (got - q).abs() < 0.02 * q.abs().max(1.0),
                "p {p}: {got} vs {q}"
            );
        }
    }
}
