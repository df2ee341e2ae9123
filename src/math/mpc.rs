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
//! limits. Otherwise the QP is solved within a time budget, warm-started: in the torque plan w_i = τ_i the
//! limits are boxes, and the primal-dual active-set method ([`crate::box_qp`]) starts from the moves
//! that were saturated on the last tick (or, after a tick without active limits, from those the
//! unconstrained plan violates), usually verifying the optimum with one Cholesky solve. If it does not
//! converge in a few iterations, Clarabel (interior point, which cannot be warm-started; its KKT structure
//! is built once and only q, A and b are updated in place) solves the QP from scratch. If neither solves
//! within the budget the controller falls back to the one-step law with its torque clamped to the limits,
//! and counts it.

use crate::box_qp::{Bound, BoxQp, BoxQpError};
use crate::control::{feedback_linearize, Command, Gains};
use crate::model::{saturate, solve_spd, ArmParams, Joint, JointState};
use crate::node::clock::monotonic_ns;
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

/// Active-set iterations (one Cholesky solve each) before the warm start hands over to Clarabel.
const MAX_ACTIVE_SET_ITERATIONS: usize = 16;

/// A torque this close to its limit (relative) counts as saturated when Clarabel's plan seeds the next
/// tick's active set.
const ON_LIMIT: f64 = 1e-6;

/// How one tick's command was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Solve {
    /// The unconstrained optimum was inside the limits.
    Unconstrained,
    /// Clarabel solved the QP with active limits.
    Clarabel { iterations: usize },
    /// The active-set method, warm-started from the last tick, solved it (iterations = Cholesky solves).
    ActiveSet { iterations: usize },
    /// Not solved within the budget (or both solvers failed): clamped one-step law.
    Fallback,
}

