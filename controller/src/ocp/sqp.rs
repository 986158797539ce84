//! Gauss-Newton SQP for problem (26): box-constrained QP steps, Armijo backtracking, and stops
//! on the projected gradient and the step.

use super::qp::{QpError, QpSolver};
use super::secant::Secant;
use super::shooting::Shooting;
use std::time::Instant;

/// Where the time of the last real-time iteration went, ns: the forward pass with
/// sensitivities, the condensing into the knots, the QP, and the step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct IterationTimes {
    /// [`Shooting::linearise`].
    pub linearise_ns: u64,
    /// [`Shooting::condense`].
    pub condense_ns: u64,
    /// The QP.
    pub qp_ns: u64,
    /// Taking the step.
    pub update_ns: u64,
}

/// The secant-corrected Hessian is used once a step has decreased `K` by less than this
/// fraction (a hybrid of Fletcher and Xu's kind): far from the optimum Gauss-Newton's own model
/// is the better one and its steps decrease `K` fast, while a correction used there can lead
/// to another stationary point (`configs/two_parameters.toml`: K 16.61 instead of 13.94). The
/// correction learns from every step, Gauss-Newton's too.
const SECANT_BELOW_DECREASE: f64 = 0.01;

fn ns_since(t: Instant) -> u64 {
    t.elapsed().as_nanos() as u64
}

/// Stopping and globalisation settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SqpOptions {
    /// Iteration limit.
    pub max_iterations: usize,
    /// Stop when the infinity norm of the projected gradient falls below this (relative to
    /// `max(1, K)`).
    pub gradient_tolerance: f64,
    /// Stop when the step's infinity norm falls below this.
    pub step_tolerance: f64,
    /// Armijo sufficient-decrease constant.
    pub armijo: f64,
    /// Smallest line-search step before giving up.
    pub min_step: f64,
    /// Halvings of the real-time iteration's step allowed when its cost rises (0: the full
    /// step always, the classic real-time iteration); see [`GaussNewton::real_time_iteration`].
    pub rti_backtracking: usize,
    /// [`GaussNewton::solve`] corrects the Gauss-Newton Hessian by the structured secant
    /// update (superlinear where the residuals do not vanish at the optimum; see
    /// `ocp::secant`); the real-time iteration never does.
    pub secant: bool,
}

impl Default for SqpOptions {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            gradient_tolerance: 1e-7,
            step_tolerance: 1e-9,
            armijo: 1e-4,
            min_step: 1e-10,
            rti_backtracking: 0,
            secant: false,
        }
    }
}

/// How a solve ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SqpStatus {
    /// Projected gradient below tolerance.
    Converged,
    /// The step fell below tolerance.
    SmallStep,
    /// Iteration limit reached.
    MaxIterations,
    /// No decrease along the step.
    LineSearchFailed,
    /// The QP subproblem failed.
    QpFailed(QpError),
    /// The cost is not finite at the start point.
    NonFinite,
}

impl SqpStatus {
    /// Whether the result is a (local) optimum to tolerance.
    pub fn is_optimal(&self) -> bool {
        matches!(self, Self::Converged | Self::SmallStep)
    }
}

/// What a solve did.
#[derive(Clone, Debug, PartialEq)]
pub struct SqpReport {
    /// Final cost `K`.
    pub cost: f64,
    /// SQP iterations (QPs solved).
    pub iterations: usize,
    /// Total QP solver iterations.
    pub qp_iterations: u32,
    /// Infinity norm of the projected gradient at the end.
    pub projected_gradient: f64,
    /// Why it stopped.
    pub status: SqpStatus,
}

/// Gauss-Newton SQP over a [`Shooting`] problem with a [`QpSolver`]; all buffers live here.
pub struct GaussNewton<S, Q> {
    /// The discretised problem.
    pub shooting: S,
    /// The QP solver.
    pub qp: Q,
    /// Lower control bound per knot.
    pub lower: Vec<f64>,
    /// Upper control bound per knot.
    pub upper: Vec<f64>,
    /// Settings.
    pub options: SqpOptions,
    step: Vec<f64>,
    trial: Vec<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    times: IterationTimes,
    scaling: Option<Box<Scaling>>,
    /// The gradient moved by the initial-value embedding (a split iteration's feedback).
    embedded: Vec<f64>,
    /// The secant correction's state, kept between offline solves (`options.secant`).
    secant: Option<Box<Secant>>,
}

