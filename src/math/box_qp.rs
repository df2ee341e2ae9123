//! A box-constrained convex QP, min ½xᵀQx − dᵀx subject to lo ≤ x ≤ hi, solved by the primal-dual
//! active-set method (Hintermüller, Ito & Kunisch 2003) from a guessed active set, without heap
//! allocation after construction.
//!
//! Why by hand: the constrained MPC's limits are boxes on the torque plan, and from one 1 ms tick to the
//! next the set of saturated moves almost never changes. Started from the last tick's set, this method
//! usually verifies optimality with one Cholesky solve of the free moves; an interior-point solver
//! (Clarabel, which stays the fallback) starts from scratch every tick. The answer is exact: the
//! iteration ends only when the KKT conditions hold (free x inside the box, every active bound's
//! multiplier of the right sign), which for a convex QP is the unique optimum.

/// Which bound a variable sits on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bound {
    Free,
    Lower,
    Upper,
}

/// Why [`BoxQp::solve`] gave up; the caller falls back to another solver.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoxQpError {
    /// The active set still changed after the last allowed iteration (the method can cycle).
    NotConverged,
    /// The free block of Q was not numerically positive definite.
    NotPositiveDefinite,
    /// `stop` said the time was up.
    OutOfTime,
}

pub struct BoxQp {
    n: usize,
    /// Q, row-major n×n (symmetric positive definite), filled by the caller.
    pub q: Vec<f64>,
    pub d: Vec<f64>,
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
    /// The solution; on entry nothing (it is recomputed from the active set).
    pub x: Vec<f64>,
    /// On entry the guess, on success the optimal active set.
    pub active: Vec<Bound>,
    next: Vec<Bound>,
    free: Vec<usize>,
    /// Cholesky factor of the free block (row-major, lower triangle, |free|×|free| in an n×n buffer).
    factor: Vec<f64>,
    rhs: Vec<f64>,
}

impl BoxQp {
    pub fn new(n: usize) -> Self {
        Self {
            n,
            q: vec![0.0; n * n],
            d: vec![0.0; n],
            lo: vec![0.0; n],
            hi: vec![0.0; n],
            x: vec![0.0; n],
            active: vec![Bound::Free; n],
            next: vec![Bound::Free; n],
            free: Vec::with_capacity(n),
            factor: vec![0.0; n * n],
            rhs: vec![0.0; n],
        }
    }

    /// Iterates from `self.active` for at most `max_iterations` linear solves; `stop()` is asked before
    /// each one. Returns the iterations used; `x` and `active` then hold the optimum.
    pub fn solve(
        &mut self,
        max_iterations: usize,
        mut stop: impl FnMut() -> bool,
    ) -> Result<usize, BoxQpError> {
        let n = self.n;
        for iteration in 1..=max_iterations {
            if stop() {
                return Err(BoxQpError::OutOfTime);
            }
            self.solve_free()?;
            // λ = d − Qx: the force each bound exerts (≥ 0 holds an upper bound, ≤ 0 a lower one).
            let mut changed = false;
            for k in 0..n {
                let row = &self.q[k * n..(k + 1) * n];
                let lambda = self.d[k] - dot(row, &self.x);
                let scale = 1.0 + self.hi[k].abs().max(self.lo[k].abs());
                let tol_x = 1e-9 * scale;
                let tol_lambda = 1e-12 * (1.0 + self.d[k].abs());
                let next = match self.active[k] {
                    Bound::Free if self.x[k] > self.hi[k] + tol_x => Bound::Upper,
                    Bound::Free if self.x[k] < self.lo[k] - tol_x => Bound::Lower,
                    Bound::Upper if lambda < -tol_lambda => Bound::Free,
                    Bound::Lower if lambda > tol_lambda => Bound::Free,
                    keep => keep,
                };
                changed |= next != self.active[k];
                self.next[k] = next;
            }
            std::mem::swap(&mut self.active, &mut self.next);
            if !changed {
                for k in 0..n {
                    self.x[k] = self.x[k].clamp(self.lo[k], self.hi[k]);
                }
                return Ok(iteration);
            }
        }
        Err(BoxQpError::NotConverged)
    }

