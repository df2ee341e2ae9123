//! The tracking error e = θd − θ of a run, one definition for the report, the sweep's score, the laws'
//! comparison and the figures: per joint (RMS, largest |e_j|, final e_j) and as the norm over both joints
//! (|e| = hypot(e1, e2): RMS, largest, final), each named for which it is. Running sums, so that a long run
//! keeps no trajectory.

/// e = θd − θ, rad.
pub fn error(theta_d: [f64; 2], theta: [f64; 2]) -> [f64; 2] {
    [theta_d[0] - theta[0], theta_d[1] - theta[1]]
}

/// |e| over both joints, rad.
pub fn norm(e: [f64; 2]) -> f64 {
    e[0].hypot(e[1])
}

/// The running figures of e over the ticks [`TrackingError::add`] saw.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TrackingError {
    count: u64,
    sum_sq: [f64; 2],
    max_abs: [f64; 2],
    last: [f64; 2],
    norm_sum_sq: f64,
    norm_max: f64,
    norm_last: f64,
}

impl TrackingError {
    pub fn add(&mut self, e: [f64; 2]) {
        self.count += 1;
        for ((sum_sq, max_abs), e) in self.sum_sq.iter_mut().zip(&mut self.max_abs).zip(e) {
            *sum_sq += e * e;
            *max_abs = max_abs.max(e.abs());
        }
        self.last = e;
        let norm = norm(e);
        self.norm_sum_sq += norm * norm;
        self.norm_max = self.norm_max.max(norm);
        self.norm_last = norm;
    }

    /// Ticks seen.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// RMS of e_j per joint (0 for no tick).
    pub fn rms_per_joint(&self) -> [f64; 2] {
        let n = self.count.max(1) as f64;
        self.sum_sq.map(|s| (s / n).sqrt())
    }

    /// Largest |e_j| per joint.
    pub fn max_abs_per_joint(&self) -> [f64; 2] {
        self.max_abs
    }

    /// e at the last tick.
    pub fn final_per_joint(&self) -> [f64; 2] {
        self.last
    }

    /// RMS of |e| (0 for no tick).
    pub fn rms_norm(&self) -> f64 {
        (self.norm_sum_sq / self.count.max(1) as f64).sqrt()
    }

    /// Largest |e|.
    pub fn max_norm(&self) -> f64 {
        self.norm_max
    }

    /// |e| at the last tick.
    pub fn final_norm(&self) -> f64 {
        self.norm_last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn per_joint_and_norm_figures_of_known_errors() {
        let mut t = TrackingError::default();
        for e in [[3.0, -4.0], [0.0, 0.0], [-1.0, 0.0]] {
            t.add(e);
        }
        assert_eq!(t.count(), 3);
        assert_eq!(
            t.rms_per_joint(),
            [(10.0f64 / 3.0).sqrt(), (16.0f64 / 3.0).sqrt()]
        );
        assert_eq!(t.max_abs_per_joint(), [3.0, 4.0]);
        assert_eq!(t.final_per_joint(), [-1.0, 0.0]);
        assert_eq!(t.rms_norm(), (26.0f64 / 3.0).sqrt());
        assert_eq!(t.max_norm(), 5.0);
        assert_eq!(t.final_norm(), 1.0);
    }

    #[test]
    fn no_tick_is_no_error() {
        let t = TrackingError::default();
        assert_eq!((t.rms_norm(), t.rms_per_joint()), (0.0, [0.0; 2]));
    }
}