/// The QP in scaled variables `d = S d_s` (`S` diagonal): `S H S`, `S g` and the box over `S`,
/// so that inputs of very different magnitudes (the CSTR's feed, ~10 1/h, and heat, ~1000
/// kJ/h) give a QP whose entries are of one scale.
#[derive(Clone, Debug)]
struct Scaling {
    s: Vec<f64>,
    h: Vec<f64>,
    g: Vec<f64>,
}

impl Scaling {
    /// Scales `h`, `g` and the box `lo`, `hi` (in place) into the buffers.
    fn apply(&mut self, h: &[f64], g: &[f64], lo: &mut [f64], hi: &mut [f64]) {
        let n = self.s.len();
        for i in 0..n {
            let si = self.s[i];
            self.g[i] = si * g[i];
            for j in 0..n {
                self.h[i * n + j] = si * h[i * n + j] * self.s[j];
            }
            lo[i] /= si;
            hi[i] /= si;
        }
    }
}

impl<S: Shooting, Q: QpSolver> GaussNewton<S, Q> {
    /// Solves every QP in the variables scaled by `scale` (one per decision variable, > 0):
    /// the same step in exact arithmetic, better conditioned where the variables' magnitudes
    /// differ. Call at start-up, before [`GaussNewton::prime`].
    pub fn set_scale(&mut self, scale: Vec<f64>) {
        let n = self.lower.len();
        assert_eq!(scale.len(), n, "one scale per decision variable");
        self.scaling = Some(Box::new(Scaling {
            s: scale,
            h: vec![0.0; n * n],
            g: vec![0.0; n],
        }));
    }

    /// The QP's Hessian and gradient, scaled if [`GaussNewton::set_scale`] was called (the box
    /// in `lo`, `hi` then scaled in place).
    fn qp_data(&mut self) -> (&[f64], &[f64]) {
        let (h, g) = (self.shooting.hessian(), self.shooting.gradient());
        match self.scaling.as_deref_mut() {
            Some(sc) => {
                sc.apply(h, g, &mut self.lo, &mut self.hi);
                (&sc.h, &sc.g)
            }
            None => (h, g),
        }
    }
    /// A solver with the same bounds on every knot.
    pub fn new(shooting: S, qp: Q, lower: f64, upper: f64, options: SqpOptions) -> Self {
        let n = shooting.controls();
        Self {
            shooting,
            qp,
            lower: vec![lower; n],
            upper: vec![upper; n],
            options,
            step: vec![0.0; n],
            trial: vec![0.0; n],
            lo: vec![0.0; n],
            hi: vec![0.0; n],
            times: IterationTimes::default(),
            scaling: None,
            embedded: vec![0.0; n],
            secant: None,
        }
    }

    /// Prepares the QP solver for the problem at `u` ([`QpSolver::prime`]): one evaluation with
    /// derivatives at `u` and the QP of a step from there. At start-up only (may allocate).
    pub fn prime(&mut self, u: &[f64]) {
        if !self.shooting.evaluate(u, true).is_finite() {
            return;
        }
        for i in 0..u.len() {
            self.lo[i] = self.lower[i] - u[i];
            self.hi[i] = self.upper[i] - u[i];
        }
        let (h, g) = self.qp_data();
        let (h, g) = (h.to_vec(), g.to_vec());
        self.qp.prime(&h, &g, &self.lo, &self.hi);
    }

    /// Where the last [`GaussNewton::real_time_iteration`]'s time went.
    pub fn iteration_times(&self) -> IterationTimes {
        self.times
    }

