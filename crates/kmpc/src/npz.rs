//! NumPy `.npy` arrays and `.npz` archives (a zip of `.npy` files), as `numpy.save`/`savez`
//! write them and `numpy.load` reads them.
//!
//! Written: format 1.0 (2.0 for huge headers), little-endian `<f8`, C order, stored
//! (uncompressed) zip entries. Read: `<f8`, `<f4`, `<i8`, `<i4`, `|u1`, `|b1` (converted to
//! `f64`), C order, stored or deflated entries (`numpy.savez_compressed`).
use crate::atomic_file::AtomicFile;
use anyhow::{Context, Result, bail};
use std::collections::BTreeMap;
use std::io::{Read, Seek, Write};
use std::path::Path;

/// An n-dimensional array of `f64` in C order.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyArray {
    /// Shape (empty for a scalar).
    pub shape: Vec<usize>,
    /// Values, row-major.
    pub data: Vec<f64>,
}

impl NpyArray {
    /// A scalar (0-d array).
    pub fn scalar(value: f64) -> Self {
        Self {
            shape: Vec::new(),
            data: vec![value],
        }
    }

    /// The value of a scalar or one-element array.
    pub fn as_scalar(&self) -> Option<f64> {
        (self.data.len() == 1).then(|| self.data[0])
    }
}

const MAGIC: &[u8] = b"\x93NUMPY";

/// Writes one `.npy` array of `f64` with the given shape.
pub fn write_npy<W: Write>(w: &mut W, shape: &[usize], data: &[f64]) -> std::io::Result<()> {
    let expected: usize = shape.iter().product();
    assert_eq!(expected, data.len(), "npy shape does not match data length");
    let shape_text = match shape.len() {
        0 => "()".to_string(),
        1 => format!("({},)", shape[0]),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|s| s.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let mut header = format!("{{'descr': '<f8', 'fortran_order': False, 'shape': {shape_text}, }}");
    // magic (6) + version (2) + length (2 or 4) + header + '\n', padded to a multiple of 64
    let (version, len_bytes) = if header.len() + 11 < 65_535 {
        (1u8, 2)
    } else {
        (2u8, 4)
    };
    let total = 6 + 2 + len_bytes + header.len() + 1;
    let pad = (64 - total % 64) % 64;
    header.push_str(&" ".repeat(pad));
    header.push('\n');
    w.write_all(MAGIC)?;
    w.write_all(&[version, 0])?;
    if version == 1 {
        w.write_all(&(header.len() as u16).to_le_bytes())?;
    } else {
        w.write_all(&(header.len() as u32).to_le_bytes())?;
    }
    w.write_all(header.as_bytes())?;
    let mut buf = Vec::with_capacity(8 * 4096);
    for chunk in data.chunks(4096) {
        buf.clear();
        for v in chunk {
            buf.extend_from_slice(&v.to_le_bytes());
        }
        w.write_all(&buf)?;
    }
    Ok(())
}

/// Parses one `.npy` array (see the module docs for the accepted types).
pub fn read_npy(bytes: &[u8]) -> Result<NpyArray> {
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        bail!("not a .npy array (bad magic)");
    }
    let (header_len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 => {
            if bytes.len() < 12 {
                bail!("truncated .npy header");
            }
            (
                u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
                12,
            )
        }
        v => bail!("unsupported .npy format version {v}"),
    };
    let header = bytes
        .get(start..start + header_len)
        .context("truncated .npy header")?;
    let header = std::str::from_utf8(header).context(".npy header is not text")?;
    let descr = dict_value(header, "descr").context(".npy header has no 'descr'")?;
    let descr = descr.trim_matches(|c| c == '\'' || c == '"');
    let fortran = dict_value(header, "fortran_order").unwrap_or("False");
    if fortran.trim() != "False" {
        bail!("Fortran-order arrays are not supported (save with C order)");
    }
    let shape_text = dict_value(header, "shape").context(".npy header has no 'shape'")?;
    let shape: Vec<usize> = shape_text
        .trim()
        .trim_start_matches('(')
        .trim_end_matches(')')
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.trim_end_matches('L').parse::<usize>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("bad shape {shape_text}"))?;
    let body = &bytes[start + header_len..];
    let item = match descr {
        "<f8" | "<i8" | "<u8" => 8,
        "<f4" | "<i4" | "<u4" => 4,
        "|u1" | "|b1" | "|i1" => 1,
        other => bail!("unsupported dtype {other} (use float64)"),
    };
    // a damaged shape can claim more elements than a usize counts: an error, not an overflow
    let size = shape
        .iter()
        .try_fold(item, |acc: usize, &d| acc.checked_mul(d))
        .with_context(|| format!("shape {shape:?} of {descr} overflows the address space"))?;
    if body.len() < size {
        bail!(
            "truncated array data: {} bytes for shape {:?} of {descr}, expected {size}",
            body.len(),
            shape,
        );
    }
    let body = &body[..size];
    let data: Vec<f64> = match descr {
        "<f8" => body
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect(),
        "<i8" => body
            .chunks_exact(8)
            .map(|c| i64::from_le_bytes(c.try_into().expect("8 bytes")) as f64)
            .collect(),
        "<u8" => body
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes")) as f64)
            .collect(),
        "<f4" => body
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")) as f64)
            .collect(),
        "<i4" => body
            .chunks_exact(4)
            .map(|c| i32::from_le_bytes(c.try_into().expect("4 bytes")) as f64)
            .collect(),
        "<u4" => body
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes(c.try_into().expect("4 bytes")) as f64)
            .collect(),
        "|i1" => body.iter().map(|b| *b as i8 as f64).collect(),
        _ => body.iter().map(|b| *b as f64).collect(),
    };
    Ok(NpyArray { shape, data })
}