    /// x on the active bounds, and the free x from Q_FF x_F = d_F − Q_FA x_A (Cholesky).
    fn solve_free(&mut self) -> Result<(), BoxQpError> {
        let n = self.n;
        self.free.clear();
        for k in 0..n {
            match self.active[k] {
                Bound::Free => self.free.push(k),
                Bound::Lower => self.x[k] = self.lo[k],
                Bound::Upper => self.x[k] = self.hi[k],
            }
        }
        let f = self.free.len();
        for (a, &k) in self.free.iter().enumerate() {
            let row = &self.q[k * n..(k + 1) * n];
            let mut rhs = self.d[k];
            for ((q, bound), x) in row.iter().zip(&self.active).zip(&self.x) {
                if *bound != Bound::Free {
                    rhs -= q * x;
                }
            }
            self.rhs[a] = rhs;
            for (b, &m) in self.free.iter().enumerate().take(a + 1) {
                self.factor[a * n + b] = row[m];
            }
        }
        // In-place Cholesky of the free block: L Lᵀ = Q_FF.
        for a in 0..f {
            for b in 0..=a {
                let mut sum = self.factor[a * n + b];
                for c in 0..b {
                    sum -= self.factor[a * n + c] * self.factor[b * n + c];
                }
                if a == b {
                    if sum <= 0.0 || !sum.is_finite() {
                        return Err(BoxQpError::NotPositiveDefinite);
                    }
                    self.factor[a * n + a] = sum.sqrt();
                } else {
                    self.factor[a * n + b] = sum / self.factor[b * n + b];
                }
            }
        }
        // L y = rhs, then Lᵀ x_F = y (in rhs).
        for a in 0..f {
            let mut sum = self.rhs[a];
            for c in 0..a {
                sum -= self.factor[a * n + c] * self.rhs[c];
            }
            self.rhs[a] = sum / self.factor[a * n + a];
        }
        for a in (0..f).rev() {
            let mut sum = self.rhs[a];
            for c in a + 1..f {
                sum -= self.factor[c * n + a] * self.rhs[c];
            }
            self.rhs[a] = sum / self.factor[a * n + a];
        }
        for (a, &k) in self.free.iter().enumerate() {
            self.x[k] = self.rhs[a];
        }
        Ok(())
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// min ½xᵀQx − dᵀx for a 2×2 Q, by brute force over a fine grid of the box (the reference).
    fn grid_minimum(q: [[f64; 2]; 2], d: [f64; 2], lo: f64, hi: f64) -> [f64; 2] {
        let cost = |x: [f64; 2]| {
            0.5 * (q[0][0] * x[0] * x[0] + 2.0 * q[0][1] * x[0] * x[1] + q[1][1] * x[1] * x[1])
                - d[0] * x[0]
                - d[1] * x[1]
        };
        let steps = 2000;
        let mut best = ([lo, lo], f64::INFINITY);
        for i in 0..=steps {
            for j in 0..=steps {
                let x = [
                    lo + (hi - lo) * i as f64 / steps as f64,
                    lo + (hi - lo) * j as f64 / steps as f64,
                ];
                if cost(x) < best.1 {
                    best = (x, cost(x));
                }
            }
        }
        best.0
    }

    fn problem(q: [[f64; 2]; 2], d: [f64; 2], lo: f64, hi: f64) -> BoxQp {
        let mut qp = BoxQp::new(2);
        qp.q.copy_from_slice(&[q[0][0], q[0][1], q[1][0], q[1][1]]);
        qp.d.copy_from_slice(&d);
        qp.lo.fill(lo);
        qp.hi.fill(hi);
        qp
    }

    /// min ½x² − dx on one variable in [−1, 1], from the guess `start`.
    fn scalar(d: f64, start: Bound) -> BoxQp {
        let mut qp = BoxQp::new(1);
        qp.q[0] = 1.0;
        qp.d[0] = d;
        qp.lo[0] = -1.0;
        qp.hi[0] = 1.0;
        qp.active[0] = start;
        qp
    }

    // The tolerances: x may pass its bound by 1e-9·(1 + the bound's size) = 2e-9 here and still be free;
    // a bound's force may have the wrong sign by 1e-12·(1 + |d|) ≈ 2e-12 and still hold. Inside them the
    // guess is confirmed with one solve; a tighter or looser tolerance would take a second iteration.
    #[test]
    fn a_free_variable_just_past_its_bound_within_the_tolerance_stays_free() {
        for (d, bound) in [(1.0 + 1.5e-9, 1.0), (-1.0 - 1.5e-9, -1.0)] {
            let mut qp = scalar(d, Bound::Free);
            assert_eq!(qp.solve(10, || false), Ok(1), "d = {d}");
            assert_eq!(qp.active[0], Bound::Free);
            assert_eq!(qp.x[0], bound, "clamped to the box at the end");
        }
    }

    #[test]
    fn a_free_variable_past_its_bound_beyond_the_tolerance_is_bound() {
        for (d, bound) in [(1.0 + 3e-9, Bound::Upper), (-1.0 - 3e-9, Bound::Lower)] {
            let mut qp = scalar(d, Bound::Free);
            assert_eq!(qp.solve(10, || false), Ok(2), "d = {d}");
            assert_eq!(qp.active[0], bound);
        }
    }

    #[test]
    fn a_bound_whose_force_has_the_wrong_sign_within_the_tolerance_holds() {
        for (d, start) in [
            (1.0, Bound::Upper),
            (1.0 - 1.5e-12, Bound::Upper),
            (-1.0, Bound::Lower),
            (-1.0 + 1.5e-12, Bound::Lower),
        ] {
            let mut qp = scalar(d, start);
            assert_eq!(qp.solve(10, || false), Ok(1), "d = {d}");
            assert_eq!(qp.active[0], start, "d = {d}");
        }
    }

    #[test]
    fn a_bound_whose_force_has_the_wrong_sign_beyond_the_tolerance_is_released() {
        for (d, start) in [(1.0 - 3e-12, Bound::Upper), (-1.0 + 3e-12, Bound::Lower)] {
            let mut qp = scalar(d, start);
            assert_eq!(qp.solve(10, || false), Ok(2), "d = {d}");
            assert_eq!(qp.active[0], Bound::Free);
        }
    }

    #[test]
    fn a_q_that_is_not_positive_definite_or_not_finite_is_refused() {
        for q in [-1.0, 0.0, f64::NAN, f64::INFINITY] {
            let mut qp = scalar(0.5, Bound::Free);
            qp.q[0] = q;
            assert_eq!(
                qp.solve(10, || false),
                Err(BoxQpError::NotPositiveDefinite),
                "q = {q}"
            );
        }
    }

    #[test]
    fn an_interior_optimum_is_the_unconstrained_one() {
        let mut qp = problem([[2.0, 0.5], [0.5, 1.0]], [0.3, -0.2], -1.0, 1.0);
        assert_eq!(qp.solve(10, || false), Ok(1));
        // Q x = d.
        let x = &qp.x;
        assert!((2.0 * x[0] + 0.5 * x[1] - 0.3).abs() < 1e-12);
        assert!((0.5 * x[0] + x[1] + 0.2).abs() < 1e-12);
    }

    #[test]
    fn a_coupled_problem_matches_a_brute_force_search_of_the_box() {
        let q = [[2.0, 1.8], [1.8, 2.0]];
        for d in [[5.0, -1.0], [-3.0, 4.0], [6.0, 6.0], [0.5, -7.0]] {
            let mut qp = problem(q, d, -1.0, 1.0);
            qp.solve(20, || false).expect("converges");
            let reference = grid_minimum(q, d, -1.0, 1.0);
            for k in 0..2 {
                assert!(
                    (qp.x[k] - reference[k]).abs() <= 2e-3,
                    "d {d:?}: x {:?}, grid {reference:?}",
                    qp.x
                );
            }
        }
    }

    #[test]
    fn a_right_guess_is_verified_in_one_iteration() {
        let mut qp = problem([[2.0, 0.5], [0.5, 1.0]], [10.0, 0.0], -1.0, 1.0);
        let cold = qp.solve(10, || false).expect("converges");
        let optimum = qp.x.clone();
        assert!(cold > 1, "the free start must find the bound");
        assert_eq!(
            qp.solve(10, || false),
            Ok(1),
            "started from the optimal set"
        );
        assert_eq!(qp.x, optimum);
    }

    #[test]
    fn a_wrong_guess_is_corrected() {
        let mut qp = problem([[2.0, 0.5], [0.5, 1.0]], [0.3, -0.2], -1.0, 1.0);
        qp.active.copy_from_slice(&[Bound::Upper, Bound::Lower]);
        qp.solve(10, || false).expect("converges");
        assert_eq!(qp.active, [Bound::Free, Bound::Free]);
    }

    #[test]
    fn the_stop_signal_ends_the_solve() {
        let mut qp = problem([[2.0, 0.5], [0.5, 1.0]], [10.0, 0.0], -1.0, 1.0);
        assert_eq!(qp.solve(10, || true), Err(BoxQpError::OutOfTime));
    }

    #[test]
    fn too_few_iterations_are_reported_not_returned_as_a_solution() {
        let mut qp = problem([[2.0, 0.5], [0.5, 1.0]], [10.0, 0.0], -1.0, 1.0);
        assert_eq!(qp.solve(1, || false), Err(BoxQpError::NotConverged));
    }
}
