//! The swing solver: the NLP of method.md (eqs 12, 14, 15) by SQP.
//!
//! Each iteration builds the QP in the step from the exact, regularised Lagrangian Hessian.
//! The QP is solved first by a certified dense active-set solve warm-started from the last
//! working set (a 4×4 Newton step when nothing is active); clarabel only solves the QPs whose
//! working set that does not find, and the elastic QPs of infeasible linearisations. An l1
//! merit line search with a second-order correction globalises; the best feasible iterate is
//! kept, so the result always satisfies the bounds and the plane constraints.

mod clarabel_qp;
mod nlp;
mod problem;
mod qp;
mod sqp;

pub use clarabel_qp::QpFailure;
pub use problem::{SolveError, SolveStatus, SwingProblem, SwingSolution};
pub use sqp::SwingSolver;

#[cfg(test)]
mod tests;
