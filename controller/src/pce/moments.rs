//! Statistical moments from the coefficients: eq. (6), and sampled quantiles of the surrogate.

use super::basis::PolyBasis;
use super::distribution::Distribution;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// eq. (6): `mu'_1 = x~_1 <Psi_1^2>` (index 0 here: `Psi_0 = 1`).
pub fn mean(coeffs: &[f64], norms: &[f64]) -> f64 {
    coeffs[0] * norms[0]
}

/// eq. (6): `mu'_2 = sum_i x~_i^2 <Psi_i^2>`.
pub fn second_moment(coeffs: &[f64], norms: &[f64]) -> f64 {
    coeffs.iter().zip(norms).map(|(c, n)| c * c * n).sum()
}

/// `mu'_2 - mu'_1^2` from eq. (6), clamped at 0.
///
/// Evaluated in the algebraically identical form `sum_{i>0} x~_i^2 <Psi_i^2> +
/// x~_0^2 n_0 (1 - n_0)` (see [`covariance`]) so a large mean does not cancel the variance away.
pub fn variance(coeffs: &[f64], norms: &[f64]) -> f64 {
    covariance(coeffs, coeffs, norms).max(0.0)
}

/// `E[ab] - E[a] E[b]` of two expansions in the same basis (eq. 6 generalised):
/// `sum_i a_i b_i <Psi_i^2> - a_0 b_0 n_0^2`, written without the cancelling `i = 0` term.
pub fn covariance(a: &[f64], b: &[f64], norms: &[f64]) -> f64 {
    assert!(
        a.len() == b.len() && a.len() == norms.len(),
        "lengths differ"
    );
    let tail: f64 = a[1..]
        .iter()
        .zip(&b[1..])
        .zip(&norms[1..])
        .map(|((x, y), n)| x * y * n)
        .sum();
    tail + a[0] * b[0] * norms[0] * (1.0 - norms[0])
}

/// Standard deviation, `sqrt(variance)`.
pub fn std_dev(coeffs: &[f64], norms: &[f64]) -> f64 {
    variance(coeffs, norms).sqrt()
}

/// Two-sided 99% band of a normal variable: `mean +- Z99 * std`.
pub const Z99: f64 = 2.576;

/// `(mean - Z99 std, mean + Z99 std)`.
pub fn band99(mean: f64, std: f64) -> (f64, f64) {
    (mean - Z99 * std, mean + Z99 * std)
}

/// Empirical quantiles (linear interpolation between order statistics) of the surrogate
/// `sum_i coeffs[i] Psi_i(xi)` with `xi_k` drawn from `dists[k]`'s standard variable; a
/// `ChaCha8Rng` seeded with `seed` makes it reproducible. `probs` lie in `[0, 1]`.
pub fn quantiles_by_sampling(
    basis: &PolyBasis,
    coeffs: &[f64],
    dists: &[Distribution],
    samples: usize,
    seed: u64,
    probs: &[f64],
) -> Vec<f64> {
    assert_eq!(dists.len(), basis.dims(), "one distribution per dimension");
    assert!(samples > 0, "need samples");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut xi = vec![0.0; basis.dims()];
    let mut scratch = vec![0.0; basis.scratch_len()];
    let mut psi = vec![0.0; basis.len()];
    let mut values: Vec<f64> = (0..samples)
        .map(|_| {
            for (x, d) in xi.iter_mut().zip(dists) {
                *x = d.sample_standard(&mut rng);
            }
            basis.eval_into(&xi, &mut scratch, &mut psi);
            psi.iter().zip(coeffs).map(|(p, c)| p * c).sum()
        })
        .collect();
    values.sort_by(f64::total_cmp);
    probs
        .iter()
        .map(|p| empirical_quantile(&values, *p))
        .collect()
}

/// Quantile `p` of sorted `values` (Hyndman-Fan type 7).
fn empirical_quantile(values: &[f64], p: f64) -> f64 {
    assert!((0.0..=1.0).contains(&p), "probability {p} outside [0, 1]");
    let h = p * (values.len() - 1) as f64;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(values.len() - 1);
    values[lo] + (h - lo as f64) * (values[hi] - values[lo])
}

#[cfg(test)]
mod tests {
    use super::super::family::askey_basis;
    use super::super::grid::tensor_grid;
    use super::super::maps::projection_map;
    use super::*;
    use nalgebra::DVector;