/// The text of `key`'s value in a Python dict literal like numpy's header.
fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let pos = header
        .find(&format!("'{key}'"))
        .or_else(|| header.find(&format!("\"{key}\"")))?;
    let rest = &header[pos + key.len() + 2..];
    let rest = rest.trim_start().strip_prefix(':')?.trim_start();
    if rest.starts_with('(') {
        let end = rest.find(')')?;
        Some(&rest[..=end])
    } else {
        let end = rest.find(',').or_else(|| rest.find('}'))?;
        Some(rest[..end].trim())
    }
}

/// Writes `arrays` (name, shape, data) to the `.npz` file `path` atomically.
pub fn write_npz(path: &Path, arrays: &[(&str, &[usize], &[f64])]) -> Result<()> {
    let file = AtomicFile::create(path)?;
    let mut zip = zip::ZipWriter::new(file);
    for (name, shape, data) in arrays {
        let bytes = 8 * data.len() as u64 + 256;
        let options = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Stored)
            .large_file(bytes >= u32::MAX as u64);
        zip.start_file(format!("{name}.npy"), options)
            .with_context(|| format!("cannot write `{}`", path.display()))?;
        write_npy(&mut zip, shape, data)
            .with_context(|| format!("cannot write `{}`", path.display()))?;
    }
    let file = zip
        .finish()
        .with_context(|| format!("cannot write `{}`", path.display()))?;
    file.commit()
}

/// Reads every array of the `.npz` file `path`.
pub fn read_npz(path: &Path) -> Result<BTreeMap<String, NpyArray>> {
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot open `{}`", path.display()))?;
    read_npz_from(std::io::BufReader::new(file))
        .with_context(|| format!("cannot read `{}`", path.display()))
}

/// Reads every array of an `.npz` archive.
pub fn read_npz_from<R: Read + Seek>(reader: R) -> Result<BTreeMap<String, NpyArray>> {
    read_npz_bounded(reader, MAX_INFLATED_BYTES)
}

/// The most bytes one archive may inflate to (all its arrays together): 4 GiB, some 25 times
/// the paper-sized data set's training split. A deflate bomb (a small entry that inflates
/// without end) is refused when it passes this, before it takes the memory.
pub const MAX_INFLATED_BYTES: u64 = 4 << 30;

