//! The protobuf messages of an events file, as far as scalars need them, with the field
//! numbers of TensorBoard's tensorboard/compat/proto/event.proto and summary.proto
//! (package `tensorboard`, the same numbers as TensorFlow's `tensorflow.Event`).
//!
//! Why `prost` derives on hand-written structs rather than hand-encoded varints: the writer
//! alone would be a few lines of hand encoding, but the reader (resume, tests) must also
//! *decode* events written by any writer, which means skipping unknown fields of every wire
//! type, nested lengths and malformed input; prost does that, and its encoding is checked
//! here against bytes worked out by hand and against TensorBoard's own Python protobuf.
//! No `prost-build`/`protoc`: the five structs below are the whole schema we use.
//!
//! Two proto3 details matter:
//! - `Event.what` and `Summary.Value.value` are `oneof`s, whose members are written even
//!   when they hold their default value. So `file_version`, `summary` and `simple_value`
//!   are `Option`s here: a scalar of exactly `0.0` must still be written (as
//!   `15 00 00 00 00`), or TensorBoard would see a value with no data and drop it.
//! - Plain fields (`wall_time`, `step`, `tag`) are omitted when zero or empty, as every
//!   proto3 writer does; readers take the default back.

/// `tensorboard.Event`: one record of an events file.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Event {
    /// Seconds since the Unix epoch (field 1, `double`).
    #[prost(double, tag = "1")]
    pub wall_time: f64,
    /// The x coordinate of the values (field 2, `int64`).
    #[prost(int64, tag = "2")]
    pub step: i64,
    /// `oneof what`, field 3: the first record of a file, `"brain.Event:2"`.
    #[prost(string, optional, tag = "3")]
    pub file_version: Option<String>,
    /// `oneof what`, field 5: the values of this step.
    #[prost(message, optional, tag = "5")]
    pub summary: Option<Summary>,
    /// Field 10, in the first record only: which program wrote the file.
    #[prost(message, optional, tag = "10")]
    pub source_metadata: Option<SourceMetadata>,
}

/// `tensorboard.Summary`: the values of one event.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Summary {
    /// `repeated Value value = 1`.
    #[prost(message, repeated, tag = "1")]
    pub value: Vec<SummaryValue>,
}

/// `tensorboard.Summary.Value`: one tagged value (only the scalar member of its `oneof`).
#[derive(Clone, PartialEq, prost::Message)]
pub struct SummaryValue {
    /// The curve's name, e.g. `train/return` (field 1).
    #[prost(string, tag = "1")]
    pub tag: String,
    /// `oneof value`, field 2, `float`: the scalar. `None` for the other kinds of value
    /// (images, histograms, tensors), which this crate does not decode.
    #[prost(float, optional, tag = "2")]
    pub simple_value: Option<f32>,
}

/// `tensorboard.SourceMetadata`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct SourceMetadata {
    /// The writer's name (field 1).
    #[prost(string, tag = "1")]
    pub writer: String,
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message;

    fn hex(s: &str) -> Vec<u8> {
        (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
            .collect()
    }

    fn scalar_event() -> Event {
        Event {
            wall_time: 1.5,
            step: 300,
            summary: Some(Summary {
                value: vec![
                    SummaryValue {
                        tag: "a".into(),
                        simple_value: Some(0.5),
                    },
                    SummaryValue {
                        tag: "loss/v".into(),
                        simple_value: Some(0.0),
                    },
                ],
            }),
            ..Default::default()
        }
    }

    #[test]
    fn a_scalar_event_encodes_to_the_bytes_worked_out_by_hand() {
        #[rustfmt::skip]
        let by_hand: Vec<u8> = vec![
            0x09, 0, 0, 0, 0, 0, 0, 0xF8, 0x3F, // field 1, wire type 1 (64 bits): 1.5f64 LE
            0x10, 0xAC, 0x02,                   // field 2, varint: 300 = 0b10_0101100 -> AC 02
            0x2A, 25,                           // field 5, length-delimited: Summary, 25 bytes
              0x0A, 8,                          //   Summary.value[0], 8 bytes
                0x0A, 1, b'a',                  //     tag = "a"
                0x15, 0, 0, 0, 0x3F,            //     field 2, wire type 5 (32 bits): 0.5f32
              0x0A, 13,                         //   Summary.value[1], 13 bytes
                0x0A, 6, b'l', b'o', b's', b's', b'/', b'v',
                0x15, 0, 0, 0, 0,               //     0.0 is written: a oneof member
        ];
        let encoded = scalar_event().encode_to_vec();
        assert_eq!(encoded, by_hand);
        // The same bytes as TensorBoard's Python protobuf (event_pb2.Event(...)
        // .SerializeToString() with the same fields).
        assert_eq!(
            encoded,
            hex("09000000000000f83f10ac022a190a080a0161150000003f0a0d0a066c6f73732f761500000000")
        );
        assert_eq!(Event::decode(&encoded[..]).unwrap(), scalar_event());
    }

    #[test]
    fn the_header_event_encodes_as_tensorboard_encodes_it() {
        let header = Event {
            wall_time: 1.5,
            file_version: Some("brain.Event:2".into()),
            source_metadata: Some(SourceMetadata {
                writer: "proxima-tensorboard".into(),
            }),
            ..Default::default()
        };
        let encoded = header.encode_to_vec();
        // 1A 0D "brain.Event:2" is field 3 (length-delimited, 13 bytes); 52 15 is field 10
        // (10 << 3 | 2 = 0x52) holding 21 bytes: 0A 13 "proxima-tensorboard".
        assert_eq!(
            encoded,
            hex(concat!(
                "09000000000000f83f",
                "1a0d627261696e2e4576656e743a32",
                "52150a1370726f78696d612d74656e736f72626f617264"
            ))
        );
    }

    #[test]
    fn negative_and_large_steps_use_ten_byte_and_multi_byte_varints() {
        let e = Event {
            step: -1,
            ..Default::default()
        };
        // int64 -1 is the varint of 2^64 - 1: nine FF bytes and 01.
        assert_eq!(
            e.encode_to_vec(),
            [&[0x10u8][..], &[0xFF; 9], &[0x01]].concat()
        );
        let e = Event {
            step: 1 << 40,
            ..Default::default()
        };
        assert_eq!(
            e.encode_to_vec(),
            vec![0x10, 0x80, 0x80, 0x80, 0x80, 0x80, 0x20]
        );
    }

    #[test]
    fn unknown_fields_of_other_writers_are_skipped() {
        // field 4 (graph_def, bytes) and field 8 (tagged_run_metadata) around a step.
        let mut bytes = vec![0x22, 3, 1, 2, 3, 0x10, 7, 0x42, 2, 0x0A, 0];
        bytes.extend_from_slice(&scalar_event().encode_to_vec());
        let e = Event::decode(&bytes[..]).unwrap();
        assert_eq!(e.step, 300);
        assert_eq!(e.summary, scalar_event().summary);
    }
}