    /// Projected coefficients of `f` (physical units) on a tensor Gauss grid.
    fn project(
        dists: &[Distribution],
        degree: usize,
        f: impl Fn(&[f64]) -> f64,
    ) -> (PolyBasis, Vec<f64>) {
        let uni: Vec<_> = dists.iter().map(|d| askey_basis(d, degree)).collect();
        let grid = tensor_grid(
            &uni.iter()
                .map(|b| b.gauss_rule(degree + 1))
                .collect::<Vec<_>>(),
        );
        let basis = PolyBasis::total_degree(uni, degree);
        let v = DVector::from_iterator(
            grid.len(),
            grid.points.iter().map(|p| {
                let x: Vec<f64> = p
                    .iter()
                    .zip(dists)
                    .map(|(xi, d)| d.to_physical(*xi))
                    .collect();
                f(&x)
            }),
        );
        let c = projection_map(&basis, &grid) * v;
        (basis, c.as_slice().to_vec())
    }

    #[test]
    fn mean_and_variance_of_polynomials() {
        // x ~ U(1, 3): E[x^2] = 13/3, Var[x^2] = E[x^4] - E[x^2]^2 = 121/5 - 169/9.
        let u = Distribution::Uniform {
            low: 1.0,
            high: 3.0,
        };
        let (b, c) = project(&[u], 2, |x| x[0] * x[0]);
        assert!((mean(&c, b.norms()) - 13.0 / 3.0).abs() < 1e-12);
        assert!((variance(&c, b.norms()) - (121.0 / 5.0 - 169.0 / 9.0)).abs() < 1e-12);
        assert!((second_moment(&c, b.norms()) - 121.0 / 5.0).abs() < 1e-12);

        // y ~ N(2, 0.5^2): x = y^2 + 3 z, z ~ Gamma(2, 1.5): mean 4.25 + 9,
        // var = Var[y^2] + 9 Var[z] = (4 mu^2 s^2 + 2 s^4) + 9 * 2 * 2.25.
        let n = Distribution::Normal {
            mean: 2.0,
            std: 0.5,
        };
        let g = Distribution::Gamma {
            shape: 2.0,
            scale: 1.5,
            loc: 0.0,
        };
        let (b, c) = project(&[n, g], 2, |x| x[0] * x[0] + 3.0 * x[1]);
        assert!((mean(&c, b.norms()) - 13.25).abs() < 1e-12);
        let var = 4.0 * 4.0 * 0.25 + 2.0 * 0.0625 + 40.5;
        assert!((variance(&c, b.norms()) - var).abs() < 1e-11);
        assert!((std_dev(&c, b.norms()) - var.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn covariance_of_correlated_outputs() {
        // a = y, b = y + y^2 with y ~ N(0,1): cov = E[y^2] + E[y^3] = 1.
        let n = Distribution::Normal {
            mean: 0.0,
            std: 1.0,
        };
        let (basis, a) = project(&[n], 2, |x| x[0]);
        let (_, b) = project(&[n], 2, |x| x[0] + x[0] * x[0]);
        assert!((covariance(&a, &b, basis.norms()) - 1.0).abs() < 1e-13);
    }

    #[test]
    fn variance_survives_a_large_mean() {
        let norms = [1.0, 1.0 / 3.0];
        assert!((variance(&[1e9, 3e-4], &norms) - 3e-8).abs() < 1e-20);
        assert_eq!(variance(&[5.0], &[1.0]), 0.0);
    }

    #[test]
    fn band_is_symmetric() {
        assert_eq!(band99(1.0, 2.0), (1.0 - 5.152, 1.0 + 5.152));
    }

    /// x = 2 + 3 xi, xi ~ U(-1,1): quantile p is 2 + 3 (2p - 1). The standard error of a
    /// sampled quantile is sqrt(p(1-p)/n) / density(x): at most 0.021 here (median), so the
    /// tolerance 0.1 is about 5 standard errors.
    #[test]
    fn quantiles_of_linear_uniform_surrogate() {
        let u = Distribution::Uniform {
            low: -1.0,
            high: 1.0,
        };
        let basis = PolyBasis::total_degree(vec![askey_basis(&u, 1)], 1);
        let probs = [0.005, 0.25, 0.5, 0.9, 0.995];
        let q = quantiles_by_sampling(&basis, &[2.0, 3.0], &[u], 20_000, 7, &probs);
        for (p, got) in probs.iter().zip(&q) {
            let want = 2.0 + 3.0 * (2.0 * p - 1.0);
            assert!((got - want).abs() < 0.1, "p={p}: {got} vs {want}");
        }
        let again = quantiles_by_sampling(&basis, &[2.0, 3.0], &[u], 20_000, 7, &probs);
        assert_eq!(q, again);
    }
}
