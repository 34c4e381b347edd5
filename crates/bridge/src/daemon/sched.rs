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

/// The calling thread's scheduling policy (`libc::SCHED_*`).
pub fn policy() -> i32 {
    // SAFETY: pid 0 is the calling thread.
    unsafe { libc::sched_getscheduler(0) }
}

#[cfg(test)]
mod tests {
    use super::*;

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