    /// Infinity norm of `P(U - grad K) - U`, the first-order optimality measure under bounds,
    /// from the gradient of the last evaluation.
    pub fn projected_gradient(&self, u: &[f64]) -> f64 {
        let g = self.shooting.gradient();
        (0..u.len())
            .map(|i| ((u[i] - 2.0 * g[i]).clamp(self.lower[i], self.upper[i]) - u[i]).abs())
            .fold(0.0, f64::max)
    }

    /// One Gauss-Newton step from `u` (cost and derivatives already evaluated there):
    /// solves the QP into the internal step buffer.
    fn qp_step(&mut self, u: &[f64]) -> Result<u32, QpError> {
        self.qp_step_with(u, false, None)
    }

    /// [`GaussNewton::qp_step`] with the shooting problem's gradient, or with `embedded`'s,
    /// and its Hessian, or `corrected`.
    fn qp_step_with(
        &mut self,
        u: &[f64],
        embedded: bool,
        corrected: Option<&[f64]>,
    ) -> Result<u32, QpError> {
        for i in 0..u.len() {
            self.lo[i] = self.lower[i] - u[i];
            self.hi[i] = self.upper[i] - u[i];
        }
        self.step.fill(0.0);
        let gradient = if embedded {
            &self.embedded[..]
        } else {
            self.shooting.gradient()
        };
        let hessian = corrected.unwrap_or(self.shooting.hessian());
        let info = match self.scaling.as_deref_mut() {
            None => self
                .qp
                .solve(hessian, gradient, &self.lo, &self.hi, &mut self.step)?,
            Some(sc) => {
                let (h, g) = (hessian, gradient);
                sc.apply(h, g, &mut self.lo, &mut self.hi);
                let info = self
                    .qp
                    .solve(&sc.h, &sc.g, &self.lo, &self.hi, &mut self.step)?;
                for (d, si) in self.step.iter_mut().zip(&sc.s) {
                    *d *= si;
                }
                info
            }
        };
        Ok(info.iterations)
    }

    /// A real-time iteration: linearise at `u`, solve one QP, take the full step. Returns the
    /// cost at `u` (before the step) and the QP iterations.
    pub fn real_time_iteration(&mut self, u: &mut [f64]) -> Result<(f64, u32), SqpStatus> {
        let cost = self.prepare(u)?;
        let t = Instant::now();
        let it = self.qp_step(u).map_err(SqpStatus::QpFailed);
        self.times.qp_ns = ns_since(t);
        let it = it?;
        let t = Instant::now();
        let alpha = self.step_length(u, cost);
        for (x, d) in u.iter_mut().zip(&self.step) {
            *x += alpha * d;
        }
        self.times.update_ns = ns_since(t);
        Ok((cost, it))
    }

    /// The preparation phase of a split real-time iteration: linearise and condense at `u`
    /// from the initial state the shooting problem holds (the state predicted for the next
    /// sample), before the measurement arrives. Returns the cost at `u`. The problem must
    /// track its initial state ([`Shooting::track_initial_state`]).
    pub fn prepare(&mut self, u: &[f64]) -> Result<f64, SqpStatus> {
        self.times = IterationTimes::default();
        let t = Instant::now();
        let cost = self.shooting.linearise(u);
        self.times.linearise_ns = ns_since(t);
        if !cost.is_finite() {
            return Err(SqpStatus::NonFinite);
        }
        let t = Instant::now();
        self.shooting.condense();
        self.times.condense_ns = ns_since(t);
        Ok(cost)
    }

    /// The feedback phase: the prepared gradient moved by the measured deviation `dx0` from
    /// the predicted initial state (initial-value embedding, `grad + M dx0` with `M` the
    /// Hessian's cross block, [`Shooting::initial_state_block`]), one QP, the full step from
    /// `u`. No linearisation, no condensing, no allocation. Returns the QP's iterations;
    /// [`GaussNewton::iteration_times`] then holds the feedback's QP and step alone.
    pub fn feedback(&mut self, u: &mut [f64], dx0: &[f64]) -> Result<u32, SqpStatus> {
        self.times = IterationTimes::default();
        let t = Instant::now();
        self.embed(dx0)?;
        let it = self
            .qp_step_with(u, true, None)
            .map_err(SqpStatus::QpFailed);
        self.times.qp_ns = ns_since(t);
        let it = it?;
        let t = Instant::now();
        for (x, d) in u.iter_mut().zip(&self.step) {
            *x += d;
        }
        self.times.update_ns = ns_since(t);
        Ok(it)
    }

