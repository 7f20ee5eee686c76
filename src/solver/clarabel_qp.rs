//! The QP subproblem on clarabel, for the steps where the dense active-set guess fails.
//!
//! Two persistent solvers with fixed sparsity (explicit zeros stored, presolve off) are updated
//! in place: the plain QP (4 variables, 12 rows) and its elastic form (plane rows relaxed by
//! slacks `t ≥ 0` costing `ρ·Σt`), used when the linearisation may be infeasible.

use super::qp::{PLANE, Qp, ROWS};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT,
    SolverStatus,
};
use nalgebra::Vector4;

/// Weight of the elastic slacks.
const ELASTIC_PENALTY: f64 = 1e3;
const N: usize = 4;
const ELASTIC_N: usize = N + 4;
const ELASTIC_ROWS: usize = ROWS + 4;

/// What clarabel returned for one QP.
#[derive(Debug, Clone, Copy)]
pub struct ClarabelStep {
    pub d: Vector4<f64>,
    pub lambda: [f64; ROWS],
    /// Total elastic slack (0 for the plain QP): how far the linearisation was from feasible.
    pub slack: f64,
}

/// Why clarabel gave no usable step.
#[derive(Debug, Clone, thiserror::Error)]
#[error("QP solver: {0}")]
pub struct QpFailure(pub String);

/// The two persistent clarabel solvers and the buffers their updates are copied from.
pub struct ClarabelQp {
    plain: DefaultSolver<f64>,
    elastic: DefaultSolver<f64>,
    p_values: Vec<f64>,
    q_plain: Vec<f64>,
    q_elastic: Vec<f64>,
    a_plain: Vec<f64>,
    a_elastic: Vec<f64>,
    b_plain: Vec<f64>,
    b_elastic: Vec<f64>,
    /// Number of clarabel solves so far.
    pub solves: u64,
}

impl std::fmt::Debug for ClarabelQp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClarabelQp")
            .field("solves", &self.solves)
            .finish()
    }
}

fn settings() -> DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .max_iter(50)
        .build()
        .expect("constant clarabel settings are valid")
}

/// Upper triangle of a dense n×n block in the top-left of an `size`×`size` matrix.
fn dense_upper(n: usize, size: usize) -> CscMatrix<f64> {
    let mut colptr = vec![0];
    let mut rowval = Vec::new();
    for c in 0..size {
        if c < n {
            rowval.extend(0..=c);
        }
        colptr.push(rowval.len());
    }
    let nnz = rowval.len();
    CscMatrix::new(size, size, colptr, rowval, vec![1.0; nnz])
}

/// Constraint matrix with the d columns dense over the first 12 rows and, for the elastic form,
/// slack column i at plane row 8+i and at its own sign row 12+i.
fn constraint_pattern(elastic: bool) -> CscMatrix<f64> {
    let (m, n) = if elastic {
        (ELASTIC_ROWS, ELASTIC_N)
    } else {
        (ROWS, N)
    };
    let mut colptr = vec![0];
    let mut rowval = Vec::new();
    for _ in 0..N {
        rowval.extend(0..ROWS);
        colptr.push(rowval.len());
    }
    if elastic {
        for i in 0..4 {
            rowval.extend([PLANE + i, ROWS + i]);
            colptr.push(rowval.len());
        }
    }
    let nnz = rowval.len();
    CscMatrix::new(m, n, colptr, rowval, vec![1.0; nnz])
}

fn build(elastic: bool) -> Result<DefaultSolver<f64>, QpFailure> {
    let n = if elastic { ELASTIC_N } else { N };
    let m = if elastic { ELASTIC_ROWS } else { ROWS };
    let p = dense_upper(N, n);
    let a = constraint_pattern(elastic);
    DefaultSolver::new(
        &p,
        &vec![0.0; n],
        &a,
        &vec![1.0; m],
        &[NonnegativeConeT(m)],
        settings(),
    )
    .map_err(|e| QpFailure(format!("setup: {e}")))
}

impl ClarabelQp {
    pub fn new() -> Result<ClarabelQp, QpFailure> {
        Ok(ClarabelQp {
            plain: build(false)?,
            elastic: build(true)?,
            p_values: vec![0.0; 10],
            q_plain: vec![0.0; N],
            q_elastic: vec![ELASTIC_PENALTY; ELASTIC_N],
            a_plain: vec![0.0; N * ROWS],
            a_elastic: vec![0.0; N * ROWS + 8],
            b_plain: vec![0.0; ROWS],
            b_elastic: vec![0.0; ELASTIC_ROWS],
            solves: 0,
        })
    }

    /// Solves `qp` (elastic: plane rows relaxed). Rows are `−a_iᵀd (− t_i) + s = −b_i, s ≥ 0`.
    pub fn solve(&mut self, qp: &Qp, elastic: bool) -> Result<ClarabelStep, QpFailure> {
        let mut k = 0;
        for c in 0..N {
            for r in 0..=c {
                self.p_values[k] = qp.h[(r, c)];
                k += 1;
            }
        }
        for c in 0..N {
            for r in 0..ROWS {
                self.a_plain[c * ROWS + r] = -qp.a[r][c];
            }
        }
        for r in 0..ROWS {
            self.b_plain[r] = -qp.b[r];
        }
        for j in 0..N {
            self.q_plain[j] = qp.g[j];
        }
        let solver = if elastic {
            self.a_elastic[..N * ROWS].copy_from_slice(&self.a_plain);
            for i in 0..4 {
                self.a_elastic[N * ROWS + 2 * i] = -1.0;
                self.a_elastic[N * ROWS + 2 * i + 1] = -1.0;
            }
            self.b_elastic[..ROWS].copy_from_slice(&self.b_plain);
            self.q_elastic[..N].copy_from_slice(&self.q_plain);
            let s = &mut self.elastic;
            update(
                s,
                &self.p_values,
                &self.q_elastic,
                &self.a_elastic,
                &self.b_elastic,
            )?;
            s
        } else {
            let s = &mut self.plain;
            update(
                s,
                &self.p_values,
                &self.q_plain,
                &self.a_plain,
                &self.b_plain,
            )?;
            s
        };
        solver.solve();
        self.solves += 1;
        let sol = &solver.solution;
        match sol.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {}
            other => return Err(QpFailure(format!("status {other:?}"))),
        }
        let d = Vector4::from_fn(|j, _| sol.x[j]);
        if d.iter().any(|v| !v.is_finite()) {
            return Err(QpFailure("non-finite step".to_string()));
        }
        let mut lambda = [0.0; ROWS];
        for (l, z) in lambda.iter_mut().zip(&sol.z) {
            *l = z.max(0.0);
        }
        let slack = if elastic {
            sol.x[N..].iter().map(|t| t.max(0.0)).sum()
        } else {
            0.0
        };
        Ok(ClarabelStep { d, lambda, slack })
    }
}

fn update(
    s: &mut DefaultSolver<f64>,
    p: &Vec<f64>,
    q: &Vec<f64>,
    a: &Vec<f64>,
    b: &Vec<f64>,
) -> Result<(), QpFailure> {
    s.update_data(p, q, a, b)
        .map_err(|e| QpFailure(format!("update: {e}")))
}
