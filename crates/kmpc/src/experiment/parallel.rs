//! The study's runs on several threads: each run is independent and deterministic, so running
//! them side by side changes nothing but the wall clock. The results come back in the order
//! of the jobs, whatever the order the threads finished them in.

use anyhow::Result;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// The threads that `--jobs 0` means: one per core.
pub(super) fn default_workers() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// `run` on each of `jobs`, on `workers` threads (at least one, at most one per job), each
/// taking the next job not yet taken. Returns the results in the order of `jobs`; on an
/// error, the error of the first failed job in that order (the threads take no new job once
/// one has failed). A panic in a run is passed on.
pub(super) fn run_in_order<J: Sync, T: Send>(
    jobs: &[J],
    workers: usize,
    run: impl Fn(&J) -> Result<T> + Sync,
) -> Result<Vec<T>> {
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let worker = || {
        let mut done = Vec::new();
        while !failed.load(Ordering::Relaxed) {
            let index = next.fetch_add(1, Ordering::Relaxed);
            let Some(job) = jobs.get(index) else { break };
            let result = run(job);
            if result.is_err() {
                failed.store(true, Ordering::Relaxed);
            }
            done.push((index, result));
        }
        done
    };
    let mut slots: Vec<Option<Result<T>>> = (0..jobs.len()).map(|_| None).collect();
    std::thread::scope(|scope| {
        let threads: Vec<_> = (0..workers.clamp(1, jobs.len().max(1)))
            .map(|_| scope.spawn(worker))
            .collect();
        for thread in threads {
            let done = thread
                .join()
                .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
            for (index, result) in done {
                slots[index] = Some(result);
            }
        }
    });
    // a job is taken only after every job before it, and a taken job is finished: so the
    // first failure comes before every job not run
    let mut results = Vec::with_capacity(jobs.len());
    for slot in slots {
        match slot {
            Some(Ok(result)) => results.push(result),
            Some(Err(error)) => return Err(error),
            None => unreachable!("a job is skipped only after an earlier one failed"),
        }
    }
    Ok(results)
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::bail;

    #[test]
    fn results_come_back_in_the_order_of_the_jobs_on_any_number_of_threads() {
        let jobs: Vec<u64> = (0..97).collect();
        // later jobs finish first: a job's work falls with its index
        let run = |&j: &u64| -> Result<u64> {
            let spin = (97 - j) * 2_000;
            let mut x = j;
            for i in 0..spin {
                x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(i));
            }
            let _ = x;
            Ok(j * j)
        };
        let expected: Vec<u64> = jobs.iter().map(|j| j * j).collect();
        for workers in [0, 1, 2, 3, 8, 200] {
            assert_eq!(
                run_in_order(&jobs, workers, run).unwrap(),
                expected,
                "{workers}"
            );
        }
        assert!(run_in_order(&[] as &[u64], 2, run).unwrap().is_empty());
    }

    #[test]
    fn the_first_failed_job_in_order_is_the_error() {
        let jobs: Vec<u32> = (0..50).collect();
        let run = |&j: &u32| -> Result<u32> {
            if j == 7 || j == 30 {
                bail!("job {j} failed");
            }
            Ok(j)
        };
        for workers in [1, 2, 4] {
            let err = run_in_order(&jobs, workers, run).unwrap_err();
            assert_eq!(err.to_string(), "job 7 failed", "{workers}");
        }
    }
}
