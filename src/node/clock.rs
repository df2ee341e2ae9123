//! The clock every stamp is on (CLOCK_MONOTONIC), tick times, and absolute-deadline sleeping.

/// CLOCK_MONOTONIC in ns: the time base of every stamp in every sample.
#[inline]
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Tick period in seconds from ns, correctly rounded (so 1_000_000 ns is exactly the literal 1e-3).
#[inline]
pub fn period_s(period_ns: u64) -> f64 {
    period_ns as f64 / 1e9
}

/// Nominal time of tick k; computed as k·T (not by accumulation) so every process agrees.
#[inline]
pub fn tick_time(tick: u64, period: f64) -> f64 {
    tick as f64 * period
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `deadline_ns` (no drift, restarts on EINTR).
#[inline]
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: valid timespec, null remainder is allowed with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    #[test]
    fn the_monotonic_clock_advances_with_elapsed_time() {
        // Instant first and last: the monotonic readings lie inside its interval.
        let began = Instant::now();
        let t0 = monotonic_ns();
        std::thread::sleep(Duration::from_millis(5));
        let t1 = monotonic_ns();
        let elapsed = began.elapsed();
        let advanced = t1 - t0;
        assert!(advanced >= 5_000_000, "advanced {advanced} ns in 5 ms");
        assert!(
            advanced as u128 <= elapsed.as_nanos() + 1_000_000,
            "advanced {advanced} ns in {elapsed:?}"
        );
    }

    #[test]
    fn sleeping_until_an_absolute_time_wakes_at_that_time_not_before() {
        let began = Instant::now();
        let deadline = monotonic_ns() + 30_000_000;
        sleep_until_ns(deadline);
        let woke = monotonic_ns();
        assert!(woke >= deadline, "woke {} ns early", deadline - woke);
        let elapsed = began.elapsed();
        assert!(
            elapsed >= Duration::from_millis(30) && elapsed < Duration::from_secs(1),
            "slept {elapsed:?} for 30 ms"
        );
    }

    #[test]
    fn a_deadline_in_the_past_returns_at_once() {
        let began = Instant::now();
        sleep_until_ns(monotonic_ns().saturating_sub(1_000_000_000));
        assert!(began.elapsed() < Duration::from_millis(100));
    }

    #[test]
    fn period_in_seconds_is_the_correctly_rounded_quotient() {
        assert_eq!(period_s(1_000_000), 1e-3);
        assert_eq!(period_s(250_000), 0.00025);
        assert_eq!(period_s(1_000_000_000), 1.0);
    }
}
