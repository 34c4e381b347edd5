//! The plant watch: a thread that looks for the plant's iceoryx2 node every
//! `safety.check_period` and counts the dead ones it finds (cleaning them up). Listing the
//! nodes reads several files per node (about 0.3 ms); on the control loop's thread that would
//! delay any state arriving meanwhile, so the loop only reads the count, on its check tick.
use crate::bus::services::node_census;
use anyhow::{Context, Result};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

/// Handle of the watch thread; dropping it stops the thread.
pub struct PlantWatch {
    dead: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl PlantWatch {
    /// Starts watching the nodes named `plant` on the bus of `config` every `period`.
    pub fn start(
        config: iceoryx2::config::Config,
        plant: String,
        period: Duration,
    ) -> Result<Self> {
        let dead = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let (thread_dead, thread_stop) = (dead.clone(), stop.clone());
        let thread = std::thread::Builder::new()
            .name("kmpc-watch".into())
            .spawn(move || {
                let mut errors = 0u64;
                while !thread_stop.load(Ordering::Acquire) {
                    match node_census(&config, &plant, true) {
                        Ok((_, 0)) => {}
                        Ok((_, n)) => {
                            thread_dead.fetch_add(n as u64, Ordering::AcqRel);
                        }
                        Err(e) => {
                            errors += 1;
                            if errors <= 3 {
                                eprintln!("kmpcd: {e:#}");
                            }
                        }
                    }
                    std::thread::park_timeout(period);
                }
            })
            .context("cannot start the plant watch thread")?;
        Ok(Self {
            dead,
            stop,
            thread: Some(thread),
        })
    }

    /// Dead plant nodes found since the last call.
    pub fn take_dead(&self) -> u64 {
        self.dead.swap(0, Ordering::AcqRel)
    }
}

impl Drop for PlantWatch {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}
