//! Constrained multi-step MPC on the feedback-linearized arm (two double integrators θ̈ = v), with the
//! actuators' torque limits as constraints.
//!
//! The seed's one-step MPC holds one v over its horizon h and weighs e(t+h)² + ρ ė(t+h)². This law plans
//! N moves v_0 … v_{N−1}, each held for δ = h, and weighs the same terms at every prediction point t + iδ,
//! i = 1 … N, against the reference there (so a moving reference is anticipated):
//!
//! ```text
//! J = Σ_joints Σ_{i=1..N} (θd(t+iδ) − θ_i)² + ρ (θ̇d(t+iδ) − θ̇_i)²
//! ```
//!
//! It is solved in error coordinates, v_i = θ̈d(t + iδ) + u_i (the reference's acceleration as
//! feedforward, u the correction), so for N = 1 it is exactly the seed's cost and, without active limits,
//! the one-step law (with its feedforward for a moving reference). The limits
//! |τ| ≤ L become linear constraints on each move through τ = M(θ) v + C + G, with M, C, G frozen at the
//! current state (exact for the move that is applied, an approximation for the later ones): 4N linear
//! inequalities on the 2N moves, solved as a QP by Clarabel.
//!
//! Each tick: the unconstrained optimum (a precomputed N×N solve) is used if its torques are inside the
//! limits; otherwise Clarabel solves the QP within a time budget. Clarabel is an interior-point method and
//! cannot be warm-started from the last plan; what carries over between ticks is the solver itself (its
//! KKT structure and buffers): only q, A and b are updated in place. If it does not solve within the budget
//! the controller falls back to the one-step law with its torque clamped to the limits, and counts it.

use crate::control::{feedback_linearize, Command, Gains};
use crate::model::{solve_spd, ArmParams, Joint, JointState};
use crate::plant_model::saturate;
use crate::timing::monotonic_ns;
use crate::trajectory::Trajectory;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultInfo, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, Matrix2};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Longest horizon: bounds the stack scratch of the per-tick errors and feedforward (no heap on the
/// tick path).
pub const MAX_HORIZON: usize = 50;

/// Interior-point iterations before Clarabel gives up (the time budget usually comes first).
const MAX_ITERATIONS: u32 = 50;

/// How one tick's command was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Solve {
    /// The unconstrained optimum was inside the limits.
    Unconstrained,
    /// Clarabel solved the QP with active limits.
    Solver { iterations: usize },
    /// Clarabel did not solve within its budget (or failed): clamped one-step law.
    Fallback,
}

/// Counts over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MpcStats {
    pub unconstrained: u64,
    pub solver: u64,
    pub fallbacks: u64,
    pub max_iterations: usize,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MpcError {
    #[error("horizon N = {0} must be between 1 and {MAX_HORIZON}")]
    Horizon(usize),
    #[error("prediction step δ = {0} s must be a positive finite number")]
    Step(f64),
    #[error("weight ρ = {0} must be a finite number ≥ 0")]
    Rho(f64),
    #[error("torque limit {0} N·m must be a positive finite number")]
    Limit(f64),
    #[error("cannot set up the QP solver: {0}")]
    Solver(String),
}

pub struct ConstrainedMpc {
    n: usize,
    delta: f64,
    rho: f64,
    /// |τ_j| ≤ limit[j]; None: unconstrained N-step MPC.
    limit: Option<Joint>,
    /// Prediction matrices (N×N, lower triangular): θ_i − (θ + iδθ̇) = A v, θ̇_i − θ̇ = B v.
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    /// H⁻¹ for H = AᵀA + ρBᵀB: the unconstrained optimum is H⁻¹g.
    h_inv: DMatrix<f64>,
    /// Per-tick data, sized once: g per joint, the torque plan, the QP's q, A values and b.
    g: [Vec<f64>; 2],
    plan: Vec<f64>,
    q: Vec<f64>,
    a_values: Vec<f64>,
    b_values: Vec<f64>,
    /// The QP solver, built once; None without limits (the unconstrained optimum is always feasible).
    solver: Option<Box<DefaultSolver<f64>>>,
    /// Per-solve budget, and the CLOCK_MONOTONIC time at which the current solve must stop (read by
    /// the solver's termination callback).
    budget_ns: u64,
    deadline_ns: Arc<AtomicU64>,
    pub stats: MpcStats,
}

