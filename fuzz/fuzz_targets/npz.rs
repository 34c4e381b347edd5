//! The NumPy readers: one `.npy` array (`kmpc::npz::read_npy`), an `.npz` archive
//! (`read_npz_from`) and a data set file on top of it (`dataset_files::read_dataset_from_bytes`,
//! what `kmpc model fit --data` and the evaluations read).
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let _ = kmpc::npz::read_npy(data);
    let _ = kmpc::npz::read_npz_from(std::io::Cursor::new(data));
    let _ = kmpc::dataset_files::read_dataset_from_bytes(data, Path::new("fuzz.npz"));
});
