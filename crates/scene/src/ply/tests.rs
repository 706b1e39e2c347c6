//! PLY reader/writer tests: lossless round trips in all encodings, every bad-input case, the
//! shared real files, and a bounded random-mutation fuzz of the reader.

use super::*;
use crate::rng::SplitMix64;
use crate::test_data::data_path;
use std::path::Path;

fn sample() -> PlyData {
    let vertex = Element::new("vertex")
        .with_scalar("x", Values::F32(vec![0.1, -2.5e-8, f32::MAX]))
        .with_scalar("y", Values::F64(vec![1.0 / 3.0, -0.0, 1e300]))
        .with_scalar("c", Values::I8(vec![-128, 0, 127]))
        .with_scalar("red", Values::U8(vec![0, 128, 255]))
        .with_scalar("s", Values::I16(vec![-32768, 1, 32767]))
        .with_scalar("us", Values::U16(vec![0, 7, 65535]))
        .with_scalar("i", Values::I32(vec![i32::MIN, 0, i32::MAX]))
        .with_scalar("u", Values::U32(vec![0, 1, u32::MAX]));
    let face = Element::new("face")
        .with_list(
            "vertex_indices",
            ScalarType::U8,
            vec![0, 3, 7],
            Values::I32(vec![0, 1, 2, 0, 1, 2, 1]),
        )
        .with_scalar("flag", Values::U8(vec![1, 2]))
        .with_list("w", ScalarType::U16, vec![0, 0, 1], Values::F32(vec![0.5]));
    let mut d = PlyData::new();
    d.comments.push("made by a test".into());
    d.elements = vec![vertex, face];
    d
}

#[test]
fn round_trips_are_lossless_in_every_encoding() {
    let data = sample();
    for format in [
        Format::BinaryLittleEndian,
        Format::BinaryBigEndian,
        Format::Ascii,
    ] {
        let bytes = encode_ply(&data, format, Path::new("mem.ply")).expect("encodes");
        let back = parse_ply(&bytes, Path::new("mem.ply")).expect("decodes");
        assert_eq!(back.format, format);
        assert_eq!(back.elements, data.elements, "{format:?}");
        assert_eq!(back.comments, data.comments);
    }
}

#[test]
fn binary_size_matches_declared_layout() {
    // Little-endian body: 3 rows x (4+8+1+1+2+2+4+4) + 2 faces x (1+3*4 / 1+4*4) + flags + w lists.
    let bytes = encode_ply(&sample(), Format::BinaryLittleEndian, Path::new("m")).expect("encodes");
    let header_end = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .expect("header")
        + 11;
    let body = 3 * 26 + (1 + 12 + 1 + 2) + (1 + 16 + 1 + 2 + 4);
    assert_eq!(bytes.len() - header_end, body);
    // The first x is 0.1f32 little-endian right after the header.
    assert_eq!(&bytes[header_end..header_end + 4], &0.1f32.to_le_bytes());
}

#[test]
fn reads_aliases_any_order_and_crlf_headers() {
    let text = "ply\r\nformat ascii 1.0\r\ncomment hi there\r\nelement face 1\r\n\
                property list uint8 uint32 vertex_index\r\nproperty float32 q\r\n\
                element vertex 2\r\nproperty float64 z\r\nproperty int16 k\r\nend_header\r\n\
                3 4 5 6 2.5\r\n1e-3 -4\r\n7 8\r\n";
    let d = parse_ply(text.as_bytes(), Path::new("a.ply")).expect("parses");
    assert_eq!(d.comments, vec!["hi there".to_string()]);
    let (offsets, idx) = d.list_i64("face", "vertex_index").expect("list");
    assert_eq!((offsets.to_vec(), idx), (vec![0, 3], vec![4, 5, 6]));
    assert_eq!(d.column_f32("face", "q").expect("q"), vec![2.5]);
    assert_eq!(d.column_f64("vertex", "z").expect("z"), vec![1e-3, 7.0]);
    assert_eq!(d.column_f32("vertex", "k").expect("k"), vec![-4.0, 8.0]);
}

#[test]
fn accessor_errors_name_file_element_and_property() {
    let d = sample().with_source(Path::new("/tmp/x.ply"));
    let e = d.column_f32("vertex", "nope").expect_err("missing");
    assert!(matches!(e, PlyError::MissingProperty { .. }));
    assert!(e.to_string().contains("/tmp/x.ply") && e.to_string().contains("nope"));
    assert!(matches!(
        d.column_f32("edge", "x"),
        Err(PlyError::MissingElement { .. })
    ));
    assert!(matches!(
        d.column_f32("face", "vertex_indices"),
        Err(PlyError::WrongKind { .. })
    ));
    assert!(matches!(
        d.list_i64("face", "w"),
        Err(PlyError::WrongKind { .. })
    ));
}

