//! The bounded queue between the control loop and a helper thread (the log writer, the live
//! view): a record is put on it without waiting, and when the queue is full (or its thread is
//! gone) it is dropped and counted instead. No system call, no lock.
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{SyncSender, TrySendError};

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

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc::sync_channel;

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