// The loops index several arrays by the same move number; iterators would hide that.
#[allow(clippy::needless_range_loop)]
impl ConstrainedMpc {
    /// N moves of δ seconds each; ρ weighs the velocity error (the seed's design gives δ = h and ρ).
    pub fn new(
        horizon: usize,
        delta: f64,
        rho: f64,
        limit: Option<Joint>,
        budget: Duration,
    ) -> Result<Self, MpcError> {
        if !(1..=MAX_HORIZON).contains(&horizon) {
            return Err(MpcError::Horizon(horizon));
        }
        if !(delta.is_finite() && delta > 0.0) {
            return Err(MpcError::Step(delta));
        }
        if !(rho.is_finite() && rho >= 0.0) {
            return Err(MpcError::Rho(rho));
        }
        if let Some(l) = limit {
            for &v in l.iter() {
                if !(v.is_finite() && v > 0.0) {
                    return Err(MpcError::Limit(v));
                }
            }
        }
        let n = horizon;
        let a = DMatrix::from_fn(n, n, |row, m| {
            let i = row + 1;
            if m < i {
                delta * delta * ((i - m) as f64 - 0.5)
            } else {
                0.0
            }
        });
        let b = DMatrix::from_fn(n, n, |row, m| if m <= row { delta } else { 0.0 });
        let h = a.transpose() * &a + b.transpose() * &b * rho;
        // H is positive definite: A is lower triangular with δ²/2 on its diagonal.
        let h_inv = h
            .clone()
            .cholesky()
            .expect("AᵀA + ρBᵀB is positive definite")
            .inverse();
        let deadline_ns = Arc::new(AtomicU64::new(0));
        let solver = match limit {
            Some(l) => Some(Box::new(build_solver(n, &h, l, &deadline_ns)?)),
            None => None,
        };
        Ok(Self {
            n,
            delta,
            rho,
            limit,
            a,
            b,
            h_inv,
            g: [vec![0.0; n], vec![0.0; n]],
            plan: vec![0.0; 2 * n],
            q: vec![0.0; 2 * n],
            a_values: vec![0.0; 8 * n],
            b_values: vec![0.0; 4 * n],
            solver,
            budget_ns: budget.as_nanos().min(u64::MAX as u128) as u64,
            deadline_ns,
            stats: MpcStats::default(),
        })
    }

    pub fn horizon(&self) -> usize {
        self.n
    }

    pub fn delta(&self) -> f64 {
        self.delta
    }

    pub fn limit(&self) -> Option<Joint> {
        self.limit
    }

    /// One tick: the first move of the optimal plan, realized through the nominal model.
    pub fn command(
        &mut self,
        nominal: &ArmParams,
        gains: &Gains,
        state: &JointState,
        reference: &Trajectory,
        t: f64,
    ) -> (Command, Solve) {
        let n = self.n;
        // In error coordinates e = θd − θ with v_i = θ̈d(t + iδ) + u_i, the error of the free response
        // (u = 0) is e + sė: g_j = Aᵀ e_θ + ρ Bᵀ e_ω. For a step reference θ̈d = 0 and u = v.
        let now = reference.at(t);
        let (e, de) = (now.theta - state.theta, now.omega - state.omega);
        let mut e_theta = [[0.0; MAX_HORIZON]; 2];
        let mut e_omega = [[0.0; MAX_HORIZON]; 2];
        let mut feedforward = [Joint::zeros(); MAX_HORIZON];
        for row in 0..n {
            let i = (row + 1) as f64;
            feedforward[row] = reference.at(t + row as f64 * self.delta).accel;
            for j in 0..2 {
                e_theta[j][row] = e[j] + i * self.delta * de[j];
                e_omega[j][row] = de[j];
            }
        }
        for j in 0..2 {
            for m in 0..n {
                self.g[j][m] = (m..n)
                    .map(|row| {
                        self.a[(row, m)] * e_theta[j][row]
                            + self.rho * self.b[(row, m)] * e_omega[j][row]
                    })
                    .sum();
            }
        }
        let inertia = nominal.inertia(&state.theta);
        let bias = nominal.coriolis(&state.theta, &state.omega) + nominal.gravity(&state.theta);
        // Unconstrained optimum u_j = H⁻¹ g_j; its torques τ_i = M (θ̈d_i + u_i) + n.
        let mut feasible = true;
        let mut first = Joint::zeros();
        for i in 0..n {
            let mut v = feedforward[i];
            for j in 0..2 {
                v[j] += (0..n)
                    .map(|m| self.h_inv[(i, m)] * self.g[j][m])
                    .sum::<f64>();
            }
            let tau = inertia * v + bias;
            feasible &= saturate(&tau, self.limit) == tau;
            self.plan[2 * i] = tau[0];
            self.plan[2 * i + 1] = tau[1];
            if i == 0 {
                first = v;
            }
        }
        if feasible {
            self.stats.unconstrained += 1;
            let tau = Joint::new(self.plan[0], self.plan[1]);
            return (Command { v: first, tau }, Solve::Unconstrained);
        }
        match self.solve(&inertia, &bias, &feedforward) {
            Some(iterations) => {
                self.stats.solver += 1;
                self.stats.max_iterations = self.stats.max_iterations.max(iterations);
                let tau = Joint::new(self.plan[0], self.plan[1]);
                let v = solve_spd(&inertia, &(tau - bias));
                (Command { v, tau }, Solve::Solver { iterations })
            }
            None => {
                self.stats.fallbacks += 1;
                let v = if reference.is_step() {
                    gains.synthetic_input(state, &reference.at(t).theta)
                } else {
                    gains.tracking_input(state, &reference.at(t))
                };
                let tau = saturate(&feedback_linearize(nominal, state, &v), self.limit);
                let v = solve_spd(&inertia, &(tau - bias));
                (Command { v, tau }, Solve::Fallback)
            }
        }
    }

