//! TFRecord framing: each record is
//!
//! ```text
//! u64 length (little-endian) | u32 masked CRC32C of those 8 bytes | data | u32 masked CRC32C of data
//! ```
//!
//! (tensorflow/core/lib/io/record_writer.cc). [`encode_record`] writes one;
//! [`split_records`] takes a file's bytes apart again, checking both CRCs, and says why it
//! stopped early or skipped a record.

use crate::crc::masked_crc32c;

/// Bytes of framing around a record's data: 8 (length) + 4 + 4 (the two CRCs).
pub const FRAMING_BYTES: usize = 16;

/// Appends one framed record holding `data` to `out`.
pub fn encode_record(data: &[u8], out: &mut Vec<u8>) {
    let len = (data.len() as u64).to_le_bytes();
    out.reserve(data.len() + FRAMING_BYTES);
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc32c(data).to_le_bytes());
}

/// One checked record of a file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Record<'a> {
    /// Byte offset of the record's length field in the file.
    pub offset: u64,
    /// The record's data (a serialized `Event` in an events file).
    pub data: &'a [u8],
}

/// Why a record could not be used. Offsets are those of the record's first byte (its length
/// field) in the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ReadProblem {
    /// The file ends inside a record: the write was cut short (a crash, a full disk) or is
    /// still under way. Reading stops there; everything before it is good.
    Truncated {
        /// Where the record starts.
        offset: u64,
        /// The part that is missing: "length", "length checksum", "data" or "data checksum".
        part: &'static str,
        /// Bytes the record needs from `offset` up to the end of that part.
        needed: u64,
        /// Bytes the file has from `offset`.
        available: u64,
    },
    /// The length field does not match its CRC: the framing cannot be trusted from here on,
    /// so reading stops.
    LengthChecksum {
        /// Where the record starts.
        offset: u64,
        /// The masked CRC stored in the file.
        stored: u32,
        /// The masked CRC of the length bytes as found.
        computed: u32,
    },
    /// The data does not match its CRC. The length was good, so this one record is skipped
    /// and reading goes on.
    DataChecksum {
        /// Where the record starts.
        offset: u64,
        /// The data's length.
        len: u64,
        /// The masked CRC stored in the file.
        stored: u32,
        /// The masked CRC of the data as found.
        computed: u32,
    },
    /// The record is sound but its data is not a valid `Event`; it is skipped.
    Decode {
        /// Where the record starts.
        offset: u64,
        /// The protobuf decoder's message.
        reason: String,
    },
}

impl ReadProblem {
    /// True when reading stopped at this problem (the rest of the file was not read).
    pub fn stops_reading(&self) -> bool {
        matches!(self, Self::Truncated { .. } | Self::LengthChecksum { .. })
    }
}

impl std::fmt::Display for ReadProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Truncated {
                offset,
                part,
                needed,
                available,
            } => write!(
                f,
                "the record at byte {offset} is truncated in its {part}: it needs {needed} \
                 bytes, the file has {available} left (a write cut short, e.g. by a crash); \
                 the rest of the file is ignored"
            ),
            Self::LengthChecksum {
                offset,
                stored,
                computed,
            } => write!(
                f,
                "the record at byte {offset} has a corrupt length (masked CRC {stored:#010x} \
                 stored, {computed:#010x} computed); the rest of the file is ignored"
            ),
            Self::DataChecksum {
                offset,
                len,
                stored,
                computed,
            } => write!(
                f,
                "the record at byte {offset} ({len} bytes of data) is corrupt (masked CRC \
                 {stored:#010x} stored, {computed:#010x} computed); the record is skipped"
            ),
            Self::Decode { offset, reason } => write!(
                f,
                "the record at byte {offset} is not a valid Event ({reason}); the record \
                 is skipped"
            ),
        }
    }
}

fn read_u32(bytes: &[u8]) -> u32 {
    u32::from_le_bytes(bytes.try_into().expect("4 bytes"))
}