/// [`read_npz_from`] with at most `limit` inflated bytes in all.
pub fn read_npz_bounded<R: Read + Seek>(
    reader: R,
    limit: u64,
) -> Result<BTreeMap<String, NpyArray>> {
    let mut archive = zip::ZipArchive::new(reader).context("not a valid .npz (zip) archive")?;
    let mut out = BTreeMap::new();
    let mut left = limit;
    for i in 0..archive.len() {
        let entry = archive.by_index(i).context("corrupt .npz entry")?;
        let name = entry.name().context("corrupt .npz entry name")?.to_string();
        let too_big = |what: &str| {
            anyhow::anyhow!(
                "entry `{name}` {what} past the bound of {limit} bytes for the whole archive \
                 (a corrupt or hostile .npz)"
            )
        };
        if entry.size() > left {
            return Err(too_big("claims to inflate"));
        }
        // the entry's size is only a hint (a damaged archive can claim any): at most 64 MiB
        // up front, the rest as the data arrives, and never more than the bound
        let mut bytes = Vec::with_capacity(entry.size().min(64 << 20) as usize);
        entry
            .take(left + 1)
            .read_to_end(&mut bytes)
            .with_context(|| format!("corrupt .npz entry `{name}`"))?;
        if bytes.len() as u64 > left {
            return Err(too_big("inflates"));
        }
        left -= bytes.len() as u64;
        let key = name.strip_suffix(".npy").unwrap_or(&name).to_string();
        let array = read_npy(&bytes).with_context(|| format!("array `{key}`"))?;
        out.insert(key, array);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_round_trip_and_header_alignment() {
        for shape in [vec![], vec![5], vec![2, 3], vec![2, 1, 3]] {
            let n: usize = shape.iter().product();
            let data: Vec<f64> = (0..n).map(|i| i as f64 * 0.5 - 1.0).collect();
            let mut buf = Vec::new();
            write_npy(&mut buf, &shape, &data).unwrap();
            let header_len = u16::from_le_bytes([buf[8], buf[9]]) as usize;
            assert_eq!((10 + header_len) % 64, 0);
            let back = read_npy(&buf).unwrap();
            assert_eq!(back.shape, shape);
            assert_eq!(back.data, data);
        }
    }

    #[test]
    fn an_archive_that_inflates_past_the_bound_is_refused_before_it_takes_the_memory() {
        // 1 MiB of zeros in one array, deflated to a few kB
        let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
        let options = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Deflated);
        zip.start_file("x.npy", options).unwrap();
        write_npy(&mut zip, &[1 << 17], &vec![0.0; 1 << 17]).unwrap();
        let bytes = zip.finish().unwrap().into_inner();
        assert!(bytes.len() < 16 << 10, "{} bytes", bytes.len());
        assert_eq!(
            read_npz_bounded(std::io::Cursor::new(&bytes), 2 << 20).unwrap()["x"]
                .data
                .len(),
            1 << 17
        );
        let e = format!(
            "{:#}",
            read_npz_bounded(std::io::Cursor::new(&bytes), 1 << 20).unwrap_err()
        );
        assert_eq!(
            e,
            "entry `x.npy` claims to inflate past the bound of 1048576 bytes for the whole \
             archive (a corrupt or hostile .npz)"
        );
    }

    #[test]
    fn npz_round_trip_and_truncation() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.npz");
        write_npz(
            &p,
            &[("x", &[2, 2], &[1.0, 2.0, 3.0, 4.0]), ("dt", &[], &[0.02])],
        )
        .unwrap();
        let m = read_npz(&p).unwrap();
        assert_eq!(m["x"].data, vec![1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m["dt"].as_scalar(), Some(0.02));
        // no temporary file is left behind
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        let e = format!("{:#}", read_npz(&p).unwrap_err());
        assert!(e.contains("a.npz"), "{e}");
    }

    #[test]
    fn bad_npy_is_an_error() {
        assert!(read_npy(b"hello world").is_err());
        let mut buf = Vec::new();
        write_npy(&mut buf, &[4], &[1.0, 2.0, 3.0, 4.0]).unwrap();
        let e = read_npy(&buf[..buf.len() - 3]).unwrap_err().to_string();
        assert!(e.contains("truncated"), "{e}");
    }
}
