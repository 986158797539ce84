//! Online Bayesian estimation of the uncertain parameter: a posterior kept on a fixed grid of the
//! standard variable, updated from every measured state.
//!
//! # The likelihood
//! Each grid point `xi_i` is a hypothesis "the parameter is `x(xi_i)`" and carries its own
//! Kalman filter of the state (a bank of filters, one per hypothesis; Rao-Blackwellised: the
//! parameter is integrated on the grid, the state by the filter). Between two measurements the
//! filter of hypothesis `i` predicts with the model itself, `x^- = RK4(x_i, u, p_i)` under the
//! torque actually applied over the interval, its covariance by the step's exact sensitivity
//! `Phi`: `P^- = Phi P Phi^T + Q h` (process noise of spectral density `Q`). The new measurement
//! `y = x + v`, `v ~ N(0, R)`, has the predictive density `N(y; x^-, P^- + R)`: that is the
//! likelihood of hypothesis `i` ([`innovation_log_likelihood`]), and the filter then corrects its
//! state. With a vanishing measurement noise this is exactly "the model's prediction from the
//! previous measured state"; with noise it is the proper predictive density (the previous state is
//! itself uncertain), and for a linear-Gaussian model the grid posterior is the exact posterior up
//! to the grid's quadrature (tested against an augmented-state Kalman filter).
//!
//! # Model, not the gPC surrogate
//! The one-step prediction uses the RK4 model on the grid, not the gPC surrogate of the OCP.
//! The surrogate is built on `q = 5` nodes for the *current* posterior; at the grid points far
//! out in its tails (where the likelihood must say "unlikely" reliably) a degree-3 polynomial
//! extrapolates, and its error is of the order of the effect being measured (a change of the rest
//! angle changes one 10 ms step's speed by ~1e-2 rad/s per rad). The model costs one vectorised
//! RK4 step with sensitivities per pack of four grid points per sample (64 packs for 256 points),
//! a fraction of the OCP's 5 nodes x 200 steps, so accuracy costs little here (see the benchmark
//! in the README).
//!
//! # Safeguards
//! - Forgetting: before each update, `log pi <- (1 - gamma) log pi + gamma log prior`.
//! - A floor on the width: whenever the posterior standard deviation falls below `min_std`, the
//!   posterior is tempered towards the prior, `log pi <- log prior + beta (log pi - log prior)`,
//!   `beta` chosen so that the width is back at the floor. A mismatched model cannot make the
//!   posterior collapse onto one grid point.
//! - [`GridPosterior::reset`] returns to the prior (a reference restart, a plant restart).
//!
//! Everything is sized by [`GridPosterior::new`]; [`GridPosterior::observe`] allocates nothing.
//! One uncertain parameter (a 1-D grid) is implemented; the type keeps the parameter index and
//! distribution so that a tensor grid can extend it.

use crate::model::lanes::{build, Lanes, ParamLanes, LANES};
use crate::model::Model;
use crate::pce::{Distribution, PceError};
use crate::propagate::{rk4_tangent_step, Input, Tangent};
use serde::Serialize;

/// Gaussian noise of the measurement and of the process.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseModel<const NX: usize> {
    /// Standard deviation of the measurement noise of each state.
    pub measurement_std: [f64; NX],
    /// Standard deviation of the process noise of each state per square-root second (its
    /// variance over a step of `h` seconds is `std^2 h`).
    pub process_std: [f64; NX],
}

/// Why a [`GridPosterior`] cannot be built; the message names the setting.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EstimateError {
    /// The prior is not a valid distribution.
    #[error(transparent)]
    Prior(#[from] PceError),
    /// Too few grid points.
    #[error("grid_points must be at least 8, got {0}")]
    GridPoints(usize),
    /// The estimated parameter is not in the parameter vector.
    #[error("parameter index {0} out of range")]
    Index(usize),
    /// A noise standard deviation (measurement ones first, then process ones) is negative or
    /// not finite.
    #[error("noise standard deviation {what} must be >= 0, got {value}")]
    Noise {
        /// Its position.
        what: usize,
        /// Its value.
        value: f64,
    },
    /// The posterior's floor on the standard deviation is negative or not finite.
    #[error("min_std must be >= 0, got {0}")]
    MinStd(f64),
    /// The forgetting factor is outside `[0, 1)`.
    #[error("forgetting must lie in [0, 1), got {0}")]
    Forgetting(f64),
    /// A step bound is not positive.
    #[error("max_step and max_gap must be > 0")]
    Steps,
}

