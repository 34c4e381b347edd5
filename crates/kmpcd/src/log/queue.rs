//! The bounded queues between the control loop and a helper thread (the log writer, the live
//! view): a record is put on one without waiting, and when the queue is full (or its thread
//! is gone) it is dropped and counted instead. No system call, no lock.
//!
//! [`DrainThread`] is such a helper thread: a record queue and a plan queue in front of it,
//! a start handshake (the thread sets itself up, opening its file or its server, and `start`
//! returns that outcome), and an end (the queues closed, the thread woken and joined) on
//! [`DrainThread::finish`] or on drop.
use super::plan::{PlanReceiver, PlanSender, plan_queue};
use anyhow::{Context, Result, anyhow};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;

/// Queues `record` on `tx` without waiting; a full or closed queue adds one to `dropped`.
/// Without a queue (`None`: already finished) nothing happens.
pub fn send_or_count<T>(tx: Option<&SyncSender<T>>, record: T, dropped: &AtomicU64) {
    if let Some(tx) = tx {
        match tx.try_send(record) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// What a [`DrainThread`] drains: the records, the plans, and the counter of drops (to which
/// a thread that gives up adds what it discards).
pub struct Inbox<T> {
    /// The records, in the order they were queued.
    pub records: Receiver<T>,
    /// The plans.
    pub plans: PlanReceiver,
    /// Records dropped.
    pub dropped: Arc<AtomicU64>,
}

/// A helper thread that drains queues the control loop fills without waiting (module docs);
/// its work returns `R`.
pub struct DrainThread<T, R> {
    tx: Option<SyncSender<T>>,
    plans: Option<PlanSender>,
    dropped: Arc<AtomicU64>,
    thread: Option<JoinHandle<Result<R>>>,
    what: &'static str,
}

/// The sizes of a [`DrainThread`]'s queues.
#[derive(Debug, Clone, Copy)]
pub struct Queues {
    /// Records the record queue holds.
    pub records: usize,
    /// Plan buffers.
    pub plans: usize,
    /// The most points of a plan.
    pub plan_points: usize,
}

impl<T: Send + 'static, R: Send + 'static> DrainThread<T, R> {
    /// Starts the thread `name` (`what` names it in errors): `setup` runs on it first, and its
    /// outcome (`I`, or its error) is what `start` returns; then `serve` drains the queues
    /// with the state `setup` made, until they are closed and empty.
    pub fn start<I: Send + 'static, S>(
        name: &str,
        what: &'static str,
        queues: Queues,
        setup: impl FnOnce() -> Result<(I, S)> + Send + 'static,
        serve: impl FnOnce(S, &Inbox<T>) -> Result<R> + Send + 'static,
    ) -> Result<(Self, I)> {
        let (tx, records) = sync_channel::<T>(queues.records);
        let (plans, plan_rx) = plan_queue(queues.plans, queues.plan_points);
        let (ready_tx, ready_rx) = sync_channel::<Result<I>>(1);
        let dropped = Arc::new(AtomicU64::new(0));
        let inbox = Inbox {
            records,
            plans: plan_rx,
            dropped: dropped.clone(),
        };
        let thread = std::thread::Builder::new()
            .name(name.into())
            .spawn(move || -> Result<R> {
                let state = match setup() {
                    Ok((ready, state)) => {
                        let _ = ready_tx.send(Ok(ready));
                        state
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(anyhow!("{e:#}")));
                        return Err(e);
                    }
                };
                serve(state, &inbox)
            })
            .with_context(|| format!("cannot start {what}"))?;
        let ready = match ready_rx.recv() {
            Ok(Ok(ready)) => ready,
            Ok(Err(e)) => {
                let _ = thread.join();
                return Err(e);
            }
            Err(_) => {
                let how = match thread.join() {
                    Ok(Ok(_)) => "without an error".to_string(),
                    Ok(Err(e)) => format!("{e:#}"),
                    Err(_) => "in a panic".to_string(),
                };
                return Err(anyhow!("{what} ended early: {how}"));
            }
        };
        let drain = Self {
            tx: Some(tx),
            plans: Some(plans),
            dropped,
            thread: Some(thread),
            what,
        };
        Ok((drain, ready))
    }

    /// Queues a record without waiting; a full queue counts a drop.
    pub fn send(&self, record: T) {
        send_or_count(self.tx.as_ref(), record, &self.dropped);
    }

    /// Queues a plan without waiting (dropped and counted without a free buffer).
    pub fn send_plan(
        &self,
        log_ns: u64,
        stamp_ns: u64,
        k: u64,
        points: impl IntoIterator<Item = [f64; 3]>,
    ) {
        if let Some(p) = &self.plans {
            p.send(log_ns, stamp_ns, k, points);
        }
    }

    /// Counts a record dropped without queueing it.
    pub fn count_drop(&self) {
        self.dropped.fetch_add(1, Ordering::Relaxed);
    }

    /// Records dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// The counter of dropped records (it outlives the thread).
    pub fn dropped_counter(&self) -> Arc<AtomicU64> {
        self.dropped.clone()
    }

    /// Plans dropped so far.
    pub fn plans_dropped(&self) -> u64 {
        self.plans.as_ref().map_or(0, PlanSender::dropped)
    }

    /// Closes the queues and wakes the thread: it drains what is left and ends.
    fn close(&mut self) -> Option<JoinHandle<Result<R>>> {
        self.tx.take();
        self.plans.take();
        let thread = self.thread.take();
        if let Some(t) = &thread {
            t.thread().unpark();
        }
        thread
    }

    /// Closes the queues, waits for the thread and returns what its work returned.
    pub fn finish(mut self) -> Result<R> {
        let what = self.what;
        match self.close() {
            Some(t) => t.join().map_err(|_| anyhow!("{what} panicked"))?,
            None => Err(anyhow!("{what} was already finished")),
        }
    }
}