/// Counts over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MpcStats {
    pub unconstrained: u64,
    /// Ticks Clarabel solved.
    pub clarabel: u64,
    /// Ticks the warm-started active-set method solved.
    pub active_set: u64,
    pub fallbacks: u64,
    /// Most Clarabel iterations of one solve.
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
    #[error(
        "the prediction step δ = {0} s (from the gains) makes the QP's Hessian singular or overflow in \
         floating point: choose gains of a realistic size"
    )]
    Conditioning(f64),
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
    /// H = AᵀA + ρBᵀB and H⁻¹: the unconstrained optimum is H⁻¹g.
    h: DMatrix<f64>,
    h_inv: DMatrix<f64>,
    /// The QP in the torque plan, for the warm start; its active set carries over to the next tick.
    box_qp: BoxQp,
    /// Whether `box_qp.active` holds the last tick's saturated moves.
    warm_guess: bool,
    warm_start: bool,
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
        let h: DMatrix<f64> = a.transpose() * &a + b.transpose() * &b * rho;
        // H is positive definite in exact arithmetic (A is lower triangular with δ²/2 on its diagonal), but
        // a δ from extreme gains underflows it to 0 or overflows it to inf.
        let h_inv = h
            .clone()
            .cholesky()
            .map(|c| c.inverse())
            .filter(|inv| h.iter().chain(inv.iter()).all(|x| x.is_finite()))
            .ok_or(MpcError::Conditioning(delta))?;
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
            h,
            h_inv,
            box_qp: BoxQp::new(2 * n),
            warm_guess: false,
            warm_start: true,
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

    /// How long one solve may take before the law falls back.
    pub fn budget(&self) -> Duration {
        Duration::from_nanos(self.budget_ns)
    }

    pub fn delta(&self) -> f64 {
        self.delta
    }

    pub fn limit(&self) -> Option<Joint> {
        self.limit
    }

    /// Off: every tick with active limits goes straight to Clarabel (the baseline the warm start is
    /// measured against).
    pub fn set_warm_start(&mut self, on: bool) {
        self.warm_start = on;
        self.warm_guess = false;
    }

    pub fn warm_start(&self) -> bool {
        self.warm_start
    }

    /// The QP's data at this state: g per joint (in `self.g`), M, n = C + G and the feedforward θ̈d_i.
    fn prepare(
        &mut self,
        nominal: &ArmParams,
        state: &JointState,
        reference: &Trajectory,
        t: f64,
    ) -> (Matrix2<f64>, Joint, [Joint; MAX_HORIZON]) {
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
        (inertia, bias, feedforward)
    }

    /// The torque plan of the last tick: τ of move i at [2i], [2i + 1].
    pub fn plan(&self) -> &[f64] {
        &self.plan
    }

    /// The QP's cost Σ_j u_jᵀ H u_j − 2 g_jᵀ u_j of a torque plan at this state (the MPC cost J minus a
    /// constant), computed in the moves u, independently of the torque-space form the warm start uses:
    /// for checking that a solution is optimal.
    pub fn plan_cost(
        &mut self,
        nominal: &ArmParams,
        state: &JointState,
        reference: &Trajectory,
        t: f64,
        plan: &[f64],
    ) -> f64 {
        let n = self.n;
        let (inertia, bias, feedforward) = self.prepare(nominal, state, reference, t);
        let mut u = [[0.0; MAX_HORIZON]; 2];
        for i in 0..n {
            let tau = Joint::new(plan[2 * i], plan[2 * i + 1]);
            let ui = solve_spd(&inertia, &(tau - bias)) - feedforward[i];
            u[0][i] = ui[0];
            u[1][i] = ui[1];
        }
        let mut cost = 0.0;
        for j in 0..2 {
            for i in 0..n {
                for m in 0..n {
                    cost += u[j][i] * self.h[(i, m)] * u[j][m];
                }
                cost -= 2.0 * self.g[j][i] * u[j][i];
            }
        }
        cost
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
        let (inertia, bias, feedforward) = self.prepare(nominal, state, reference, t);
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
            self.warm_guess = false;
            let tau = Joint::new(self.plan[0], self.plan[1]);
            return (Command { v: first, tau }, Solve::Unconstrained);
        }
        self.deadline_ns.store(
            monotonic_ns().saturating_add(self.budget_ns),
            Ordering::Relaxed,
        );
        let warm = if self.warm_start {
            self.solve_warm(&inertia, &bias, &feedforward)
        } else {
            Warm::NotSolved
        };
        let solve = match warm {
            Warm::Solved(iterations) => Some(Solve::ActiveSet { iterations }),
            Warm::OutOfTime => None,
            Warm::NotSolved => self
                .solve(&inertia, &bias, &feedforward)
                .map(|iterations| Solve::Clarabel { iterations }),
        };
        match solve {
            Some(solve) => {
                match solve {
                    Solve::ActiveSet { .. } => self.stats.active_set += 1,
                    Solve::Clarabel { iterations } => {
                        self.stats.clarabel += 1;
                        self.stats.max_iterations = self.stats.max_iterations.max(iterations);
                    }
                    _ => {}
                }
                let tau = Joint::new(self.plan[0], self.plan[1]);
                let v = solve_spd(&inertia, &(tau - bias));
                (Command { v, tau }, solve)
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
            for j in 0..2 {
                let near = ON_LIMIT * limit[j];
                self.box_qp.active[2 * i + j] = if tau[j] >= limit[j] - near {
                    Bound::Upper
                } else if tau[j] <= -limit[j] + near {
                    Bound::Lower
                } else {
                    Bound::Free
                };
            }
        }
        self.warm_guess = true;
        Some(solver.info.iterations as usize)
    }

    /// The same QP in the torque plan w (w_i = τ_i = M (θ̈d_i + u_i) + n, so u_i = M⁻¹(w_i − o_i) with
    /// o_i = M θ̈d_i + n): min ½ wᵀ(H ⊗ S)w − dᵀw with S = M⁻ᵀM⁻¹, d = (H ⊗ S)o + (M⁻ᵀ g_i)_i, subject to
    /// −L ≤ w_i ≤ L; solved from the last tick's active set. Writes the torque plan.
    fn solve_warm(
        &mut self,
        inertia: &Matrix2<f64>,
        bias: &Joint,
        feedforward: &[Joint; MAX_HORIZON],
    ) -> Warm {
        let (n, size) = (self.n, 2 * self.n);
        let Some(limit) = self.limit else {
            return Warm::NotSolved;
        };
        let Some(m_inv) = inertia.try_inverse() else {
            return Warm::NotSolved;
        };
        let s = m_inv.transpose() * m_inv;
        let qp = &mut self.box_qp;
        for i in 0..n {
            for m in 0..n {
                let h = self.h[(i, m)];
                for a in 0..2 {
                    for b in 0..2 {
                        qp.q[(2 * i + a) * size + 2 * m + b] = h * s[(a, b)];
                    }
                }
            }
        }
        let mut offset = [0.0; 2 * MAX_HORIZON];
        for i in 0..n {
            let o = inertia * feedforward[i] + bias;
            let c = m_inv.transpose() * Joint::new(self.g[0][i], self.g[1][i]);
            for j in 0..2 {
                offset[2 * i + j] = o[j];
                qp.d[2 * i + j] = c[j];
                qp.lo[2 * i + j] = -limit[j];
                qp.hi[2 * i + j] = limit[j];
            }
        }
        for k in 0..size {
            let row = &qp.q[k * size..(k + 1) * size];
            qp.d[k] += row
                .iter()
                .zip(&offset[..size])
                .map(|(q, o)| q * o)
                .sum::<f64>();
        }
        if !self.warm_guess {
            guess_active_set(qp, &self.plan[..size]);
        }
        let deadline = &self.deadline_ns;
        let result = qp.solve(MAX_ACTIVE_SET_ITERATIONS, || {
            monotonic_ns() > deadline.load(Ordering::Relaxed)
        });
        match result {
            Ok(iterations) => {
                self.plan[..size].copy_from_slice(&qp.x);
                self.warm_guess = true;
                Warm::Solved(iterations)
            }
            // The iteration's last active set is where the next tick goes on from.
            Err(BoxQpError::OutOfTime) => {
                self.warm_guess = true;
                Warm::OutOfTime
            }
            Err(BoxQpError::NotConverged) => {
                self.warm_guess = true;
                Warm::NotSolved
            }
            Err(BoxQpError::NotPositiveDefinite) => {
                self.warm_guess = false;
                Warm::NotSolved
            }
        }
    }
}

/// What the warm start achieved.
enum Warm {
    Solved(usize),
    /// The budget ran out: no time left for Clarabel either.
    OutOfTime,
    /// Not converged (or not applicable): Clarabel takes over.
    NotSolved,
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

/// A cold start's active set: the moves the unconstrained plan (still in `plan`) pushes past a limit.
fn guess_active_set(qp: &mut BoxQp, plan: &[f64]) {
    for (k, &x) in plan.iter().enumerate() {
        qp.active[k] = if x > qp.hi[k] {
            Bound::Upper
        } else if x < qp.lo[k] {
            Bound::Lower
        } else {
            Bound::Free
        };
    }
}
