//! `--realtime`: the coordinator ticks on the wall clock.
//!
//! Tick `k` is published at its boundary `t0 + k dt` (the coordinator sleeps until then; if
//! the previous tick ran late it is published at once, and the lateness is recorded as the
//! tick's start lag). Controls are collected until `boundary + min(dt, deadline)`: a robot
//! whose control is not in by then gets the fallback control for that tick (the lockstep
//! deadline rule, with a tighter deadline), and its late control is discarded. A tick
//! *overran* when its whole handling (publish, collect, integrate, log) ended after the next
//! boundary. The run *kept real time* when no control was missed and no tick overran.
//!
//! Runs in this mode depend on timing and are **not reproducible**: which controls miss the
//! deadline changes from run to run, and with it the trajectory.

use std::time::{Duration, Instant};

use runlog::{RealtimeSummary, Samples};

/// The wall-clock schedule of a realtime run.
#[derive(Debug, Clone)]
pub struct RealtimeClock {
    period: Duration,
    deadline: Duration,
    t0: Option<(Instant, u64)>,
    ticks: u64,
    missed: u64,
    ticks_with_misses: u64,
    overruns: u64,
    start_lag: Samples,
    busy: Samples,
}

impl RealtimeClock {
    /// A schedule with period `dt` seconds and a per-tick deadline of
    /// `min(dt, deadline)`.
    pub fn new(dt: f64, deadline: Duration) -> Self {
        let period = Duration::from_secs_f64(dt);
        Self {
            period,
            deadline: deadline.min(period),
            t0: None,
            ticks: 0,
            missed: 0,
            ticks_with_misses: 0,
            overruns: 0,
            start_lag: Samples::new(),
            busy: Samples::new(),
        }
    }

    /// The boundary of tick `tick` (the first call fixes `t0 = now` for that tick).
    pub fn boundary(&mut self, tick: u64) -> Instant {
        let (t0, first) = *self.t0.get_or_insert_with(|| (Instant::now(), tick));
        let steps = u32::try_from(tick.saturating_sub(first)).unwrap_or(u32::MAX);
        t0 + self.period.saturating_mul(steps)
    }

    /// Sleeps until the boundary of `tick`; returns the boundary and how late it is now (ns).
    pub fn wait_for_tick(&mut self, tick: u64) -> (Instant, u64) {
        let boundary = self.boundary(tick);
        let now = Instant::now();
        if now < boundary {
            std::thread::sleep(boundary - now);
        }
        let lag = u64::try_from(
            Instant::now()
                .saturating_duration_since(boundary)
                .as_nanos(),
        )
        .unwrap_or(u64::MAX);
        self.start_lag.record(lag);
        (boundary, lag)
    }

    /// The collection deadline of a tick whose boundary is `boundary`, given the deadline
    /// `lockstep` the lockstep rule would use: the earlier of the two.
    pub fn deadline(&self, boundary: Instant, lockstep: Instant) -> Instant {
        (boundary + self.deadline).min(lockstep)
    }

    /// Accounts for a completely handled tick with boundary `boundary` and `missed` missing
    /// controls.
    pub fn end_tick(&mut self, boundary: Instant, missed: u64) {
        let busy = Instant::now().saturating_duration_since(boundary);
        self.busy
            .record(u64::try_from(busy.as_nanos()).unwrap_or(u64::MAX));
        self.ticks += 1;
        self.missed += missed;
        self.ticks_with_misses += u64::from(missed > 0);
        self.overruns += u64::from(busy > self.period);
    }

    /// The summary so far.
    pub fn summary(&self) -> RealtimeSummary {
        RealtimeSummary {
            period_ms: self.period.as_secs_f64() * 1e3,
            deadline_ms: self.deadline.as_secs_f64() * 1e3,
            ticks: self.ticks,
            missed_controls: self.missed,
            ticks_with_misses: self.ticks_with_misses,
            overruns: self.overruns,
            start_lag: self.start_lag.stats(),
            tick_busy: self.busy.stats(),
            kept_realtime: self.missed == 0 && self.overruns == 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_and_accounting() {
        let mut c = RealtimeClock::new(0.01, Duration::from_secs(10));
        let (b0, _) = c.wait_for_tick(0);
        c.end_tick(b0, 0);
        let (b1, _) = c.wait_for_tick(1);
        assert!(b1 - b0 == Duration::from_millis(10));
        assert!(Instant::now() >= b1);
        // The deadline is min(dt, lockstep deadline).
        assert_eq!(c.deadline(b1, b1 + Duration::from_secs(10)), b1 + c.period);
        assert_eq!(
            c.deadline(b1, b1 + Duration::from_millis(1)),
            b1 + Duration::from_millis(1)
        );
        c.end_tick(b1, 2);
        std::thread::sleep(Duration::from_millis(25));
        let b2 = c.boundary(2);
        c.end_tick(b2, 0);
        let s = c.summary();
        assert_eq!((s.ticks, s.missed_controls, s.ticks_with_misses), (3, 2, 1));
        assert!(s.overruns >= 1, "{s:?}");
        assert!(!s.kept_realtime);
    }
}