/// Splits a file's bytes into checked records. A data CRC mismatch skips that record;
/// a truncated record or a corrupt length ends the split. Problems come back in file order.
pub fn split_records(bytes: &[u8]) -> (Vec<Record<'_>>, Vec<ReadProblem>) {
    let mut records = Vec::new();
    let mut problems = Vec::new();
    let mut pos = 0usize;
    while pos < bytes.len() {
        let rest = &bytes[pos..];
        let offset = pos as u64;
        let truncated = |part, needed: u64| ReadProblem::Truncated {
            offset,
            part,
            needed,
            available: rest.len() as u64,
        };
        if rest.len() < 8 {
            problems.push(truncated("length", 8));
            break;
        }
        if rest.len() < 12 {
            problems.push(truncated("length checksum", 12));
            break;
        }
        let (len_bytes, stored) = (&rest[..8], read_u32(&rest[8..12]));
        let computed = masked_crc32c(len_bytes);
        if stored != computed {
            problems.push(ReadProblem::LengthChecksum {
                offset,
                stored,
                computed,
            });
            break;
        }
        let len = u64::from_le_bytes(len_bytes.try_into().expect("8 bytes"));
        let available = rest.len() as u64;
        // Compared in u64: a (CRC-checked, so deliberate) huge length cannot overflow.
        if available - 12 < len {
            problems.push(truncated("data", len.saturating_add(12)));
            break;
        }
        if available - 12 - len < 4 {
            problems.push(truncated("data checksum", len + 16));
            break;
        }
        let len_usize = len as usize;
        let data = &rest[12..12 + len_usize];
        let stored = read_u32(&rest[12 + len_usize..16 + len_usize]);
        let computed = masked_crc32c(data);
        if stored == computed {
            records.push(Record { offset, data });
        } else {
            problems.push(ReadProblem::DataChecksum {
                offset,
                len,
                stored,
                computed,
            });
        }
        pos += FRAMING_BYTES + len_usize;
    }
    (records, problems)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
            .collect()
    }

    /// A scalar Event (see proto.rs) framed by TensorBoard's Python
    /// `tensorboard.summary.writer.record_writer.RecordWriter`.
    const TENSORBOARD_RECORD: &str = concat!(
        "2700000000000000", // length 39, u64 LE
        "bbe1b146",         // masked CRC32C of those 8 bytes, u32 LE
        "09000000000000f83f10ac022a190a080a0161150000003f0a0d0a066c6f73732f761500000000",
        "8efed88c", // masked CRC32C of the data
    );

    #[test]
    fn a_record_is_framed_as_tensorboard_frames_it() {
        let data =
            hex("09000000000000f83f10ac022a190a080a0161150000003f0a0d0a066c6f73732f761500000000");
        let mut out = Vec::new();
        encode_record(&data, &mut out);
        assert_eq!(out, hex(TENSORBOARD_RECORD));
        assert_eq!(out.len(), data.len() + FRAMING_BYTES);
        // The CRCs, read as u32: the length's, and the data's.
        assert_eq!(masked_crc32c(&39u64.to_le_bytes()), 0x46b1_e1bb);
        assert_eq!(masked_crc32c(&data), 0x8cd8_fe8e);
    }

    #[test]
    fn records_split_back_and_an_empty_record_is_fine() {
        let mut file = Vec::new();
        encode_record(b"first", &mut file);
        encode_record(b"", &mut file);
        encode_record(b"third record", &mut file);
        let (records, problems) = split_records(&file);
        assert!(problems.is_empty(), "{problems:?}");
        let data: Vec<&[u8]> = records.iter().map(|r| r.data).collect();
        assert_eq!(data, [&b"first"[..], b"", b"third record"]);
        assert_eq!(records[1].offset, 21);
        assert_eq!(records[2].offset, 37);
        assert_eq!(split_records(&[]), (vec![], vec![]));
    }

    #[test]
    fn a_truncated_last_record_is_reported_at_every_cut() {
        let mut file = Vec::new();
        encode_record(b"kept", &mut file);
        let start = file.len();
        encode_record(b"cut short", &mut file);
        for cut in start + 1..file.len() {
            let (records, problems) = split_records(&file[..cut]);
            assert_eq!(records.len(), 1, "cut at {cut}");
            assert_eq!(records[0].data, b"kept");
            assert_eq!(problems.len(), 1, "cut at {cut}: {problems:?}");
            let p = &problems[0];
            assert!(p.stops_reading());
            let ReadProblem::Truncated {
                offset,
                part,
                needed,
                available,
            } = p
            else {
                panic!("cut at {cut}: {p:?}")
            };
            assert_eq!(*offset, start as u64);
            assert_eq!(*available, (cut - start) as u64);
            let expected_part = match cut - start {
                0..=7 => "length",
                8..=11 => "length checksum",
                12..=20 => "data",
                _ => "data checksum",
            };
            assert_eq!(*part, expected_part, "cut at {cut}");
            assert!(*needed > *available);
            let msg = p.to_string();
            assert!(msg.contains("truncated") && msg.contains("crash"), "{msg}");
        }
    }

    #[test]
    fn corrupt_data_skips_one_record_and_a_corrupt_length_stops() {
        let mut file = Vec::new();
        encode_record(b"one", &mut file);
        let second = file.len();
        encode_record(b"two", &mut file);
        encode_record(b"three", &mut file);

        let mut bad_data = file.clone();
        bad_data[second + 12] ^= 0x01; // a bit of "two"
        let (records, problems) = split_records(&bad_data);
        let data: Vec<&[u8]> = records.iter().map(|r| r.data).collect();
        assert_eq!(data, [&b"one"[..], b"three"]);
        assert!(matches!(
            problems[..],
            [ReadProblem::DataChecksum { offset, len: 3, .. }] if offset == second as u64
        ));
        assert!(!problems[0].stops_reading());
        assert!(problems[0].to_string().contains("skipped"));

        let mut bad_len = file.clone();
        bad_len[second] = 0xFF; // the length of "two": its CRC no longer matches
        let (records, problems) = split_records(&bad_len);
        assert_eq!(records.len(), 1);
        assert!(matches!(
            problems[..],
            [ReadProblem::LengthChecksum { offset, .. }] if offset == second as u64
        ));
    }

    #[test]
    fn a_huge_length_with_a_valid_crc_is_truncation_not_a_panic() {
        let len = u64::MAX.to_le_bytes();
        let mut file = len.to_vec();
        file.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
        file.extend_from_slice(b"abc");
        let (records, problems) = split_records(&file);
        assert!(records.is_empty());
        assert!(
            matches!(problems[..], [ReadProblem::Truncated { part: "data", .. }]),
            "{problems:?}"
        );
    }
}