    /// The prepared gradient moved by the measured deviation `dx0` from the predicted initial
    /// state, `grad + M dx0` ([`Shooting::initial_state_block`]), into
    /// [`GaussNewton::embedded_gradient`]. Allocates nothing.
    pub fn embed(&mut self, dx0: &[f64]) -> Result<(), SqpStatus> {
        let block = self.shooting.initial_state_block();
        let nx = dx0.len();
        if nx == 0 || block.len() != self.embedded.len() * nx {
            return Err(SqpStatus::NonFinite);
        }
        for ((e, g), row) in self
            .embedded
            .iter_mut()
            .zip(self.shooting.gradient())
            .zip(block.chunks_exact(nx))
        {
            *e = row
                .iter()
                .zip(dx0)
                .fold(*g, |acc, (m, d)| m.mul_add(*d, acc));
        }
        Ok(())
    }

    /// The gradient of the last [`GaussNewton::embed`].
    pub fn embedded_gradient(&self) -> &[f64] {
        &self.embedded
    }

    /// The box QP solver with the QP's Hessian and gradient (the embedded one, or the
    /// shooting problem's), borrowed at once.
    pub(crate) fn qp_with_data(&mut self, embedded: bool) -> (&mut Q, &[f64], &[f64]) {
        let gradient = if embedded {
            &self.embedded[..]
        } else {
            self.shooting.gradient()
        };
        (&mut self.qp, self.shooting.hessian(), gradient)
    }

    /// The real-time iteration's step length: 1, or with `options.rti_backtracking = k > 0`
    /// the first of `1, 1/2, ..., 2^-k` whose cost-only pass (no derivatives) does not exceed
    /// the cost at `u` (the smallest when none does). For a model whose Gauss-Newton model is
    /// poor far from the linearisation point (the CSTR's Arrhenius rates), where the full step
    /// can jump to a worse plan; each halving costs one cost-only pass.
    fn step_length(&mut self, u: &[f64], cost: f64) -> f64 {
        let mut alpha = 1.0;
        for _ in 0..self.options.rti_backtracking {
            for i in 0..u.len() {
                self.trial[i] = u[i] + alpha * self.step[i];
            }
            let trial = self.shooting.evaluate(&self.trial, false);
            if trial.is_finite() && trial <= cost {
                return alpha;
            }
            alpha *= 0.5;
        }
        alpha
    }

    /// Solves to convergence from `u`, which holds the solution on return (projected onto the
    /// bounds first). With `options.secant`, once a step decreases `K` by less than 1%
    /// (`SECANT_BELOW_DECREASE`), each QP's Hessian is the secant-corrected one
    /// (`ocp::secant`); the plain Gauss-Newton Hessian before, and whenever the corrected QP
    /// fails or its step finds no decrease (the correction then starts again).
    pub fn solve(&mut self, u: &mut [f64]) -> SqpReport {
        let mut secant = self.options.secant.then(|| {
            self.secant
                .take()
                .unwrap_or_else(|| Box::new(Secant::new(u.len())))
        });
        if let Some(s) = secant.as_deref_mut() {
            s.reset();
        }
        let report = self.solve_with(u, secant.as_deref_mut());
        self.secant = secant;
        report
    }

