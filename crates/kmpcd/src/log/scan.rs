//! The framing of an MCAP file, walked without trusting it: a record is an opcode, a
//! little-endian `u64` length and that many bytes. [`frame`] reads one frame where every
//! length is checked against the bytes that are there; [`chunk_data`] decompresses a chunk
//! and checks its CRC, [`inner_records`] splits the data into records; [`resync`] finds the
//! next record that reads back after damage. Every offset and length here is computed with
//! checked arithmetic: a damaged length is an error, never an underflow, a panic or an
//! allocation of what the field claims.
use std::borrow::Cow;
use std::io::Read;

/// The opcodes of MCAP's records.
pub mod op {
    /// Header.
    pub const HEADER: u8 = 0x01;
    /// Footer.
    pub const FOOTER: u8 = 0x02;
    /// Schema.
    pub const SCHEMA: u8 = 0x03;
    /// Channel.
    pub const CHANNEL: u8 = 0x04;
    /// Message.
    pub const MESSAGE: u8 = 0x05;
    /// Chunk.
    pub const CHUNK: u8 = 0x06;
    /// Message index.
    pub const MESSAGE_INDEX: u8 = 0x07;
    /// Attachment.
    pub const ATTACHMENT: u8 = 0x09;
    /// Metadata.
    pub const METADATA: u8 = 0x0C;
    /// Data end.
    pub const DATA_END: u8 = 0x0F;
}

/// A record's frame at an offset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Frame<'a> {
    /// The offset is the end of the bytes.
    End,
    /// The frame or its body runs past the end of the bytes: a cut, or a damaged length.
    Short,
    /// A record: its opcode, its body and the offset after it.
    Record {
        /// The opcode.
        opcode: u8,
        /// The body (the bytes after the length field).
        body: &'a [u8],
        /// The offset of the next record.
        next: usize,
    },
}

/// The frame of the record at `at` in `bytes`.
pub fn frame(bytes: &[u8], at: usize) -> Frame<'_> {
    let Some(&opcode) = bytes.get(at) else {
        return Frame::End;
    };
    let start = at.saturating_add(9);
    let end = le_u64(bytes, at.saturating_add(1))
        .and_then(|len| usize::try_from(len).ok())
        .and_then(|len| start.checked_add(len))
        .filter(|end| *end <= bytes.len());
    match end {
        Some(next) => Frame::Record {
            opcode,
            body: &bytes[start..next],
            next,
        },
        None => Frame::Short,
    }
}

/// The little-endian integer of `N` bytes at `at`, when they are there.
fn le_uint<const N: usize>(b: &[u8], at: usize) -> Option<u64> {
    let bytes: [u8; N] = b.get(at..at.checked_add(N)?)?.try_into().ok()?;
    let mut wide = [0u8; 8];
    wide[..N].copy_from_slice(&bytes);
    Some(u64::from_le_bytes(wide))
}

/// The little-endian `u64` at `at`.
pub fn le_u64(b: &[u8], at: usize) -> Option<u64> {
    le_uint::<8>(b, at)
}

/// The little-endian `u32` at `at`.
pub fn le_u32(b: &[u8], at: usize) -> Option<u32> {
    le_uint::<4>(b, at).map(|v| v as u32)
}

/// Whether a record's length is what its fields add up to, for the records whose fields
/// say so: the header, a message index, a metadata record, the data end. (A damaged length
/// that still parses would move the reader off the framing of the records after it.)
pub fn exact_length(opcode: u8, body: &[u8]) -> bool {
    let string_end = |at: usize| -> Option<usize> {
        at.checked_add(4)?
            .checked_add(usize::try_from(le_u32(body, at)?).ok()?)
    };
    let end = match opcode {
        op::HEADER | op::METADATA => string_end(0).and_then(string_end),
        op::MESSAGE_INDEX => le_u32(body, 2).and_then(|n| usize::try_from(n).ok()?.checked_add(6)),
        op::DATA_END => Some(4),
        _ => return true,
    };
    end == Some(body.len())
}

