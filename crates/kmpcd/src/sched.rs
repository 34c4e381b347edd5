//! Scheduling of the daemon's helper threads (Linux).
//!
//! The control loop and the plant are woken for every state and command; on a loaded machine
//! a woken thread waits for a core. A helper thread (the MCAP writer, the plant watch) that
//! holds a core when the loop or the plant wakes delays it: under the default scheduler
//! (EEVDF) a running task keeps its core for up to its slice (about a millisecond) unless
//! the running task has the `SCHED_IDLE` policy, which any waking normal task preempts at
//! once. Helpers whose work can wait a few milliseconds therefore run under `SCHED_IDLE`.

/// Puts the calling thread under `SCHED_IDLE`: it runs only when no normal thread wants its
/// core and is preempted as soon as one wakes. Needs no privilege; a thread cannot go back
/// (without `CAP_SYS_NICE`).
pub fn idle_priority() -> std::io::Result<()> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: pid 0 is the calling thread; `param` is a valid sched_param.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Applies `[realtime]` to the calling thread: its CPU (pinning) and its policy. Threads it
/// starts afterwards inherit both.
pub fn apply_realtime(config: &super::config::RealtimeConfig) -> anyhow::Result<()> {
    use super::config::SchedPolicy;
    use anyhow::Context;
    if let Some(cpu) = config.cpu {
        // SAFETY: a zeroed cpu_set_t is an empty set; CPU_SET stays inside it (cpu was
        // validated below CPU_SETSIZE); pid 0 is the calling thread.
        let r = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if r != 0 {
            return Err(std::io::Error::last_os_error())
                .with_context(|| format!("cannot pin the control loop to `realtime.cpu` = {cpu}"));
        }
    }
    let (policy, priority) = match config.policy {
        SchedPolicy::Other => return Ok(()),
        SchedPolicy::Fifo => (libc::SCHED_FIFO, config.priority),
        SchedPolicy::Rr => (libc::SCHED_RR, config.priority),
    };
    let param = libc::sched_param {
        sched_priority: priority as i32,
    };
    // SAFETY: pid 0 is the calling thread; `param` is a valid sched_param.
    if unsafe { libc::sched_setscheduler(0, policy, &param) } != 0 {
        return Err(std::io::Error::last_os_error()).with_context(|| {
            format!(
                "cannot set `realtime.policy` = {:?} at priority {priority} (needs root, \
                 CAP_SYS_NICE or an RLIMIT_RTPRIO of at least the priority)",
                config.policy
            )
        });
    }
    Ok(())
}

/// The calling thread's scheduling policy (`libc::SCHED_*`).
pub fn policy() -> i32 {
    // SAFETY: pid 0 is the calling thread.
    unsafe { libc::sched_getscheduler(0) }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cpus_of_this_thread() -> usize {
        // SAFETY: a zeroed cpu_set_t is valid; pid 0 is the calling thread.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            assert_eq!(
                libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set),
                0
            );
            libc::CPU_COUNT(&set) as usize
        }
    }

    #[test]
    fn the_loop_is_pinned_and_a_cpu_it_cannot_have_is_an_error() {
        use crate::config::RealtimeConfig;
        let pinned = std::thread::spawn(|| {
            apply_realtime(&RealtimeConfig {
                cpu: Some(0),
                ..RealtimeConfig::default()
            })
            .unwrap();
            (cpus_of_this_thread(), policy())
        })
        .join()
        .unwrap();
        assert_eq!(pinned, (1, libc::SCHED_OTHER));
        let e = std::thread::spawn(|| {
            apply_realtime(&RealtimeConfig {
                cpu: Some(libc::CPU_SETSIZE as usize - 1),
                ..RealtimeConfig::default()
            })
            .unwrap_err()
        })
        .join()
        .unwrap();
        assert!(format!("{e:#}").contains("realtime.cpu"), "{e:#}");
    }

    #[test]
    fn a_thread_goes_idle_and_the_others_do_not() {
        let before = policy();
        let inside = std::thread::spawn(|| {
            idle_priority().unwrap();
            policy()
        })
        .join()
        .unwrap();
        assert_eq!(inside, libc::SCHED_IDLE);
        assert_eq!(policy(), before, "the policy is per thread");
        assert_ne!(before, libc::SCHED_IDLE);
    }
}
