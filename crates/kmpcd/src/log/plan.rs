//! The plans' queue: a fixed set of buffers, allocated at setup, that go round between the
//! control loop and a consumer (the log writer, the live view). The loop takes a free buffer
//! without waiting, fills it (within its capacity: no allocation) and queues it; the consumer
//! drains the queue and hands each buffer back. Without a free buffer (a consumer behind by
//! all of them) the plan is dropped and counted.
use super::record::PlanRecord;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, sync_channel};

/// The control loop's end.
pub struct PlanSender {
    tx: SyncSender<Box<PlanRecord>>,
    free: Receiver<Box<PlanRecord>>,
    dropped: AtomicU64,
}

/// The consumer's end.
pub struct PlanReceiver {
    rx: Receiver<Box<PlanRecord>>,
    free: SyncSender<Box<PlanRecord>>,
}

/// A queue of `buffers` plans of up to `capacity` points each.
pub fn plan_queue(buffers: usize, capacity: usize) -> (PlanSender, PlanReceiver) {
    let buffers = buffers.max(1);
    let (tx, rx) = sync_channel(buffers);
    let (free_tx, free_rx) = sync_channel(buffers);
    for _ in 0..buffers {
        let b = Box::new(PlanRecord {
            points: Vec::with_capacity(capacity),
            ..PlanRecord::default()
        });
        // cannot fail: the channel holds `buffers`
        let _ = free_tx.try_send(b);
    }
    (
        PlanSender {
            tx,
            free: free_rx,
            dropped: AtomicU64::new(0),
        },
        PlanReceiver { rx, free: free_tx },
    )
}

impl PlanSender {
    /// Queues a plan without waiting (points past the buffer's capacity are left out); false
    /// when it was dropped for want of a free buffer.
    pub fn send(
        &self,
        log_ns: u64,
        stamp_ns: u64,
        k: u64,
        points: impl IntoIterator<Item = [f64; 3]>,
    ) -> bool {
        let Ok(mut b) = self.free.try_recv() else {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        };
        let capacity = b.points.capacity();
        b.log_ns = log_ns;
        b.stamp_ns = stamp_ns;
        b.k = k;
        b.points.clear();
        b.points.extend(points.into_iter().take(capacity));
        // as many buffers as queue slots: never full; a gone consumer drops it
        if self.tx.try_send(b).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        true
    }

    /// Plans dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

impl PlanReceiver {
    /// Hands every queued plan to `f` and its buffer back, without waiting; false once the
    /// queue is empty and the sender is gone.
    pub fn drain<E>(&self, mut f: impl FnMut(&PlanRecord) -> Result<(), E>) -> Result<bool, E> {
        loop {
            match self.rx.try_recv() {
                Ok(b) => {
                    let r = f(&b);
                    let _ = self.free.try_send(b);
                    r?;
                }
                Err(TryRecvError::Empty) => return Ok(true),
                Err(TryRecvError::Disconnected) => return Ok(false),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffers_go_round_and_a_consumer_behind_by_all_drops_and_counts() {
        let (tx, rx) = plan_queue(2, 4);
        assert!(tx.send(1, 10, 0, [[0.0, 0.0, 0.0], [1.0, 1.0, 0.5]]));
        assert!(tx.send(2, 20, 1, (0..9).map(|i| [i as f64, 0.0, 0.0])));
        assert!(!tx.send(3, 30, 2, [[0.0; 3]]), "no free buffer");
        assert_eq!(tx.dropped(), 1);
        let mut seen = Vec::new();
        assert!(
            rx.drain(|p| -> Result<(), ()> {
                seen.push((p.k, p.points.len(), p.points.capacity()));
                Ok(())
            })
            .unwrap()
        );
        assert_eq!(seen, [(0, 2, 4), (1, 4, 4)], "capacity bounds the points");
        assert!(
            tx.send(4, 40, 3, [[2.0, 2.0, 0.0]]),
            "the buffers came back"
        );
        drop(tx);
        let mut n = 0;
        assert!(
            rx.drain(|_| -> Result<(), ()> {
                n += 1;
                Ok(())
            })
            .is_ok()
        );
        assert_eq!(n, 1);
        assert!(!rx.drain(|_| -> Result<(), ()> { Ok(()) }).unwrap());
    }
}