/// Settings of a [`GridPosterior`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EstimatorSettings<const NX: usize> {
    /// Grid points over the standard variable's support (midpoint cells).
    pub grid_points: usize,
    /// The noise model.
    pub noise: NoiseModel<NX>,
    /// Smallest posterior standard deviation of the parameter, in its physical units.
    pub min_std: f64,
    /// Forgetting factor `gamma` in `[0, 1)` per update (0: none).
    pub forgetting: f64,
    /// Longest RK4 step of a prediction, seconds.
    pub max_step: f64,
    /// A gap between measurements longer than this restarts the state filters (the posterior
    /// is kept), seconds.
    pub max_gap: f64,
}

/// The published estimate of the parameter, in physical units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Estimate {
    /// Posterior mean.
    pub mean: f64,
    /// Lower end of the central 99% credible interval (0.5% quantile).
    pub low99: f64,
    /// Upper end (99.5% quantile).
    pub high99: f64,
    /// Posterior standard deviation.
    pub std: f64,
    /// Effective sample size of the grid weights, `1 / sum w_i^2` (the grid size for a flat
    /// posterior, 1 for a point mass).
    pub ess: f64,
}

/// Floor of a log weight: keeps `log prior` finite where the prior density vanishes.
const LOG_FLOOR: f64 = -700.0;

/// A grid posterior over one uncertain parameter with a Kalman filter of the state per grid
/// point (see the module docs).
pub struct GridPosterior<M, const NX: usize, const NU: usize = 1> {
    model: M,
    /// The model's inputs (`NU`), which only the methods use.
    inputs: std::marker::PhantomData<[(); NU]>,
    dist: Distribution,
    index: usize,
    settings: EstimatorSettings<NX>,
    /// Standard-variable grid (cell midpoints).
    xi: Vec<f64>,
    log_prior: Vec<f64>,
    log_post: Vec<f64>,
    /// Normalised posterior weights.
    weights: Vec<f64>,
    /// Parameter vectors of the grid points in packs of [`LANES`].
    packs: Vec<ParamLanes>,
    mean: Vec<[f64; NX]>,
    cov: Vec<[[f64; NX]; NX]>,
    /// Time of the last measurement; `None` before the first (or after a reset).
    last: Option<f64>,
    /// Scale of the standard variable: physical = offset + scale xi.
    scale: f64,
    updates: u64,
}

/// The grid's range of the standard variable: the support, with infinite tails cut where the
/// standard density is negligible (normal: +-8; gamma: 12 standard deviations past the mean).
fn grid_range(dist: &Distribution) -> (f64, f64) {
    match *dist {
        Distribution::Normal { .. } => (-8.0, 8.0),
        Distribution::Gamma { shape, .. } => (0.0, shape + 12.0 * shape.sqrt() + 12.0),
        _ => dist.standard_support(),
    }
}

