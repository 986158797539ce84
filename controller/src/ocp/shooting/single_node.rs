//! The forward pass of a problem with one gPC node (the nominal MPC): the node's tangent keeps
//! its columns in the lanes ([`LaneTangent`]) from the interval's start to its end, and each
//! point adds to the interval's whole model at once ([`LanePointSums`]). The general pass
//! spreads every tangent entry over four lanes that hold the same number.

use super::DecoupledShooting;
use crate::model::lanes::{Lanes, LANES};
use crate::model::Model;
use crate::ocp::cost::GramForm;
use crate::ocp::local::LanePointSums;
use crate::ocp::reference::Reference;
use crate::propagate::{rk4_lane_tangent_step, LaneTangent, Tangent};

impl<
        M: Model<NX, NU>,
        R: Reference<NX>,
        const NX: usize,
        const NU: usize,
        const NW: usize,
        const NG: usize,
    > DecoupledShooting<M, R, NX, NU, NW, NG>
{
    /// Whether [`DecoupledShooting::single_node_pass`] applies: one node, `G_s` dense, and
    /// lanes for the tangent's `NX + NW` columns.
    pub(crate) fn has_single_node(&self) -> bool {
        self.colloc.nodes() == 1 && NX + NW <= LANES && self.node_cost.form() == GramForm::Dense
    }

    /// The forward pass of [`super::Shooting::linearise`] for one node: the same cost, bit for
    /// bit, and the same local blocks up to rounding (`Phi`, `Gamma`, `gx`, `gw`, `Qxw` and
    /// `Qww` exactly).
    // Not inlined into `linearise`: there it changed the general pass's code generation in some
    // binaries (the robust default's linearisation measured 56 instead of 33 us in the phases
    // bench).
    #[inline(never)]
    pub(crate) fn single_node_pass(&mut self, u: &[f64]) -> f64 {
        debug_assert!(self.has_single_node() && u.len() == self.grid.knots() * NU);
        self.load_initial_states();
        // At t = 0 the state does not depend on the controls: cost only.
        let mut cost = self.cost_at_states(0);
        let tg = self.time_grid();
        let mut x = self.states[0];
        for a in 0..self.grid.intervals {
            let mut sums = LanePointSums::default();
            let mut z = LaneTangent::start(x);
            for t in 0..self.substeps {
                let (uv, du) = self.stage_controls(u, a, t);
                z = rk4_lane_tangent_step(&self.model, &z, &self.params[0], tg.h, uv, du);
                let (r, c) = self.point_reference_and_weight(a * self.substeps + t + 1, tg);
                cost += sums.add_point(&self.node_cost, &z, r, c);
            }
            let mut block = self.blocks.interval_mut(a);
            let end: Tangent<Lanes, NX, NW> = z.spread();
            (block.states[0], block.phi[0], block.gamma[0]) = (end.x, end.dx, end.dw);
            sums.finish(&mut block);
            x = z.x;
        }
        self.states[0] = x;
        cost + self.control_cost(u)
    }
}
