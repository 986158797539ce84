//! `CLOCK_MONOTONIC` time and absolute-deadline pacing (`clock_nanosleep(TIMER_ABSTIME)`).
//!
//! Relative sleeps drift by the time spent between them; absolute deadlines do not. A loop that
//! falls behind skips the periods it missed (and counts them) instead of catching up in a burst.

const NS_PER_S: u64 = 1_000_000_000;

/// `CLOCK_MONOTONIC` in nanoseconds. The same clock in every process of a host, so timestamps
/// can travel between processes.
#[inline]
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * NS_PER_S + ts.tv_nsec as u64
}

/// CPU time this process has used so far (user + system, all threads), seconds.
pub fn cpu_seconds() -> f64 {
    // SAFETY: an all-zero rusage is a valid value to be overwritten.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `usage` is a valid, writable rusage; RUSAGE_SELF always exists.
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) } != 0 {
        return f64::NAN;
    }
    let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    s(usage.ru_utime) + s(usage.ru_stime)
}

/// A `timespec` for `ns` nanoseconds.
#[inline]
pub fn timespec_from_ns(ns: u64) -> libc::timespec {
    libc::timespec {
        tv_sec: (ns / NS_PER_S) as libc::time_t,
        tv_nsec: (ns % NS_PER_S) as libc::c_long,
    }
}

/// How [`sleep_until_ns`] ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sleep {
    /// The deadline has passed.
    Reached,
    /// A signal interrupted the sleep before the deadline.
    Interrupted,
}

/// Sleeps until `CLOCK_MONOTONIC` reaches `deadline_ns` (absolute). Returns at once if it has
/// passed. A signal ends the sleep early with [`Sleep::Interrupted`], so that the caller can
/// look at its shutdown flag.
#[inline]
pub fn sleep_until_ns(deadline_ns: u64) -> Sleep {
    let ts = timespec_from_ns(deadline_ns);
    // SAFETY: valid timespec pointer; a null remainder is allowed with TIMER_ABSTIME.
    let rc = unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        )
    };
    if rc == libc::EINTR {
        Sleep::Interrupted
    } else {
        Sleep::Reached
    }
}

/// A periodic clock with absolute deadlines that skips missed periods.
#[derive(Clone, Debug)]
pub struct Pacer {
    period_ns: u64,
    next_ns: u64,
    overruns: u64,
}

impl Pacer {
    /// A pacer whose first deadline is one period after `start_ns`.
    pub fn new(period_ns: u64, start_ns: u64) -> Self {
        let period_ns = period_ns.max(1);
        Self {
            period_ns,
            next_ns: start_ns + period_ns,
            overruns: 0,
        }
    }

    /// The period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The next deadline, ns (`CLOCK_MONOTONIC`).
    pub fn deadline_ns(&self) -> u64 {
        self.next_ns
    }

    /// Periods missed so far.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Moves to the next deadline, given the time `now_ns` at which the current period's work
    /// ended. If `now_ns` is already past one or more further deadlines, those periods are
    /// skipped and counted; returns how many were skipped in this call.
    pub fn advance(&mut self, now_ns: u64) -> u64 {
        let mut skipped = 0;
        if now_ns > self.next_ns {
            // Deadlines strictly before `now` that the loop can no longer meet.
            skipped = (now_ns - self.next_ns) / self.period_ns;
            self.overruns += skipped;
        }
        self.next_ns += (skipped + 1) * self.period_ns;
        skipped
    }

    /// Sleeps until the current deadline (see [`sleep_until_ns`]).
    pub fn sleep(&self) -> Sleep {
        sleep_until_ns(self.next_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_moves_forward() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(b >= a);
    }

    #[test]
    fn sleeping_until_a_past_deadline_returns_at_once() {
        assert_eq!(sleep_until_ns(0), Sleep::Reached);
        let t = monotonic_ns() + 1_000_000;
        assert_eq!(sleep_until_ns(t), Sleep::Reached);
        assert!(monotonic_ns() >= t);
    }

    #[test]
    fn pacer_skips_missed_periods() {
        let mut p = Pacer::new(1000, 0);
        assert_eq!(p.deadline_ns(), 1000);
        // On time: next deadline one period on.
        assert_eq!(p.advance(900), 0);
        assert_eq!(p.deadline_ns(), 2000);
        // Woke exactly at the deadline: not a miss.
        assert_eq!(p.advance(2000), 0);
        assert_eq!(p.deadline_ns(), 3000);
        // Finished the period at 5500: deadlines 3000, 4000 and 5000 have passed; the work of
        // the 3000 period is done late, 4000 and 5000 are skipped.
        assert_eq!(p.advance(5500), 2);
        assert_eq!(p.deadline_ns(), 6000);
        assert_eq!(p.overruns(), 2);
    }

    #[test]
    fn timespec_conversion() {
        let ts = timespec_from_ns(3_000_000_123);
        assert_eq!(ts.tv_sec, 3);
        assert_eq!(ts.tv_nsec, 123);
    }
}