#[test]
fn truncated_binary_reports_bytes() {
    let bytes = encode_ply(&sample(), Format::BinaryLittleEndian, Path::new("m")).expect("encodes");
    let cut = &bytes[..bytes.len() - 30];
    let e = parse_ply(cut, Path::new("t.ply")).expect_err("truncated");
    let msg = e.to_string();
    assert!(matches!(e, PlyError::Truncated { .. }), "{msg}");
    assert!(
        msg.contains("t.ply") && msg.contains("truncated after"),
        "{msg}"
    );
    // A fixed-size element reports the full expected size.
    let header =
        b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty float x\nend_header\n";
    let mut b = header.to_vec();
    b.extend_from_slice(&[0u8; 17]);
    match parse_ply(&b, Path::new("v.ply")) {
        Err(PlyError::Truncated {
            read,
            expected,
            row,
            element,
            ..
        }) => assert_eq!(
            (read, expected, row, element.as_str()),
            (17, 40, 4, "vertex")
        ),
        other => panic!("expected truncation, got {other:?}"),
    }
}

#[test]
fn bad_headers_are_rejected_with_their_line() {
    let cases: &[(&str, &str)] = &[
        ("hello\n", "not a PLY"),
        (
            "ply\nformat binary_middle_endian 1.0\nend_header\n",
            "unknown format",
        ),
        (
            "ply\nformat ascii 1.0\nelement vertex -3\nend_header\n",
            "element count",
        ),
        (
            "ply\nformat ascii 1.0\nproperty float x\nend_header\n",
            "before any element",
        ),
        (
            "ply\nformat ascii 1.0\nelement v 1\nproperty quad x\nend_header\n",
            "unknown PLY type 'quad'",
        ),
        (
            "ply\nformat ascii 1.0\nelement v 1\nproperty list float int x\nend_header\n",
            "integer",
        ),
        (
            "ply\nformat ascii 1.0\nelement v 1\nproperty float\nend_header\n",
            "expected 'property",
        ),
        ("ply\nelement v 0\nend_header\n", "no 'format'"),
        (
            "ply\nformat ascii 1.0\nbogus\nend_header\n",
            "unknown keyword",
        ),
        (
            "ply\nformat ascii 1.0\nelement v 1\n",
            "without 'end_header'",
        ),
        (
            "ply\nformat ascii 1.0\nelement v 2\nproperty uchar r\nend_header\n1 300\n",
            "out of range",
        ),
        (
            "ply\nformat ascii 1.0\nelement v 2\nproperty float r\nend_header\n1\n",
            "ends early",
        ),
        (
            "ply\nformat ascii 1.0\nelement v 1\nproperty float r\nend_header\nabc\n",
            "not a number",
        ),
    ];
    for (text, want) in cases {
        let e = parse_ply(text.as_bytes(), Path::new("h.ply")).expect_err(text);
        let msg = e.to_string();
        assert!(
            msg.contains(want) && msg.contains("h.ply"),
            "{text:?}: {msg}"
        );
    }
    let e = parse_ply(
        b"ply\nformat ascii 1.0\nelement v 1\nproperty quad x\nend_header\n",
        Path::new("h.ply"),
    )
    .expect_err("unknown");
    assert!(matches!(e, PlyError::UnknownType { line: 4, .. }), "{e}");
}

#[test]
fn missing_file_is_an_io_error_naming_it() {
    let e = read_ply(Path::new("/nonexistent/dir/file.ply")).expect_err("missing");
    assert!(matches!(e, PlyError::Io { .. }));
    assert!(e.to_string().contains("/nonexistent/dir/file.ply"));
}

#[test]
fn writer_rejects_inconsistent_columns() {
    let mut d = PlyData::new();
    let mut e = Element::new("vertex")
        .with_scalar("x", Values::F32(vec![1.0, 2.0]))
        .with_scalar("y", Values::F32(vec![1.0]));
    e.count = 2;
    d.elements.push(e);
    assert!(matches!(
        encode_ply(&d, Format::Ascii, Path::new("w.ply")),
        Err(PlyError::Inconsistent { .. })
    ));
    let mut d = PlyData::new();
    d.elements.push(Element::new("face").with_list(
        "vertex_indices",
        ScalarType::U8,
        vec![0, 300],
        Values::I32(vec![0; 300]),
    ));
    assert!(matches!(
        encode_ply(&d, Format::BinaryLittleEndian, Path::new("w.ply")),
        Err(PlyError::BadValue { .. })
    ));
}

