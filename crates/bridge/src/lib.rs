//! # bridge — adapters around the pure stages
//!
//! Files (NumPy `.npy`/`.npz` data sets, model files, CSV), the `kmpc` command line and, later,
//! the bus and the logs. The pure crates (`sim`, `koopman`, `eso`, `apst_mpc`) know nothing of
//! these.
#![warn(missing_docs)]

pub mod atomic_file;
pub mod bus;
pub mod cli;
pub mod daemon;
pub mod dataset_files;
pub mod live;
pub mod log;
pub mod model_file;
pub mod npz;
pub mod plot;
