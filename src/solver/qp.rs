//! The SQP's QP subproblem in the step `d` and its certified dense active-set solve.
//!
//! `min ½ dᵀHd + gᵀd  s.t.  a_iᵀd ≥ b_i` over twelve rows: the lower step bounds (rows 0-3,
//! `a = e_j`), the upper step bounds (rows 4-7, `a = −e_j`) and the linearised plane
//! constraints (rows 8-11, `a = ∇c_i`, `b = −c_i`). With H positive definite the solution is
//! unique, so a working set whose equality-constrained solution satisfies every KKT condition
//! *is* the QP's solution: no interior-point solve is needed when the guess is right, which it
//! almost always is when warm-started.

use nalgebra::{Matrix4, SMatrix, SVector, Vector4};

/// Number of inequality rows.
pub const ROWS: usize = 12;
/// First plane row.
pub const PLANE: usize = 8;
/// Rows with a gradient shorter than this never enter a working set (link 1's CoM height does
/// not depend on q).
const NULL_ROW: f64 = 1e-12;

/// A set of rows as a bit mask.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ActiveSet(u16);

impl ActiveSet {
    pub fn contains(self, i: usize) -> bool {
        self.0 & (1 << i) != 0
    }
    pub fn insert(&mut self, i: usize) {
        self.0 |= 1 << i;
    }
    pub fn remove(&mut self, i: usize) {
        self.0 &= !(1 << i);
    }
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }
    pub fn count(self) -> usize {
        self.0.count_ones() as usize
    }
    /// Whether any plane row is in the set.
    pub fn has_plane(self) -> bool {
        self.0 >> PLANE != 0
    }
    pub fn iter(self) -> impl Iterator<Item = usize> {
        (0..ROWS).filter(move |&i| self.contains(i))
    }
}

/// One QP subproblem.
#[derive(Debug, Clone, Copy)]
pub struct Qp {
    pub h: Matrix4<f64>,
    pub g: Vector4<f64>,
    pub a: [Vector4<f64>; ROWS],
    pub b: [f64; ROWS],
}

/// A QP solution with its multipliers (`λ_i ≥ 0`, zero off the active set).
#[derive(Debug, Clone, Copy)]
pub struct QpSolution {
    pub d: Vector4<f64>,
    pub lambda: [f64; ROWS],
    pub active: ActiveSet,
}

impl Qp {
    /// The box rows for step bounds `lo ≤ d ≤ hi` (lo ≤ 0 ≤ hi) and the plane rows.
    pub fn new(
        h: Matrix4<f64>,
        g: Vector4<f64>,
        lo: [f64; 4],
        hi: [f64; 4],
        plane_jacobian: &Matrix4<f64>,
        constraints: &[f64; 4],
    ) -> Qp {
        let mut a = [Vector4::zeros(); ROWS];
        let mut b = [0.0; ROWS];
        for j in 0..4 {
            a[j][j] = 1.0;
            b[j] = lo[j];
            a[4 + j][j] = -1.0;
            b[4 + j] = -hi[j];
            a[PLANE + j] = plane_jacobian.row(j).transpose();
            b[PLANE + j] = -constraints[j];
        }
        Qp { h, g, a, b }
    }

    fn row_tolerance(&self, i: usize) -> f64 {
        1e-12 * (1.0 + self.b[i].abs())
    }

    /// Solves the equality-constrained QP with the rows of `w` held as equalities.
    pub(super) fn solve_equality(&self, w: ActiveSet) -> Option<QpSolution> {
        if w.count() > 4 {
            return None;
        }
        let mut kkt = SMatrix::<f64, 8, 8>::zeros();
        let mut rhs = SVector::<f64, 8>::zeros();
        kkt.fixed_view_mut::<4, 4>(0, 0).copy_from(&self.h);
        rhs.fixed_rows_mut::<4>(0).copy_from(&(-self.g));
        let rows: [usize; 4] = {
            let mut r = [usize::MAX; 4];
            for (slot, i) in w.iter().enumerate() {
                r[slot] = i;
            }
            r
        };
        for (slot, &i) in rows.iter().enumerate() {
            let k = 4 + slot;
            if i == usize::MAX {
                kkt[(k, k)] = 1.0;
                continue;
            }
            for j in 0..4 {
                kkt[(j, k)] = -self.a[i][j];
                kkt[(k, j)] = self.a[i][j];
            }
            rhs[k] = self.b[i];
        }
        let x = kkt.lu().solve(&rhs)?;
        if x.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let mut lambda = [0.0; ROWS];
        for (slot, &i) in rows.iter().enumerate() {
            if i != usize::MAX {
                lambda[i] = x[4 + slot];
            }
        }
        Some(QpSolution {
            d: x.fixed_rows::<4>(0).into_owned(),
            lambda,
            active: w,
        })
    }

    /// Whether `s` satisfies every KKT condition of the QP (to round-off).
    pub fn certifies(&self, s: &QpSolution) -> bool {
        let mut stationarity = self.h * s.d + self.g;
        for i in s.active.iter() {
            if s.lambda[i] < -1e-12 * (1.0 + self.g.amax()) {
                return false;
            }
            stationarity -= self.a[i] * s.lambda[i];
        }
        let scale = 1.0 + self.g.amax() + (self.h * s.d).amax();
        stationarity.amax() <= 1e-10 * scale
            && (0..ROWS).all(|i| self.a[i].dot(&s.d) >= self.b[i] - self.row_tolerance(i))
    }

    /// Active-set iterations from the working set `guess`: drop the most negative multiplier,
    /// else add the most violated row, until the KKT conditions hold (returns the certified
    /// solution) or `max_rounds` pass or the working set degenerates (returns `None`).
    pub fn solve_from(&self, guess: ActiveSet, max_rounds: usize) -> Option<QpSolution> {
        let mut w = ActiveSet::default();
        for i in guess.iter() {
            let opposite = if i < 4 {
                i + 4
            } else if i < PLANE {
                i - 4
            } else {
                i
            };
            if self.a[i].amax() > NULL_ROW && !(opposite != i && w.contains(opposite)) {
                w.insert(i);
            }
        }
        for _ in 0..max_rounds {
            if w.count() > 4 {
                return None;
            }
            let s = self.solve_equality(w)?;
            let most_negative = w
                .iter()
                .map(|i| (i, s.lambda[i]))
                .min_by(|x, y| x.1.total_cmp(&y.1));
            if let Some((i, l)) = most_negative
                && l < -1e-12 * (1.0 + self.g.amax())
            {
                w.remove(i);
                continue;
            }
            let most_violated = (0..ROWS)
                .filter(|&i| !w.contains(i))
                .map(|i| (i, self.a[i].dot(&s.d) - self.b[i] + self.row_tolerance(i)))
                .min_by(|x, y| x.1.total_cmp(&y.1));
            match most_violated {
                Some((i, v)) if v < 0.0 => {
                    if self.a[i].amax() <= NULL_ROW {
                        return None;
                    }
                    w.insert(i);
                }
                _ => return self.certifies(&s).then_some(s),
            }
        }
        None
    }
}