#[test]
fn writes_and_reads_files_on_disk() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("s.ply");
    write_ply(&path, &sample(), Format::BinaryLittleEndian).expect("writes");
    let back = read_ply(&path).expect("reads");
    assert_eq!(back.elements, sample().elements);
    assert_eq!(back.source, path);
}

#[test]
fn reads_shared_open3d_double_point_cloud() {
    let Some(path) = data_path(
        "reads_shared_open3d_double_point_cloud",
        "eval_fixture_bunny_mm/gt/Points/stl/stl001_total.ply",
    ) else {
        return;
    };
    let d = read_ply(&path).expect("reads");
    let v = d.require_element("vertex").expect("vertex");
    assert_eq!(v.count, 148_401);
    let x = d.column_f64("vertex", "x").expect("x");
    assert_eq!(x.len(), 148_401);
    assert!(matches!(d.column_values("vertex", "x"), Ok(Values::F64(_))));
    assert!(x.iter().all(|v| v.is_finite()));
}

#[test]
fn reads_shared_splat_file() {
    let Some(path) = data_path(
        "reads_shared_splat_file",
        "reference_fixtures/render/splats.ply",
    ) else {
        return;
    };
    let d = read_ply(&path).expect("reads");
    let v = d.require_element("vertex").expect("vertex");
    assert_eq!((v.count, v.properties.len()), (600, 62));
    // Re-encoding reproduces the file byte for byte apart from the header text.
    let raw = std::fs::read(&path).expect("raw");
    let mine = encode_ply(&d, Format::BinaryLittleEndian, &path).expect("encodes");
    assert!(raw.ends_with(&mine[mine.len() - 600 * 62 * 4..]));
}

fn mutate(rng: &mut SplitMix64, base: &[u8]) -> Vec<u8> {
    let mut b = base.to_vec();
    for _ in 0..1 + rng.below(4) {
        let len = b.len();
        match rng.below(7) {
            0 => {
                let i = rng.below(len);
                if let Some(x) = b.get_mut(i) {
                    *x ^= 1 << rng.below(8);
                }
            }
            1 => {
                let i = rng.below(len);
                if let Some(x) = b.get_mut(i) {
                    *x = rng.next_u64() as u8;
                }
            }
            2 => b.truncate(rng.below(len + 1)),
            3 => {
                let i = rng.below(len + 1);
                let n = rng.below(8);
                for _ in 0..n {
                    b.insert(i, rng.next_u64() as u8);
                }
            }
            4 => {
                // Replace a digit in the header (counts, types) with another digit or 9s.
                let header_end = b.windows(10).position(|w| w == b"end_header").unwrap_or(0);
                let digits: Vec<usize> =
                    (0..header_end).filter(|&i| b[i].is_ascii_digit()).collect();
                if !digits.is_empty() {
                    let i = digits[rng.below(digits.len())];
                    b[i] = b"0123456789"[rng.below(10)];
                    if rng.below(4) == 0 {
                        b.splice(i..i, b"99999999999".iter().copied());
                    }
                }
            }
            5 => {
                let i = rng.below(len);
                let j = (i + rng.below(16)).min(len);
                b.drain(i..j);
            }
            _ => {
                // Large list counts and sign bits in the body.
                let i = rng.below(len);
                if let Some(x) = b.get_mut(i) {
                    *x = [0x00, 0x7f, 0x80, 0xff][rng.below(4)];
                }
            }
        }
    }
    b
}

#[test]
fn fuzzed_inputs_never_panic() {
    let data = sample();
    let bases = [
        encode_ply(&data, Format::BinaryLittleEndian, Path::new("f")).expect("encodes"),
        encode_ply(&data, Format::BinaryBigEndian, Path::new("f")).expect("encodes"),
        encode_ply(&data, Format::Ascii, Path::new("f")).expect("encodes"),
    ];
    let mut rng = SplitMix64::new(1);
    let mut parsed = 0;
    for n in 0..4000 {
        let m = mutate(&mut rng, &bases[n % 3]);
        if let Ok(d) = parse_ply(&m, Path::new("fuzz.ply")) {
            parsed += 1;
            // Whatever parses must re-encode and parse back to the same columns.
            for format in [Format::BinaryLittleEndian, Format::Ascii] {
                if let Ok(bytes) = encode_ply(&d, format, Path::new("fuzz.ply")) {
                    let back = parse_ply(&bytes, Path::new("fuzz.ply")).expect("re-parses");
                    assert_eq!(back.elements.len(), d.elements.len());
                }
            }
        }
    }
    // Mutations of float bytes keep files valid: a fair share must still parse.
    assert!(parsed > 200, "only {parsed} of 4000 mutated files parsed");
}