/// The log predictive density of a measurement, up to a constant: `-(e^T S^-1 e + ln det S) / 2`
/// with the innovation `e = y - x^-` and `S = P^- + R`; also the Kalman correction of `(x, p)`.
/// Returns `None` if `S` is not positive definite.
pub fn innovation_log_likelihood<const NX: usize>(
    x: &mut [f64; NX],
    p: &mut [[f64; NX]; NX],
    y: &[f64; NX],
    r: &[f64; NX],
) -> Option<f64> {
    // S = P + R and its Cholesky factor L (lower).
    let mut l = [[0.0; NX]; NX];
    for i in 0..NX {
        for j in 0..=i {
            let mut s = p[i][j] + if i == j { r[i] } else { 0.0 };
            for k in 0..j {
                s -= l[i][k] * l[j][k];
            }
            if i == j {
                if s.is_nan() || s <= 0.0 {
                    return None;
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    let solve = |b: &[f64; NX]| -> [f64; NX] {
        let mut z = *b;
        for i in 0..NX {
            for k in 0..i {
                z[i] -= l[i][k] * z[k];
            }
            z[i] /= l[i][i];
        }
        for i in (0..NX).rev() {
            for k in i + 1..NX {
                z[i] -= l[k][i] * z[k];
            }
            z[i] /= l[i][i];
        }
        z
    };
    let e: [f64; NX] = build(|i| y[i] - x[i]);
    let s_inv_e = solve(&e);
    let mut maha = 0.0;
    let mut log_det = 0.0;
    for i in 0..NX {
        maha += e[i] * s_inv_e[i];
        log_det += 2.0 * l[i][i].ln();
    }
    // M = S^-1 P (column by column), K = M^T: x += P S^-1 e, P -= P S^-1 P.
    let mut m = [[0.0; NX]; NX];
    for c in 0..NX {
        let col: [f64; NX] = build(|i| p[i][c]);
        let v = solve(&col);
        for i in 0..NX {
            m[i][c] = v[i];
        }
    }
    let p_old = *p;
    for i in 0..NX {
        for k in 0..NX {
            x[i] += p_old[i][k] * s_inv_e[k];
        }
    }
    for i in 0..NX {
        for j in 0..NX {
            let mut v = p_old[i][j];
            for k in 0..NX {
                v -= p_old[i][k] * m[k][j];
            }
            p[i][j] = v;
        }
    }
    for i in 0..NX {
        for j in 0..i {
            let v = 0.5 * (p[i][j] + p[j][i]);
            p[i][j] = v;
            p[j][i] = v;
        }
    }
    Some(-0.5 * (maha + log_det))
}

impl<M: Model<NX, NU>, const NX: usize, const NU: usize> GridPosterior<M, NX, NU> {
    /// A posterior at the prior `dist` over parameter `index` of the model's parameter vector,
    /// the other parameters at `nominal`. Every buffer is sized here.
    pub fn new(
        model: M,
        nominal: &[f64],
        index: usize,
        dist: Distribution,
        settings: EstimatorSettings<NX>,
    ) -> Result<Self, EstimateError> {
        dist.validate()?;
        let s = &settings;
        if s.grid_points < 8 {
            return Err(EstimateError::GridPoints(s.grid_points));
        }
        if index >= nominal.len() {
            return Err(EstimateError::Index(index));
        }
        for (what, v) in s
            .noise
            .measurement_std
            .iter()
            .chain(&s.noise.process_std)
            .enumerate()
        {
            if !(v.is_finite() && *v >= 0.0) {
                return Err(EstimateError::Noise { what, value: *v });
            }
        }
        if !(s.min_std.is_finite() && s.min_std >= 0.0) {
            return Err(EstimateError::MinStd(s.min_std));
        }
        if !(0.0..1.0).contains(&s.forgetting) {
            return Err(EstimateError::Forgetting(s.forgetting));
        }
        if !(s.max_step > 0.0 && s.max_gap > 0.0) {
            return Err(EstimateError::Steps);
        }
        let (lo, hi) = grid_range(&dist);
        let g = s.grid_points;
        let cell = (hi - lo) / g as f64;
        let xi: Vec<f64> = (0..g).map(|i| lo + (i as f64 + 0.5) * cell).collect();
        let log_prior: Vec<f64> = xi
            .iter()
            .map(|&x| {
                let w = dist.standard_pdf(x) * cell;
                if w > 0.0 && w.is_finite() {
                    w.ln().max(LOG_FLOOR)
                } else {
                    LOG_FLOOR
                }
            })
            .collect();
        let vectors: Vec<Vec<f64>> = xi
            .iter()
            .map(|&x| {
                let mut p = nominal.to_vec();
                p[index] = dist.to_physical(x);
                model.prepare(&mut p);
                p
            })
            .collect();
        let scale = dist.to_physical(1.0) - dist.to_physical(0.0);
        let mut out = Self {
            model,
            inputs: std::marker::PhantomData,
            dist,
            index,
            settings,
            log_post: log_prior.clone(),
            weights: vec![0.0; g],
            packs: ParamLanes::pack_all(&vectors),
            mean: vec![[0.0; NX]; g],
            cov: vec![[[0.0; NX]; NX]; g],
            xi,
            log_prior,
            last: None,
            scale,
            updates: 0,
        };
        out.normalise();
        Ok(out)
    }

    /// Back to the prior; the next measurement restarts the state filters.
    pub fn reset(&mut self) {
        self.log_post.copy_from_slice(&self.log_prior);
        self.normalise();
        self.last = None;
        self.updates = 0;
    }

    /// Every filter at the measurement `y` with the measurement covariance.
    fn restart_filters(&mut self, y: &[f64; NX]) {
        let r = self.settings.noise.measurement_std;
        let p0: [[f64; NX]; NX] = build(|i| build(|j| if i == j { r[i] * r[i] } else { 0.0 }));
        self.mean.fill(*y);
        self.cov.fill(p0);
    }

    /// Takes the measurement `y` at time `t`, the torque `input` having acted since the previous
    /// measurement. The first measurement (or one after a reset, a gap longer than `max_gap`, or
    /// a clock that went backwards) only starts the state filters. Returns whether the posterior
    /// was updated. Allocates nothing.
    pub fn observe<I: Input<NU>>(&mut self, t: f64, y: [f64; NX], input: &I) -> bool {
        if !(t.is_finite() && y.iter().all(|v| v.is_finite())) {
            return false;
        }
        let Some(t0) = self.last else {
            self.restart_filters(&y);
            self.last = Some(t);
            return false;
        };
        let dt = t - t0;
        if dt.is_nan() || dt <= 0.0 || dt > self.settings.max_gap {
            self.restart_filters(&y);
            self.last = Some(t);
            return false;
        }
        self.last = Some(t);
        // The relative slack keeps a sample period equal to max_step (up to rounding) one step.
        let steps = ((dt / self.settings.max_step * (1.0 - 1e-9)).ceil() as usize).clamp(1, 10_000);
        let h = dt / steps as f64;
        let noise = self.settings.noise;
        let q: [f64; NX] = build(|i| noise.process_std[i] * noise.process_std[i] * h);
        let r: [f64; NX] = build(|i| noise.measurement_std[i] * noise.measurement_std[i]);
        let gamma = self.settings.forgetting;
        let Self {
            model,
            packs,
            mean,
            cov,
            log_post,
            log_prior,
            ..
        } = self;
        for (c, pack) in packs.iter().enumerate() {
            let (base, used) = (c * LANES, pack.used());
            let mut x: [Lanes; NX] =
                build(|s| Lanes::new(build(|l| mean[base + l.min(used - 1)][s])));
            let mut p: [[Lanes; NX]; NX] =
                build(|i| build(|j| Lanes::new(build(|l| cov[base + l.min(used - 1)][i][j]))));
            for k in 0..steps {
                let s = t0 + k as f64 * h;
                let u = [input.value(s), input.value(s + 0.5 * h), input.value(s + h)];
                let st: Tangent<Lanes, NX, 0> =
                    rk4_tangent_step(&*model, &Tangent::start(x), pack, h, u, [[]; 3]);
                x = st.x;
                // P <- Phi P Phi^T + Q h.
                let phi = st.dx;
                let fp: [[Lanes; NX]; NX] = build(|i| {
                    build(|j| {
                        let mut v = phi[i][0] * p[0][j];
                        for l in 1..NX {
                            v = v + phi[i][l] * p[l][j];
                        }
                        v
                    })
                });
                p = build(|i| {
                    build(|j| {
                        let mut v = fp[i][0] * phi[j][0];
                        for l in 1..NX {
                            v = v + fp[i][l] * phi[j][l];
                        }
                        if i == j {
                            v + q[i]
                        } else {
                            v
                        }
                    })
                });
            }
            for l in 0..used {
                let j = base + l;
                let mut xj: [f64; NX] = build(|s| x[s].lane(l));
                let mut pj: [[f64; NX]; NX] = build(|a| build(|b| p[a][b].lane(l)));
                let ll = innovation_log_likelihood(&mut xj, &mut pj, &y, &r);
                let ll = match ll {
                    Some(v) if v.is_finite() && xj.iter().all(|v| v.is_finite()) => {
                        mean[j] = xj;
                        cov[j] = pj;
                        v
                    }
                    // A filter that broke down: its hypothesis is as unlikely as can be; it
                    // restarts at the measurement.
                    _ => {
                        mean[j] = y;
                        cov[j] = build(|a| build(|b| if a == b { r[a] } else { 0.0 }));
                        LOG_FLOOR
                    }
                };
                let prior_part = if gamma > 0.0 {
                    (1.0 - gamma) * log_post[j] + gamma * log_prior[j]
                } else {
                    log_post[j]
                };
                log_post[j] = prior_part + ll;
            }
        }
        self.normalise();
        self.apply_floor();
        self.updates += 1;
        true
    }

    /// Weights from `log_post` (shifted so that its maximum is 0, which keeps it bounded).
    fn normalise(&mut self) {
        let max = self
            .log_post
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        let max = if max.is_finite() { max } else { 0.0 };
        let mut total = 0.0;
        for (lp, w) in self.log_post.iter_mut().zip(self.weights.iter_mut()) {
            *lp = (*lp - max).max(2.0 * LOG_FLOOR);
            *w = lp.exp();
            total += *w;
        }
        let inv = 1.0 / total;
        self.weights.iter_mut().for_each(|w| *w *= inv);
    }

    /// Mean and standard deviation of the standard variable.
    fn moments(&self) -> (f64, f64) {
        let mut m = 0.0;
        for (w, x) in self.weights.iter().zip(&self.xi) {
            m += w * x;
        }
        let mut v = 0.0;
        for (w, x) in self.weights.iter().zip(&self.xi) {
            v += w * (x - m) * (x - m);
        }
        (m, v.max(0.0).sqrt())
    }

    /// The width floor: temper towards the prior until the standard deviation is back at
    /// `min_std` (a few fixed-point steps of `beta <- beta (std / floor)^2`, exact for a
    /// Gaussian likelihood under a flat prior).
    fn apply_floor(&mut self) {
        let floor = self.settings.min_std / self.scale;
        if floor.is_nan() || floor <= 0.0 {
            return;
        }
        let (_, std0) = self.moments();
        if std0 >= floor {
            return;
        }
        // log pi_beta = log prior + beta (log pi - log prior); keep log pi - log prior in
        // log_post while searching.
        for (lp, pr) in self.log_post.iter_mut().zip(&self.log_prior) {
            *lp -= pr;
        }
        let mut beta = 1.0f64;
        let mut std = std0;
        for _ in 0..4 {
            let ratio = (std.max(1e-12) / floor).powi(2);
            beta = (beta * ratio).clamp(1e-9, 1.0);
            let max = self
                .log_post
                .iter()
                .zip(&self.log_prior)
                .map(|(d, pr)| pr + beta * d)
                .fold(f64::NEG_INFINITY, f64::max);
            let mut total = 0.0;
            for ((d, pr), w) in self
                .log_post
                .iter()
                .zip(&self.log_prior)
                .zip(self.weights.iter_mut())
            {
                *w = (pr + beta * d - max).exp();
                total += *w;
            }
            self.weights.iter_mut().for_each(|w| *w /= total);
            std = self.moments().1;
            if std >= 0.98 * floor {
                break;
            }
        }
        for (lp, pr) in self.log_post.iter_mut().zip(&self.log_prior) {
            *lp = pr + beta * *lp;
        }
        self.normalise();
    }

    /// The standard-variable quantile `q` of the posterior (mass spread evenly over each cell).
    fn quantile(&self, q: f64) -> f64 {
        let g = self.xi.len();
        let cell = if g > 1 { self.xi[1] - self.xi[0] } else { 1.0 };
        let mut acc = 0.0;
        for (i, w) in self.weights.iter().enumerate() {
            if acc + w >= q && *w > 0.0 {
                let frac = ((q - acc) / w).clamp(0.0, 1.0);
                return self.xi[i] - 0.5 * cell + frac * cell;
            }
            acc += w;
        }
        self.xi[g - 1] + 0.5 * cell
    }

    /// Mean, 99% interval, standard deviation and effective sample size, in physical units.
    pub fn estimate(&self) -> Estimate {
        let (m, s) = self.moments();
        let ess = 1.0 / self.weights.iter().map(|w| w * w).sum::<f64>();
        let (a, b) = (
            self.dist.to_physical(self.quantile(0.005)),
            self.dist.to_physical(self.quantile(0.995)),
        );
        Estimate {
            mean: self.dist.to_physical(m),
            low99: a.min(b),
            high99: a.max(b),
            std: s * self.scale.abs(),
            ess,
        }
    }

    /// The standard-variable grid.
    pub fn grid(&self) -> &[f64] {
        &self.xi
    }

    /// The normalised posterior weights on [`GridPosterior::grid`].
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// The prior distribution.
    pub fn distribution(&self) -> &Distribution {
        &self.dist
    }

    /// Index of the parameter in the model's parameter vector.
    pub fn parameter_index(&self) -> usize {
        self.index
    }

    /// Posterior updates since the start or the last reset.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// The settings.
    pub fn settings(&self) -> &EstimatorSettings<NX> {
        &self.settings
    }

    /// The filtered state of the posterior mixture, `sum_i w_i x_i` (after the last update).
    pub fn state_mean(&self) -> [f64; NX] {
        let mut out = [0.0; NX];
        for (w, x) in self.weights.iter().zip(&self.mean) {
            for s in 0..NX {
                out[s] += w * x[s];
            }
        }
        out
    }
}

#[cfg(test)]
mod tests;