    /// The QP in the moves z = (u_0, u_1, …) (joint-interleaved): min ½ zᵀ(2H ⊗ I₂)z − 2gᵀz subject to
    /// ±(M (θ̈d_i + u_i) + n) ≤ L. Writes the torque plan; returns Clarabel's iterations, or None if it
    /// did not solve within the budget.
    fn solve(
        &mut self,
        inertia: &Matrix2<f64>,
        bias: &Joint,
        feedforward: &[Joint; MAX_HORIZON],
    ) -> Option<usize> {
        let n = self.n;
        let limit = self.limit?;
        for i in 0..n {
            for j in 0..2 {
                self.q[2 * i + j] = -2.0 * self.g[j][i];
            }
            for c in 0..2 {
                // Column 2i+c holds rows 4i..4i+3: M[0][c], M[1][c], −M[0][c], −M[1][c].
                let col = 4 * (2 * i + c);
                self.a_values[col] = inertia[(0, c)];
                self.a_values[col + 1] = inertia[(1, c)];
                self.a_values[col + 2] = -inertia[(0, c)];
                self.a_values[col + 3] = -inertia[(1, c)];
            }
            let offset = inertia * feedforward[i] + bias;
            for r in 0..2 {
                self.b_values[4 * i + r] = limit[r] - offset[r];
                self.b_values[4 * i + 2 + r] = limit[r] + offset[r];
            }
        }
        self.deadline_ns.store(
            monotonic_ns().saturating_add(self.budget_ns),
            Ordering::Relaxed,
        );
        let solver = self.solver.as_mut()?;
        solver.update_q(&self.q).ok()?;
        solver.update_A(&self.a_values).ok()?;
        solver.update_b(&self.b_values).ok()?;
        solver.solve();
        if solver.solution.status != SolverStatus::Solved {
            return None;
        }
        for i in 0..n {
            let u = Joint::new(solver.solution.x[2 * i], solver.solution.x[2 * i + 1]);
            let tau = inertia * (feedforward[i] + u) + bias;
            // Interior-point solutions sit on the boundary only to within the tolerance.
            let tau = saturate(&tau, Some(limit));
            self.plan[2 * i] = tau[0];
            self.plan[2 * i + 1] = tau[1];
        }
        Some(solver.info.iterations as usize)
    }
}

/// Builds the QP once with the sparsity it keeps: P = 2H per joint (upper triangle), A with the 2×2
/// blocks of ±M per move, 4N non-negative slacks.
fn build_solver(
    n: usize,
    h: &DMatrix<f64>,
    limit: Joint,
    deadline_ns: &Arc<AtomicU64>,
) -> Result<DefaultSolver<f64>, MpcError> {
    let size = 2 * n;
    let (mut colptr, mut rowval, mut nzval) = (vec![0], Vec::new(), Vec::new());
    for col in 0..size {
        let (m, j) = (col / 2, col % 2);
        for i in 0..=m {
            rowval.push(2 * i + j);
            nzval.push(2.0 * h[(i, m)]);
        }
        colptr.push(rowval.len());
    }
    let p = CscMatrix::new(size, size, colptr, rowval, nzval);
    let (mut colptr, mut rowval) = (vec![0], Vec::new());
    for col in 0..size {
        let i = col / 2;
        rowval.extend([4 * i, 4 * i + 1, 4 * i + 2, 4 * i + 3]);
        colptr.push(rowval.len());
    }
    // Any non-singular M gives the structure; the values are replaced every tick.
    let nzval = (0..size).flat_map(|_| [1.0, 0.5, -1.0, -0.5]).collect();
    let a = CscMatrix::new(4 * n, size, colptr, rowval, nzval);
    let b: Vec<f64> = (0..n)
        .flat_map(|_| [limit[0], limit[1], limit[0], limit[1]])
        .collect();
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .max_iter(MAX_ITERATIONS)
        .iterative_refinement_enable(false)
        .build()
        .map_err(|e| MpcError::Solver(format!("{e:?}")))?;
    let mut solver = DefaultSolver::new(
        &p,
        &vec![0.0; size],
        &a,
        &b,
        &[SupportedConeT::NonnegativeConeT(4 * n)],
        settings,
    )
    .map_err(|e| MpcError::Solver(format!("{e:?}")))?;
    // The budget is checked here, not with Clarabel's time_limit: that one counts the setup time and
    // every data update since the solver was built, so it shrinks tick after tick.
    let deadline = Arc::clone(deadline_ns);
    solver.set_termination_callback(move |_info: &DefaultInfo<f64>| {
        monotonic_ns() > deadline.load(Ordering::Relaxed)
    });
    Ok(solver)
}