impl<T, R> Drop for DrainThread<T, R> {
    fn drop(&mut self) {
        self.tx.take();
        self.plans.take();
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_thread_reports_its_setup_drains_everything_and_ends_on_finish_or_drop() {
        let queues = Queues {
            records: 4,
            plans: 2,
            plan_points: 3,
        };
        let serve = |base: u64, inbox: &Inbox<u64>| -> Result<u64> {
            let mut sum = base;
            loop {
                match inbox.records.try_recv() {
                    Ok(v) => sum += v,
                    Err(std::sync::mpsc::TryRecvError::Empty) => std::thread::park(),
                    Err(std::sync::mpsc::TryRecvError::Disconnected) => return Ok(sum),
                }
            }
        };
        let (drain, ready) = DrainThread::start(
            "t-drain",
            "the test thread",
            queues,
            || Ok(("up", 100)),
            serve,
        )
        .unwrap();
        assert_eq!(ready, "up");
        for v in 1..=3 {
            drain.send(v);
        }
        drain.count_drop();
        assert_eq!(drain.dropped(), 1);
        assert_eq!(drain.finish().unwrap(), 106);
        // a setup that fails is the error of start, with its message
        let e = DrainThread::<u64, u64>::start(
            "t-drain",
            "the test thread",
            queues,
            || -> Result<((), u64)> { Err(anyhow!("no port")) },
            serve,
        )
        .err()
        .unwrap();
        assert_eq!(format!("{e:#}"), "no port");
        // dropped without finish: the thread is woken and joined
        let (drain, ()) =
            DrainThread::start("t-drain", "the test thread", queues, || Ok(((), 0)), serve)
                .unwrap();
        drain.send(1);
        drop(drain);
    }

    #[test]
    fn a_full_or_closed_queue_counts_a_drop_and_none_is_a_no_op() {
        let dropped = AtomicU64::new(0);
        let (tx, rx) = sync_channel(1);
        send_or_count(Some(&tx), 1, &dropped);
        send_or_count(Some(&tx), 2, &dropped);
        assert_eq!(dropped.load(Ordering::Relaxed), 1);
        assert_eq!(rx.try_recv(), Ok(1));
        drop(rx);
        send_or_count(Some(&tx), 3, &dropped);
        assert_eq!(dropped.load(Ordering::Relaxed), 2);
        send_or_count(None::<&SyncSender<i32>>, 4, &dropped);
        assert_eq!(dropped.load(Ordering::Relaxed), 2);
    }
}
