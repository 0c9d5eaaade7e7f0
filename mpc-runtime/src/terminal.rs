//! The terminal cost of eq. 18: the Riccati matrix S_LQR of an unconstrained discrete LQR about
//! the nominal stance, using the linearized dynamics (eq. 16, discretized as in the MPC) and the
//! quadratic approximation of the running cost (eq. 17) there.

use nalgebra::{SMatrix, SVector};

use models::Model;

use models::derivatives::NodeLinearization;

use crate::problem::{discretize, Node, StageCost, StageQuadratic};
use crate::reference::{weight_split, NodeReference};
use crate::settings::Weights;
use crate::terms::{FootTrackingCost, StateInputCost};

/// Why the LQR could not be computed.
#[derive(Clone, Debug, PartialEq)]
pub enum LqrError {
    /// The Riccati iteration did not converge.
    NotConverged {
        /// Iterations done.
        iterations: usize,
        /// Last relative change.
        change: f64,
    },
    /// R + B' P B lost positive definiteness.
    Indefinite,
}

/// S_LQR of eq. 18 for `model` (of `NQ` coordinates) at the standing state `stance`
/// ([`crate::reference::standing_stance`]), shooting interval `dt`.
pub fn lqr_terminal_matrix<
    const NQ: usize,
    const NJ: usize,
    const NX: usize,
    const NU: usize,
    const NA: usize,
    const NS: usize,
>(
    model: &Model,
    weights: &Weights,
    stance: &[f64; NX],
    dt: f64,
) -> Result<SMatrix<f64, NX, NX>, LqrError> {
    let x = *stance;
    let mut u = [0.0; NU];
    u[NJ..].copy_from_slice(&weight_split(model, [true, true]));
    let mut reference = NodeReference { x, u, ..NodeReference::default() };
    let jac = NodeLinearization::<NQ, NJ, NX, NU, NA, NS>::new(model, &x, &u);
    reference.foot_pos = jac.foot_pos;
    let node = Node::linearized(&jac, 0, 0.0, &x, &u, [true, true], &reference);
    // Running cost model (tracking terms of eq. 17 only, times dt as in the MPC).
    let (mut q, mut s, mut r) =
        (SMatrix::<f64, NX, NX>::zeros(), SMatrix::<f64, NU, NX>::zeros(), SMatrix::<f64, NU, NU>::zeros());
    let (mut gx, mut gu) = (SVector::<f64, NX>::zeros(), SVector::<f64, NU>::zeros());
    let mut quad = StageQuadratic::new(dt, &mut q, &mut s, &mut r, &mut gx, &mut gu);
    StageCost::<NQ, NJ, NX, NU, NA, NS>::apply(&StateInputCost::<NX, NU>::new(weights), &node, Some(&mut quad));
    StageCost::<NQ, NJ, NX, NU, NA, NS>::apply(&FootTrackingCost::new(weights), &node, Some(&mut quad));
    quad.finish();
    // Discrete dynamics as in the MPC (semi-implicit Euler).
    let (a, b) = discretize(&jac, dt);
    // Riccati iteration to the fixed point.
    let mut p = q;
    let max_it = 200_000;
    for it in 0..max_it {
        let pb = p * b;
        let h = r + b.transpose() * pb;
        let g = s + pb.transpose() * a;
        let chol = h.cholesky().ok_or(LqrError::Indefinite)?;
        let k = chol.solve(&g);
        let p_new = q + a.transpose() * p * a - g.transpose() * k;
        let p_new = (p_new + p_new.transpose()) * 0.5;
        let change = (p_new - p).abs().max() / p_new.abs().max().max(1e-300);
        p = p_new;
        if change < 1e-11 {
            return Ok(p);
        }
        if it + 1 == max_it {
            return Err(LqrError::NotConverged { iterations: max_it, change });
        }
    }
    Ok(p)
}
