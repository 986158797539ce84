//! Confidence intervals for the campaign's violation rates, so that "within target" is a
//! statistical statement: Clopper-Pearson over draws, and over plant steps with the draws as
//! clusters (the steps of one closed loop are far from independent).

use serde::{Deserialize, Serialize};

/// The two-sided confidence level of every interval here.
pub const CONFIDENCE: f64 = 0.95;

/// A two-sided [`CONFIDENCE`] interval of a proportion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    /// Lower bound (0 when nothing was counted).
    pub lower: f64,
    /// Upper bound.
    pub upper: f64,
}

/// The exact (Clopper-Pearson) interval of a binomial proportion from `successes` of `trials`,
/// generalised to a non-integer count (the effective counts of [`cluster_interval`]). `None`
/// without trials.
pub fn clopper_pearson(successes: f64, trials: f64) -> Option<Interval> {
    if !trials.is_finite() || trials <= 0.0 || !(0.0..=trials).contains(&successes) {
        return None;
    }
    let tail = (1.0 - CONFIDENCE) / 2.0;
    let (k, n) = (successes, trials);
    let lower = match k > 0.0 {
        true => puruspe::invbetai(tail, k, n - k + 1.0),
        false => 0.0,
    };
    let upper = match k < n {
        true => puruspe::invbetai(1.0 - tail, k + 1.0, n - k),
        false => 1.0,
    };
    Some(Interval { lower, upper })
}

/// The interval of the pooled rate `sum violating / sum steps` over clusters
/// `(violating, steps)` (one per draw): the ratio estimator's variance by linearisation over
/// the clusters, turned into an effective sample size that enters [`clopper_pearson`] (Korn
/// and Graubard's interval for clustered samples). Without any violating step the variance is
/// zero and says nothing; the bound is then that of the draws with a violation, which a
/// fraction of steps cannot exceed when the draws have equal step counts. `None` without
/// steps.
pub fn cluster_interval(clusters: &[(usize, usize)]) -> Option<Interval> {
    let n = clusters.len() as f64;
    let steps: f64 = clusters.iter().map(|c| c.1 as f64).sum();
    let violating: f64 = clusters.iter().map(|c| c.0 as f64).sum();
    if steps == 0.0 {
        return None;
    }
    if violating == 0.0 {
        return clopper_pearson(0.0, n);
    }
    let rate = violating / steps;
    let residuals: f64 = clusters
        .iter()
        .map(|&(y, m)| (y as f64 - rate * m as f64).powi(2))
        .sum();
    let variance = match n > 1.0 {
        true => n / (n - 1.0) * residuals / (steps * steps),
        false => f64::INFINITY,
    };
    let effective = match variance > 0.0 {
        true => (rate * (1.0 - rate) / variance).min(steps),
        false => steps,
    };
    clopper_pearson(rate * effective, effective)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() < tol
    }

    /// The exact interval's defining equations, solved independently (bisection on the
    /// binomial cdf: P(X >= k | lower) = P(X <= k | upper) = 0.025): 0, 5 and 10 of 10, 3 of
    /// 1000.
    #[test]
    fn clopper_pearson_matches_the_exact_binomial_interval() {
        let i = clopper_pearson(0.0, 10.0).unwrap();
        assert_eq!(i.lower, 0.0);
        assert!(close(i.upper, 1.0 - 0.025f64.powf(0.1), 1e-10), "{i:?}");
        let i = clopper_pearson(5.0, 10.0).unwrap();
        assert!(close(i.lower, 0.187_086_0, 1e-6) && close(i.upper, 0.812_914_0, 1e-6));
        let i = clopper_pearson(10.0, 10.0).unwrap();
        assert!(close(i.lower, 0.025f64.powf(0.1), 1e-10) && i.upper == 1.0);
        let i = clopper_pearson(3.0, 1000.0).unwrap();
        assert!(close(i.lower, 0.000_619_1, 1e-7) && close(i.upper, 0.008_742_0, 1e-7));
        assert!(clopper_pearson(1.0, 0.0).is_none() && clopper_pearson(3.0, 2.0).is_none());
    }

    /// Draws that violate on all their steps or none are one trial each: the interval is the
    /// draws' Clopper-Pearson interval, however many steps a draw has.
    #[test]
    fn fully_clustered_steps_count_as_one_trial_per_draw() {
        let clusters: Vec<(usize, usize)> = (0..100)
            .map(|i| if i < 20 { (150, 150) } else { (0, 150) })
            .collect();
        let steps = cluster_interval(&clusters).unwrap();
        let draws = clopper_pearson(20.0, 100.0).unwrap();
        assert!(close(steps.lower, draws.lower, 2e-3), "{steps:?} {draws:?}");
        assert!(close(steps.upper, draws.upper, 2e-3), "{steps:?} {draws:?}");
        let none = cluster_interval(&[(0, 150); 100]).unwrap();
        assert_eq!(none, clopper_pearson(0.0, 100.0).unwrap());
        assert!(cluster_interval(&[]).is_none());
    }

    /// Coverage by simulation: draws whose own violation rate varies (a beta-distributed rate
    /// per draw, so steps are correlated within a draw) cover the true mean rate in about 95%
    /// of 400 campaigns of 200 draws; the naive interval that treats every step as
    /// independent covers it far less often.
    #[test]
    fn the_cluster_interval_covers_the_true_rate() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (campaigns, draws, steps, mean) = (400, 200, 100, 0.05);
        let (mut covered, mut naive_covered) = (0, 0);
        for _ in 0..campaigns {
            let clusters: Vec<(usize, usize)> = (0..draws)
                .map(|_| {
                    // rate ~ mean * Exp(1) truncated at 1: strongly varying between draws
                    let u: f64 = rng.random_range(1e-12..1.0);
                    let rate = (-mean * u.ln()).min(1.0);
                    let y = (0..steps).filter(|_| rng.random::<f64>() < rate).count();
                    (y, steps)
                })
                .collect();
            let truth = mean * (1.0 - (-1.0f64 / mean).exp());
            let i = cluster_interval(&clusters).unwrap();
            covered += (i.lower <= truth && truth <= i.upper) as usize;
            let k: usize = clusters.iter().map(|c| c.0).sum();
            let naive = clopper_pearson(k as f64, (draws * steps) as f64).unwrap();
            naive_covered += (naive.lower <= truth && truth <= naive.upper) as usize;
        }
        let coverage = covered as f64 / campaigns as f64;
        let naive = naive_covered as f64 / campaigns as f64;
        assert!((0.91..=0.99).contains(&coverage), "coverage {coverage}");
        assert!(naive < 0.85, "naive coverage {naive}");
    }
}
