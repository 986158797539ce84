//! The structured secant correction of the Gauss-Newton Hessian (Dennis, Gay and Welsch's
//! update of NL2SOL), for offline solves.
//!
//! Gauss-Newton models the cost `K = r^T r` by `J^T J` and drops the residuals' curvature
//! `sum_i r_i grad^2 r_i`. Where the residuals do not vanish at the optimum (section V.B: the
//! variance of the states never does), it then converges only linearly. The correction `S`
//! learns that curvature from the change of the gradient along each accepted step, so that
//! `J^T J + S` converges superlinearly; `J^T J` itself stays exact at every point.

/// `S` and the QP's Hessian `J^T J + S`, with the last point, its gradient and scratch; every
/// matrix `n x n` row-major, the gradient and `J^T J` as the shooting problem gives them
/// (halves: `g = J^T r`).
#[derive(Clone, Debug)]
pub(crate) struct Secant {
    s: Vec<f64>,
    h: Vec<f64>,
    last_u: Vec<f64>,
    last_g: Vec<f64>,
    step: Vec<f64>,
    change: Vec<f64>,
    unexplained: Vec<f64>,
    s_step: Vec<f64>,
    primed: bool,
}

impl Secant {
    /// `S = 0` for `n` decision variables.
    pub(crate) fn new(n: usize) -> Self {
        Self {
            s: vec![0.0; n * n],
            h: vec![0.0; n * n],
            last_u: vec![0.0; n],
            last_g: vec![0.0; n],
            step: vec![0.0; n],
            change: vec![0.0; n],
            unexplained: vec![0.0; n],
            s_step: vec![0.0; n],
            primed: false,
        }
    }

    /// Forgets `S` and the last point (a new solve, or a corrected Hessian that failed).
    pub(crate) fn reset(&mut self) {
        self.s.fill(0.0);
        self.primed = false;
    }

    /// At the new point `u` with gradient `g` and Gauss-Newton Hessian `jtj`: corrects `S`
    /// along the step from the last point ([`Secant::correct`]) and keeps the point.
    pub(crate) fn observe(&mut self, u: &[f64], g: &[f64], jtj: &[f64]) {
        if self.primed {
            self.correct(u, g, jtj);
        }
        self.last_u.copy_from_slice(u);
        self.last_g.copy_from_slice(g);
        self.primed = true;
    }

    /// `jtj + S`.
    pub(crate) fn hessian(&mut self, jtj: &[f64]) -> &[f64] {
        for (h, (j, s)) in self.h.iter_mut().zip(jtj.iter().zip(&self.s)) {
            *h = j + s;
        }
        &self.h
    }

    /// The update: with the step `s`, the gradient's change `y` and the part of it that
    /// `J^T J` does not explain, `y# = y - J^T J s`, `S` is first sized by
    /// `tau = min(1, |s^T y#| / |s^T S s|)` and then moved by the smallest symmetric change
    /// (in the norm weighted by `y`) that gives `S s = y#`:
    /// `S = tau S + (z y^T + y z^T) / (y^T s) - (z^T s) y y^T / (y^T s)^2`, `z = y# - tau S s`.
    /// Skipped unless `y^T s > 0` (the curvature along the step is positive).
    fn correct(&mut self, u: &[f64], g: &[f64], jtj: &[f64]) {
        let n = u.len();
        let (mut ys, mut yy, mut ss) = (0.0, 0.0, 0.0);
        for i in 0..n {
            self.step[i] = u[i] - self.last_u[i];
            self.change[i] = g[i] - self.last_g[i];
            ys += self.change[i] * self.step[i];
            yy += self.change[i] * self.change[i];
            ss += self.step[i] * self.step[i];
        }
        // False for NaN too: no update from a step without positive curvature.
        let curved = ys > 1e-12 * (yy * ss).sqrt();
        if !curved {
            return;
        }
        let (mut s_y_sharp, mut s_ss) = (0.0, 0.0);
        for i in 0..n {
            let row = i * n..(i + 1) * n;
            let jts = dot(&jtj[row.clone()], &self.step);
            let sts = dot(&self.s[row], &self.step);
            self.unexplained[i] = self.change[i] - jts;
            s_y_sharp += self.step[i] * self.unexplained[i];
            s_ss += self.step[i] * sts;
            self.s_step[i] = sts;
        }
        let tau = if s_ss != 0.0 {
            (s_y_sharp.abs() / s_ss.abs()).min(1.0)
        } else {
            1.0
        };
        let mut zs = 0.0;
        for i in 0..n {
            self.unexplained[i] -= tau * self.s_step[i];
            zs += self.unexplained[i] * self.step[i];
        }
        let (z, y) = (&self.unexplained, &self.change);
        for i in 0..n {
            for j in 0..n {
                let k = i * n + j;
                self.s[k] = tau * self.s[k] + (z[i] * y[j] + y[i] * z[j]) / ys
                    - zs * y[i] * y[j] / (ys * ys);
            }
        }
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// On a quadratic `1/2 u^T A u` whose Gauss-Newton part is `G`, the gradient's change is
    /// `A s`: after one step the corrected Hessian satisfies the secant condition
    /// `(G + S) s = A s`, and stays symmetric.
    #[test]
    fn the_correction_satisfies_the_secant_condition() {
        let n = 3;
        let a = [4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0];
        let g_part = [2.0, 0.5, 0.0, 0.5, 2.0, 0.0, 0.0, 0.0, 1.0];
        let grad =
            |u: &[f64]| -> Vec<f64> { (0..n).map(|i| dot(&a[i * n..(i + 1) * n], u)).collect() };
        let mut secant = Secant::new(n);
        let u0 = [1.0, -0.5, 0.25];
        let u1 = [0.2, 0.3, -0.4];
        secant.observe(&u0, &grad(&u0), &g_part);
        secant.observe(&u1, &grad(&u1), &g_part);
        let h = secant.hessian(&g_part).to_vec();
        let s: Vec<f64> = u1.iter().zip(&u0).map(|(x, y)| x - y).collect();
        for i in 0..n {
            let hs = dot(&h[i * n..(i + 1) * n], &s);
            let as_ = dot(&a[i * n..(i + 1) * n], &s);
            assert!((hs - as_).abs() < 1e-12, "row {i}: {hs} against {as_}");
            for j in 0..n {
                assert!((h[i * n + j] - h[j * n + i]).abs() < 1e-14);
            }
        }
    }

    /// A step along which the gradient's change has no positive curvature leaves `S` alone.
    #[test]
    fn no_update_without_positive_curvature() {
        let mut secant = Secant::new(2);
        let jtj = [1.0, 0.0, 0.0, 1.0];
        secant.observe(&[0.0, 0.0], &[0.0, 0.0], &jtj);
        secant.observe(&[1.0, 0.0], &[-1.0, 0.0], &jtj);
        let h = secant.hessian(&jtj);
        assert_eq!(h, &jtj[..]);
    }
}
