//! The controller's law, chosen by option: the seed's one-step MPC or the constrained N-step MPC.
//! Its own module so that control.rs (the seed's law) and mpc.rs (which builds on it) do not import
//! each other.

use crate::control::{horizon_of, Command, Controller};
use crate::model::{Joint, JointState};

/// The controller's law, chosen by option: the seed's one-step MPC (default, exact seed behaviour), or
/// the constrained N-step MPC of [`crate::mpc`].
pub enum Law {
    OneStep(Controller),
    Constrained {
        controller: Controller,
        mpc: Box<crate::mpc::ConstrainedMpc>,
    },
}

impl Law {
    /// The constrained law with the prediction step and weight of `controller`'s gains ([`horizon_of`]),
    /// so the N = 1 law is the one-step law.
    /// `warm_start` off: Clarabel on every tick with active limits (the baseline the warm start is
    /// measured against).
    pub fn constrained(
        controller: Controller,
        horizon: usize,
        limit: Option<Joint>,
        budget: std::time::Duration,
        warm_start: bool,
    ) -> Result<Self, crate::mpc::MpcError> {
        let (h, rho) = horizon_of(&controller.gains);
        let mut mpc = crate::mpc::ConstrainedMpc::new(horizon, h, rho, limit, budget)?;
        mpc.set_warm_start(warm_start);
        Ok(Self::Constrained {
            controller,
            mpc: Box::new(mpc),
        })
    }

    pub fn controller(&self) -> &Controller {
        match self {
            Self::OneStep(c) | Self::Constrained { controller: c, .. } => c,
        }
    }

    /// One tick at simulated time t. A step reference keeps the seed's exact law; a moving one adds the
    /// feedforward. The second value says how the constrained law found its command.
    #[inline]
    pub fn command(
        &mut self,
        state: &JointState,
        reference: &crate::trajectory::Trajectory,
        t: f64,
    ) -> (Command, Option<crate::mpc::Solve>) {
        match self {
            Self::OneStep(c) => {
                let cmd = if reference.is_step() {
                    c.command(state, &reference.at(t).theta)
                } else {
                    c.track(state, &reference.at(t))
                };
                (cmd, None)
            }
            Self::Constrained { controller, mpc } => {
                let (cmd, solve) =
                    mpc.command(&controller.nominal, &controller.gains, state, reference, t);
                (cmd, Some(solve))
            }
        }
    }
}
