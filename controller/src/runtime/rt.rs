//! Optional real-time set-up: SCHED_FIFO, CPU pinning, mlockall. Each degrades to a warning.

/// What to ask of the operating system.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RtOptions {
    /// SCHED_FIFO priority (1-99).
    pub priority: Option<i32>,
    /// CPU to pin the process to.
    pub cpu: Option<usize>,
    /// Lock current and future memory (`mlockall(MCL_CURRENT | MCL_FUTURE)`).
    pub mlockall: bool,
}

/// What the operating system granted.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RtReport {
    /// SCHED_FIFO is in effect with this priority.
    pub fifo_priority: Option<i32>,
    /// Pinned to this CPU.
    pub cpu: Option<usize>,
    /// Memory is locked.
    pub mlocked: bool,
    /// One message per request the system refused.
    pub warnings: Vec<String>,
}

impl RtOptions {
    /// Applies the options to the calling thread / process. Never fails: refusals become
    /// warnings in the report (also logged with `tracing::warn!`).
    pub fn apply(&self) -> RtReport {
        let mut r = RtReport::default();
        if self.mlockall {
            // SAFETY: plain syscall.
            if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
                r.mlocked = true;
            } else {
                r.warnings.push(format!(
                    "mlockall refused ({}); memory may be paged",
                    std::io::Error::last_os_error()
                ));
            }
        }
        if let Some(cpu) = self.cpu {
            // SAFETY: a zeroed cpu_set_t is empty; CPU_SET stays in bounds for cpu < CPU_SETSIZE.
            let rc = unsafe {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                if cpu < libc::CPU_SETSIZE as usize {
                    libc::CPU_SET(cpu, &mut set);
                    libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
                } else {
                    -1
                }
            };
            if rc == 0 {
                r.cpu = Some(cpu);
            } else {
                r.warnings.push(format!(
                    "pinning to CPU {cpu} refused ({}); running unpinned",
                    std::io::Error::last_os_error()
                ));
            }
        }
        if let Some(prio) = self.priority {
            let param = libc::sched_param {
                sched_priority: prio,
            };
            // SAFETY: valid sched_param pointer.
            if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
                r.fifo_priority = Some(prio);
            } else {
                r.warnings.push(format!(
                    "SCHED_FIFO priority {prio} refused ({}); running with the default scheduler",
                    std::io::Error::last_os_error()
                ));
            }
        }
        for w in &r.warnings {
            tracing::warn!("{w}");
        }
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_requested_nothing_done() {
        let r = RtOptions::default().apply();
        assert_eq!(r, RtReport::default());
    }

    #[test]
    fn impossible_requests_degrade_to_warnings() {
        let r = RtOptions {
            priority: Some(1000),
            cpu: Some(100_000),
            mlockall: false,
        }
        .apply();
        assert_eq!(r.fifo_priority, None);
        assert_eq!(r.cpu, None);
        assert_eq!(r.warnings.len(), 2);
    }
}