/// A chunk's records, decompressed (`""` or `"lz4"`) and checked against the chunk's
/// uncompressed size and CRC (a CRC of 0 is not checked); `limit` bounds the uncompressed
/// size. The error says what is wrong.
pub fn chunk_data(body: &[u8], limit: usize) -> Result<Cow<'_, [u8]>, String> {
    // message start and end time (16), uncompressed size (8), uncompressed CRC (4), the
    // compression's name (u32 length and bytes), the records' length (8), the records
    let short = || "its header runs past its end".to_string();
    let size = le_u64(body, 16).ok_or_else(short)?;
    let crc = le_u32(body, 24).ok_or_else(short)?;
    let name_len = le_u32(body, 28).ok_or_else(short)?;
    let name_end = usize::try_from(name_len)
        .ok()
        .and_then(|n| n.checked_add(32))
        .filter(|end| *end <= body.len())
        .ok_or_else(short)?;
    let compression = &body[32..name_end];
    let records_len = le_u64(body, name_end).ok_or_else(short)?;
    let records_start = name_end + 8;
    let records = usize::try_from(records_len)
        .ok()
        .and_then(|n| records_start.checked_add(n))
        .filter(|end| *end == body.len())
        .and_then(|end| body.get(records_start..end))
        .ok_or_else(|| {
            format!(
                "its records ({records_len} bytes) do not end where it does ({} bytes)",
                body.len()
            )
        })?;
    let size = usize::try_from(size)
        .ok()
        .filter(|s| *s <= limit)
        .ok_or_else(|| format!("its uncompressed size {size} is past the limit of {limit}"))?;
    let data = match compression {
        b"" if records.len() == size => Cow::Borrowed(records),
        b"" => {
            return Err(format!(
                "its records are {} bytes, its uncompressed size says {size}",
                records.len()
            ));
        }
        b"lz4" => Cow::Owned(lz4_decompress(records, size)?),
        other => {
            return Err(format!(
                "its compression {:?} is not one kmpcd writes",
                String::from_utf8_lossy(other)
            ));
        }
    };
    if crc != 0 {
        let calculated = crc32fast::hash(&data);
        if calculated != crc {
            return Err(format!(
                "its CRC is {calculated:08x}, the chunk records {crc:08x}"
            ));
        }
    }
    Ok(data)
}

/// Decompresses an LZ4 frame of `size` bytes (reading at most one byte more, to tell a
/// longer one).
fn lz4_decompress(src: &[u8], size: usize) -> Result<Vec<u8>, String> {
    let mut decoder =
        lz4::Decoder::new(src).map_err(|e| format!("its LZ4 data cannot be read ({e})"))?;
    let mut out = Vec::new();
    (&mut decoder)
        .take(u64::try_from(size).unwrap_or(u64::MAX).saturating_add(1))
        .read_to_end(&mut out)
        .map_err(|e| format!("its LZ4 data is damaged ({e})"))?;
    if out.len() != size {
        return Err(format!(
            "its LZ4 data decompresses to {}{} bytes, its uncompressed size says {size}",
            if out.len() > size { "over " } else { "" },
            out.len().min(size)
        ));
    }
    Ok(out)
}

/// The records of a chunk's data, as opcode and body; an error when one runs past the end.
pub fn inner_records(data: &[u8]) -> Result<Vec<(u8, &[u8])>, String> {
    let mut records = Vec::new();
    let mut at = 0;
    loop {
        match frame(data, at) {
            Frame::End => return Ok(records),
            Frame::Short => return Err(format!("its record at byte {at} runs past its end")),
            Frame::Record { opcode, body, next } => {
                records.push((opcode, body));
                at = next;
            }
        }
    }
}