    /// The step from `u` (derivatives evaluated there): the secant-corrected QP's when
    /// `correct`; the Gauss-Newton QP's otherwise, without a correction, or when the corrected
    /// QP fails (the correction then starts again). The correction observes every point.
    /// Returns the QP's iterations and whether the step was corrected.
    fn solve_step(
        &mut self,
        u: &[f64],
        secant: Option<&mut Secant>,
        correct: bool,
    ) -> Result<(u32, bool), QpError> {
        let Some(secant) = secant else {
            return self.qp_step(u).map(|n| (n, false));
        };
        secant.observe(u, self.shooting.gradient(), self.shooting.hessian());
        if !correct {
            return self.qp_step(u).map(|n| (n, false));
        }
        let h = secant.hessian(self.shooting.hessian());
        match self.qp_step_with(u, false, Some(h)) {
            Ok(n) => Ok((n, true)),
            Err(_) => {
                secant.reset();
                self.qp_step(u).map(|n| (n, false))
            }
        }
    }

    /// [`GaussNewton::solve`] with the secant correction's state, if any.
    fn solve_with(&mut self, u: &mut [f64], mut secant: Option<&mut Secant>) -> SqpReport {
        for i in 0..u.len() {
            u[i] = u[i].clamp(self.lower[i], self.upper[i]);
        }
        let mut qp_iterations = 0;
        let mut cost = self.shooting.evaluate(u, true);
        // The last step's relative decrease of K.
        let mut decrease = f64::INFINITY;
        let report = |cost, iterations, qp_iterations, pg, status| SqpReport {
            cost,
            iterations,
            qp_iterations,
            projected_gradient: pg,
            status,
        };
        if !cost.is_finite() {
            return report(cost, 0, 0, f64::INFINITY, SqpStatus::NonFinite);
        }
        for it in 0..self.options.max_iterations {
            let pg = self.projected_gradient(u);
            if pg <= self.options.gradient_tolerance * cost.max(1.0) {
                return report(cost, it, qp_iterations, pg, SqpStatus::Converged);
            }
            let correct = decrease < SECANT_BELOW_DECREASE;
            let corrected = match self.solve_step(u, secant.as_deref_mut(), correct) {
                Ok((n, corrected)) => {
                    qp_iterations += n;
                    corrected
                }
                Err(e) => return report(cost, it, qp_iterations, pg, SqpStatus::QpFailed(e)),
            };
            let step_norm = self.step.iter().fold(0.0f64, |m, d| m.max(d.abs()));
            if step_norm <= self.options.step_tolerance {
                return report(cost, it + 1, qp_iterations, pg, SqpStatus::SmallStep);
            }
            let slope: f64 = 2.0
                * self
                    .shooting
                    .gradient()
                    .iter()
                    .zip(&self.step)
                    .map(|(g, d)| g * d)
                    .sum::<f64>();
            // The full Gauss-Newton step is tried with derivatives: when it is accepted (near
            // the optimum, nearly always) the next iteration's linearisation is already done.
            let mut alpha = 1.0;
            let mut derivatives_at_trial = true;
            let accepted = loop {
                for i in 0..u.len() {
                    self.trial[i] = u[i] + alpha * self.step[i];
                }
                let trial_cost = self.shooting.evaluate(&self.trial, derivatives_at_trial);
                if trial_cost.is_finite()
                    && trial_cost <= cost + self.options.armijo * alpha * slope.min(0.0)
                {
                    break Some(trial_cost);
                }
                derivatives_at_trial = false;
                alpha *= 0.5;
                if alpha < self.options.min_step {
                    break None;
                }
            };
            let Some(trial_cost) = accepted else {
                self.shooting.evaluate(u, true);
                if corrected {
                    // The corrected model misled the step: start again from Gauss-Newton's.
                    if let Some(s) = secant.as_deref_mut() {
                        s.reset();
                    }
                    continue;
                }
                return report(cost, it + 1, qp_iterations, pg, SqpStatus::LineSearchFailed);
            };
            u.copy_from_slice(&self.trial);
            let before = cost;
            cost = if derivatives_at_trial {
                trial_cost
            } else {
                self.shooting.evaluate(u, true)
            };
            decrease = (before - cost) / before.abs().max(f64::MIN_POSITIVE);
        }
        let pg = self.projected_gradient(u);
        report(
            cost,
            self.options.max_iterations,
            qp_iterations,
            pg,
            SqpStatus::MaxIterations,
        )
    }
}