/// The first offset from `from` on where a record starts that reads back (`reads`), among
/// those that only appear between chunks: a chunk, a message index, an attachment, a
/// metadata record or the data end. A record without a CRC of its own (all but chunks and
/// attachments) must be followed by another record's frame or the end of the bytes, so that
/// a chance pattern in damaged bytes is not taken for one.
pub fn resync(bytes: &[u8], from: usize, reads: impl Fn(u8, &[u8]) -> bool) -> Option<usize> {
    let between_chunks = [
        op::CHUNK,
        op::MESSAGE_INDEX,
        op::ATTACHMENT,
        op::METADATA,
        op::DATA_END,
    ];
    (from..bytes.len()).find(|&at| {
        if !between_chunks.contains(&bytes[at]) {
            return false;
        }
        let Frame::Record { opcode, body, next } = frame(bytes, at) else {
            return false;
        };
        let framed_after = || match frame(bytes, next) {
            Frame::End => true,
            Frame::Record { opcode, .. } => (op::HEADER..=op::DATA_END).contains(&opcode),
            Frame::Short => false,
        };
        let checked = matches!(opcode, op::CHUNK | op::ATTACHMENT);
        (checked || framed_after()) && reads(opcode, body)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(opcode: u8, body: &[u8]) -> Vec<u8> {
        let mut r = vec![opcode];
        r.extend_from_slice(&(body.len() as u64).to_le_bytes());
        r.extend_from_slice(body);
        r
    }

    fn chunk(compression: &str, records: &[u8], size: u64, crc: u32) -> Vec<u8> {
        let mut body = vec![0u8; 16];
        body.extend_from_slice(&size.to_le_bytes());
        body.extend_from_slice(&crc.to_le_bytes());
        body.extend_from_slice(&(compression.len() as u32).to_le_bytes());
        body.extend_from_slice(compression.as_bytes());
        body.extend_from_slice(&(records.len() as u64).to_le_bytes());
        body.extend_from_slice(records);
        body
    }

    #[test]
    fn a_frame_past_the_end_is_short_and_every_length_is_checked() {
        let r = record(op::METADATA, b"abc");
        assert_eq!(
            frame(&r, 0),
            Frame::Record {
                opcode: op::METADATA,
                body: b"abc",
                next: 12
            }
        );
        assert_eq!(frame(&r, 12), Frame::End);
        assert_eq!(frame(&r[..11], 0), Frame::Short);
        assert_eq!(frame(&r[..5], 0), Frame::Short);
        let mut huge = r.clone();
        huge[1..9].copy_from_slice(&u64::MAX.to_le_bytes());
        assert_eq!(frame(&huge, 0), Frame::Short);
        assert_eq!(frame(&huge, usize::MAX), Frame::End);
    }

    #[test]
    fn a_chunk_is_checked_before_its_records_are_read() {
        let inner = [record(op::MESSAGE, &[0; 22]), record(0x80, b"x")].concat();
        let crc = crc32fast::hash(&inner);
        let n = inner.len() as u64;
        let good = chunk("", &inner, n, crc);
        let data = chunk_data(&good, 1 << 20).unwrap();
        let records = inner_records(&data).unwrap();
        assert_eq!(records.len(), 2);
        assert_eq!(records[1], (0x80, &b"x"[..]));
        // a wrong CRC, size, compression or records length, and a record that overruns
        let e = chunk_data(&chunk("", &inner, n, crc ^ 1), 1 << 20).unwrap_err();
        assert!(e.contains("CRC"), "{e}");
        let e = chunk_data(&chunk("", &inner, n + 1, 0), 1 << 20).unwrap_err();
        assert!(e.contains("uncompressed size says"), "{e}");
        let e = chunk_data(&chunk("zstd", &inner, n, 0), 1 << 20).unwrap_err();
        assert!(e.contains("\"zstd\""), "{e}");
        let e = chunk_data(&chunk("", &inner, u64::MAX, 0), 1 << 20).unwrap_err();
        assert!(e.contains("past the limit"), "{e}");
        let mut long = good.clone();
        let at = long.len() - inner.len() - 8;
        long[at..at + 8].copy_from_slice(&u64::MAX.to_le_bytes());
        assert!(
            chunk_data(&long, 1 << 20)
                .unwrap_err()
                .contains("do not end")
        );
        let mut padded = good.clone();
        padded.push(0);
        assert!(chunk_data(&padded, 1 << 20).is_err());
        assert!(chunk_data(&good[..30], 1 << 20).is_err());
        let mut overrun = inner.clone();
        overrun[1..9].copy_from_slice(&100u64.to_le_bytes());
        assert!(inner_records(&overrun).unwrap_err().contains("byte 0"));
        // LZ4: damaged data, and a size that does not match
        let mut packed = Vec::new();
        let mut enc = lz4::EncoderBuilder::new().build(&mut packed).unwrap();
        std::io::Write::write_all(&mut enc, &inner).unwrap();
        enc.finish().1.unwrap();
        let lz = chunk("lz4", &packed, n, crc);
        assert_eq!(&*chunk_data(&lz, 1 << 20).unwrap(), &inner[..]);
        let e = chunk_data(&chunk("lz4", &packed, n - 1, 0), 1 << 20).unwrap_err();
        assert!(e.contains("over"), "{e}");
        let mut bad = packed.clone();
        let mid = bad.len() / 2;
        bad[mid] ^= 0xff;
        bad[4] ^= 0xff;
        assert!(chunk_data(&chunk("lz4", &bad, n, crc), 1 << 20).is_err());
    }

    #[test]
    fn a_length_that_is_not_what_the_fields_add_up_to_is_caught() {
        let mut meta = Vec::new();
        for part in [&b"name"[..], &[0u8; 0][..]] {
            meta.extend_from_slice(&(part.len() as u32).to_le_bytes());
            meta.extend_from_slice(part);
        }
        assert!(exact_length(op::METADATA, &meta));
        meta.push(0);
        assert!(!exact_length(op::METADATA, &meta));
        let index = [&1u16.to_le_bytes()[..], &16u32.to_le_bytes(), &[0; 16]].concat();
        assert!(exact_length(op::MESSAGE_INDEX, &index));
        assert!(!exact_length(op::MESSAGE_INDEX, &index[..20]));
        assert!(exact_length(op::DATA_END, &[0; 4]));
        assert!(!exact_length(op::DATA_END, &[0; 5]));
        assert!(exact_length(op::CHUNK, &[]));
    }

    #[test]
    fn resync_finds_the_next_record_that_reads_and_not_a_chance_pattern() {
        let meta = record(op::METADATA, b"m");
        let end = record(op::DATA_END, &[0; 4]);
        let mut bytes = vec![0x0C, 1, 0, 0]; // an opcode in noise, its length cut
        let at = bytes.len();
        bytes.extend_from_slice(&meta);
        bytes.extend_from_slice(&end);
        let reads = |opcode: u8, body: &[u8]| opcode != op::METADATA || body == b"m";
        assert_eq!(resync(&bytes, 0, reads), Some(at));
        assert_eq!(resync(&bytes, at + 1, reads), Some(at + meta.len()));
        assert_eq!(resync(&bytes, at + 1, |_, _| false), None);
        // a metadata record followed by noise is not taken
        let mut noise = meta.clone();
        noise.extend_from_slice(&[0xee; 20]);
        assert_eq!(resync(&noise, 0, reads), None);
    }
}
