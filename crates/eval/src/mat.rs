//! A reader for MATLAB v5 `.mat` files, enough for the DTU evaluation files: `ObsMask{N}_10.mat`
//! (`ObsMask` uint8/logical 3D array, `BB` 2x3 double, `Res` scalar) and `Plane{N}.mat` (`P` 4x1).
//!
//! Format (MathWorks "MAT-File Format", level 5): a 128-byte header (text, subsystem offset,
//! version, endian indicator `IM`/`MI`), then data elements, each an 8-byte tag (type, byte count;
//! or the 4-byte "small element" form with the count in the upper 16 bits) followed by the data,
//! padded to 8 bytes. `miCOMPRESSED` elements hold a zlib stream that inflates to further elements;
//! `miMATRIX` elements hold sub-elements: array flags (class, logical/complex bits), dimensions,
//! name and the real part, whose storage type may be narrower than the class (MATLAB stores a
//! double array of small integers as `miUINT8`). Values are kept in MATLAB's column-major order.
//! Cells, structs, sparse, char and complex arrays are recognised and reported as unsupported when
//! asked for, not decoded: the evaluation never needs them.

use std::io::Read;
use std::path::{Path, PathBuf};

/// Why a `.mat` file cannot be read or lacks what was asked for.
#[derive(Debug, thiserror::Error)]
pub enum MatError {
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: not a MATLAB v5 .mat file ({reason})", path.display())]
    NotMat { path: PathBuf, reason: String },
    #[error("{}: corrupt .mat file: {reason}", path.display())]
    Corrupt { path: PathBuf, reason: String },
    #[error("{}: no variable '{name}' (found: {found})", path.display())]
    MissingVariable {
        path: PathBuf,
        name: String,
        found: String,
    },
    #[error("{}: variable '{name}': {reason}", path.display())]
    BadVariable {
        path: PathBuf,
        name: String,
        reason: String,
    },
}

/// Decoded values of one array, column-major.
#[derive(Clone, Debug, PartialEq)]
pub enum MatValues {
    /// `uint8` and `logical` arrays, kept as bytes (an observation mask is millions of them).
    U8(Vec<u8>),
    /// Every other numeric class, converted to f64.
    F64(Vec<f64>),
    /// A class this reader does not decode (cell, struct, char, sparse, complex ...).
    Unsupported(String),
}

/// One named array of a `.mat` file.
#[derive(Clone, Debug, PartialEq)]
pub struct MatArray {
    pub name: String,
    /// MATLAB dimensions (at least two).
    pub dims: Vec<usize>,
    pub logical: bool,
    pub values: MatValues,
}

/// The arrays of a `.mat` file, in file order.
#[derive(Clone, Debug)]
pub struct MatFile {
    pub path: PathBuf,
    pub arrays: Vec<MatArray>,
}

const MI_INT8: u32 = 1;
const MI_UINT8: u32 = 2;
const MI_INT16: u32 = 3;
const MI_UINT16: u32 = 4;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_SINGLE: u32 = 7;
const MI_DOUBLE: u32 = 9;
const MI_INT64: u32 = 12;
const MI_UINT64: u32 = 13;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;
const MX_UINT8: u32 = 9;

/// Cursor over a buffer of data elements in the file's byte order.
struct Elements<'a> {
    bytes: &'a [u8],
    pos: usize,
    big_endian: bool,
}

impl<'a> Elements<'a> {
    fn u32_at(&self, at: usize) -> Option<u32> {
        let b: [u8; 4] = self.bytes.get(at..at + 4)?.try_into().ok()?;
        Some(if self.big_endian {
            u32::from_be_bytes(b)
        } else {
            u32::from_le_bytes(b)
        })
    }

    /// The next element as (type, data), or `None` at the end of the buffer.
    fn next_element(&mut self) -> Result<Option<(u32, &'a [u8])>, String> {
        if self.pos >= self.bytes.len() {
            return Ok(None);
        }
        let at = self.pos;
        let word = self
            .u32_at(at)
            .ok_or_else(|| format!("element tag truncated at byte {at}"))?;
        if word >> 16 != 0 {
            // Small data element: type and size share the first word, data in the next four bytes.
            let (kind, n) = (word & 0xffff, (word >> 16) as usize);
            if n > 4 {
                return Err(format!("small element at byte {at} claims {n} bytes"));
            }
            let data = self
                .bytes
                .get(at + 4..at + 4 + n)
                .ok_or_else(|| format!("small element truncated at byte {at}"))?;
            self.pos = at + 8;
            return Ok(Some((kind, data)));
        }
        let n = self
            .u32_at(at + 4)
            .ok_or_else(|| format!("element tag truncated at byte {at}"))? as usize;
        let data = self.bytes.get(at + 8..at + 8 + n).ok_or_else(|| {
            format!(
                "element at byte {at} needs {n} bytes, {} left",
                self.bytes.len().saturating_sub(at + 8)
            )
        })?;
        self.pos = at + 8 + n;
        if word != MI_COMPRESSED {
            self.pos = self.pos.div_ceil(8) * 8;
        }
        Ok(Some((word, data)))
    }
}

/// Size in bytes of one value of a numeric storage type.
fn storage_size(kind: u32) -> Option<usize> {
    match kind {
        MI_INT8 | MI_UINT8 => Some(1),
        MI_INT16 | MI_UINT16 => Some(2),
        MI_INT32 | MI_UINT32 | MI_SINGLE => Some(4),
        MI_DOUBLE | MI_INT64 | MI_UINT64 => Some(8),
        _ => None,
    }
}

/// Decodes numeric storage to f64.
fn decode_f64(kind: u32, data: &[u8], big_endian: bool) -> Vec<f64> {
    let size = storage_size(kind).unwrap_or(1);
    data.chunks_exact(size)
        .map(|c| {
            let mut b = [0u8; 8];
            b[..size].copy_from_slice(c);
            if big_endian {
                b[..size].reverse();
            }
            match kind {
                MI_INT8 => f64::from(b[0] as i8),
                MI_UINT8 => f64::from(b[0]),
                MI_INT16 => f64::from(i16::from_le_bytes([b[0], b[1]])),
                MI_UINT16 => f64::from(u16::from_le_bytes([b[0], b[1]])),
                MI_INT32 => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                MI_UINT32 => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                MI_SINGLE => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                MI_INT64 => i64::from_le_bytes(b) as f64,
                MI_UINT64 => u64::from_le_bytes(b) as f64,
                _ => f64::from_le_bytes(b),
            }
        })
        .collect()
}

fn class_name(class: u32) -> &'static str {
    match class {
        1 => "cell",
        2 => "struct",
        3 => "object",
        4 => "char",
        5 => "sparse",
        6 => "double",
        7 => "single",
        8 => "int8",
        9 => "uint8",
        10 => "int16",
        11 => "uint16",
        12 => "int32",
        13 => "uint32",
        14 => "int64",
        15 => "uint64",
        _ => "unknown",
    }
}

/// Parses the content of one `miMATRIX` element.
fn parse_matrix(data: &[u8], big_endian: bool) -> Result<MatArray, String> {
    let mut sub = Elements {
        bytes: data,
        pos: 0,
        big_endian,
    };
    let (kind, flags) = sub.next_element()?.ok_or("matrix without array flags")?;
    if kind != MI_UINT32 || flags.len() < 4 {
        return Err(format!("matrix array flags have type {kind}"));
    }
    let flag_word = Elements {
        bytes: flags,
        pos: 0,
        big_endian,
    }
    .u32_at(0)
    .ok_or("array flags truncated")?;
    let class = flag_word & 0xff;
    let complex = flag_word & 0x800 != 0;
    let logical = flag_word & 0x200 != 0;
    let (kind, dims_raw) = sub.next_element()?.ok_or("matrix without dimensions")?;
    if kind != MI_INT32 || dims_raw.len() % 4 != 0 || dims_raw.len() < 8 {
        return Err(format!(
            "matrix dimensions have type {kind}, {} bytes",
            dims_raw.len()
        ));
    }
    let dims: Vec<usize> = decode_f64(MI_INT32, dims_raw, big_endian)
        .into_iter()
        .map(|d| d.max(0.0) as usize)
        .collect();
    let (kind, name_raw) = sub.next_element()?.ok_or("matrix without a name")?;
    if kind != MI_INT8 && kind != MI_UINT8 {
        return Err(format!("matrix name has type {kind}"));
    }
    let name = String::from_utf8_lossy(name_raw).into_owned();
    let numeric = (6..=15).contains(&class);
    if !numeric || complex {
        let what = if complex {
            "complex"
        } else {
            class_name(class)
        };
        return Ok(MatArray {
            name,
            dims,
            logical,
            values: MatValues::Unsupported(what.to_string()),
        });
    }
    let count = dims
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .ok_or("dimensions overflow")?;
    let (kind, real) = match sub.next_element()? {
        Some(e) => e,
        None if count == 0 => (MI_DOUBLE, &[][..]),
        None => return Err(format!("'{name}': matrix without data")),
    };
    let size = storage_size(kind).ok_or_else(|| format!("'{name}': data has type {kind}"))?;
    if real.len() != count * size {
        return Err(format!(
            "'{name}': {} data bytes for {count} values of {size} bytes (dims {dims:?})",
            real.len()
        ));
    }
    let values = if class == MX_UINT8 && kind == MI_UINT8 {
        MatValues::U8(real.to_vec())
    } else if class == MX_UINT8 {
        MatValues::U8(
            decode_f64(kind, real, big_endian)
                .into_iter()
                .map(|v| v.clamp(0.0, 255.0) as u8)
                .collect(),
        )
    } else {
        MatValues::F64(decode_f64(kind, real, big_endian))
    };
    Ok(MatArray {
        name,
        dims,
        logical,
        values,
    })
}

/// Collects every matrix in a buffer of elements, inflating compressed ones.
fn parse_elements(bytes: &[u8], big_endian: bool, out: &mut Vec<MatArray>) -> Result<(), String> {
    let mut elements = Elements {
        bytes,
        pos: 0,
        big_endian,
    };
    while let Some((kind, data)) = elements.next_element()? {
        match kind {
            MI_MATRIX => out.push(parse_matrix(data, big_endian)?),
            MI_COMPRESSED => {
                let mut inflated = Vec::new();
                flate2::read::ZlibDecoder::new(data)
                    .read_to_end(&mut inflated)
                    .map_err(|e| format!("compressed element does not inflate: {e}"))?;
                parse_elements(&inflated, big_endian, out)?;
            }
            _ => {}
        }
    }
    Ok(())
}

impl MatFile {
    /// Reads and decodes a `.mat` file.
    pub fn read(path: &Path) -> Result<Self, MatError> {
        let bytes = std::fs::read(path).map_err(|source| MatError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(path, &bytes)
    }

    /// Decodes the bytes of a `.mat` file; `path` only names it in errors.
    pub fn parse(path: &Path, bytes: &[u8]) -> Result<Self, MatError> {
        let not_mat = |reason: &str| MatError::NotMat {
            path: path.to_path_buf(),
            reason: reason.to_string(),
        };
        if bytes.len() < 128 {
            return Err(not_mat("shorter than the 128-byte header"));
        }
        if bytes.starts_with(b"MATLAB 7.3") {
            return Err(not_mat(
                "MATLAB 7.3 (HDF5) files are not supported; save with -v7",
            ));
        }
        let big_endian = match &bytes[126..128] {
            b"IM" => false,
            b"MI" => true,
            _ => return Err(not_mat("no endian indicator in the header")),
        };
        let mut arrays = Vec::new();
        parse_elements(&bytes[128..], big_endian, &mut arrays).map_err(|reason| {
            MatError::Corrupt {
                path: path.to_path_buf(),
                reason,
            }
        })?;
        Ok(Self {
            path: path.to_path_buf(),
            arrays,
        })
    }

    /// The array called `name`.
    pub fn get(&self, name: &str) -> Result<&MatArray, MatError> {
        self.arrays
            .iter()
            .find(|a| a.name == name)
            .ok_or_else(|| MatError::MissingVariable {
                path: self.path.clone(),
                name: name.to_string(),
                found: self
                    .arrays
                    .iter()
                    .map(|a| a.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    fn bad(&self, name: &str, reason: String) -> MatError {
        MatError::BadVariable {
            path: self.path.clone(),
            name: name.to_string(),
            reason,
        }
    }

    /// The numeric array `name` as f64 values (column-major) with its dimensions.
    pub fn f64_array(&self, name: &str) -> Result<(Vec<usize>, Vec<f64>), MatError> {
        let a = self.get(name)?;
        let values = match &a.values {
            MatValues::F64(v) => v.clone(),
            MatValues::U8(v) => v.iter().map(|&b| f64::from(b)).collect(),
            MatValues::Unsupported(what) => {
                return Err(self.bad(name, format!("{what} arrays are not supported")))
            }
        };
        Ok((a.dims.clone(), values))
    }

    /// The numeric array `name` as bytes (nonzero = true for masks) with its dimensions.
    pub fn u8_array(&self, name: &str) -> Result<(Vec<usize>, Vec<u8>), MatError> {
        let a = self.get(name)?;
        let values = match &a.values {
            MatValues::U8(v) => v.clone(),
            MatValues::F64(v) => v.iter().map(|&x| u8::from(x != 0.0)).collect(),
            MatValues::Unsupported(what) => {
                return Err(self.bad(name, format!("{what} arrays are not supported")))
            }
        };
        Ok((a.dims.clone(), values))
    }

    /// The numeric array `name`, which must hold exactly `count` values.
    pub fn f64_values(&self, name: &str, count: usize) -> Result<Vec<f64>, MatError> {
        let (dims, values) = self.f64_array(name)?;
        if values.len() != count {
            return Err(self.bad(
                name,
                format!("expected {count} values, found dims {dims:?}"),
            ));
        }
        if let Some(v) = values.iter().find(|v| !v.is_finite()) {
            return Err(self.bad(name, format!("non-finite value {v}")));
        }
        Ok(values)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    /// A little-endian element: tag, data, padding to 8 bytes.
    fn element(kind: u32, data: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        out.extend_from_slice(&kind.to_le_bytes());
        out.extend_from_slice(&(data.len() as u32).to_le_bytes());
        out.extend_from_slice(data);
        while out.len() % 8 != 0 {
            out.push(0);
        }
        out
    }

    fn matrix(name: &str, class: u32, dims: &[i32], kind: u32, data: &[u8]) -> Vec<u8> {
        let mut content = element(MI_UINT32, &[class as u8, 0, 0, 0, 0, 0, 0, 0]);
        let dims: Vec<u8> = dims.iter().flat_map(|d| d.to_le_bytes()).collect();
        content.extend(element(MI_INT32, &dims));
        content.extend(element(MI_INT8, name.as_bytes()));
        content.extend(element(kind, data));
        element(MI_MATRIX, &content)
    }

    fn header() -> Vec<u8> {
        let mut h = b"MATLAB 5.0 MAT-file, written by a test".to_vec();
        h.resize(124, b' ');
        h.extend_from_slice(&[0x00, 0x01, b'I', b'M']);
        h
    }

    fn test_file() -> Vec<u8> {
        let mut bytes = header();
        let bb: Vec<u8> = [1.0f64, 4.0, 2.0, 5.0, 3.0, 6.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        bytes.extend(matrix("BB", 6, &[2, 3], MI_DOUBLE, &bb));
        // A double scalar stored as miUINT8, as MATLAB does for small integers.
        bytes.extend(matrix("Res", 6, &[1, 1], MI_UINT8, &[4]));
        let mask = matrix(
            "ObsMask",
            9,
            &[2, 2, 2],
            MI_UINT8,
            &[1, 0, 0, 1, 1, 1, 0, 0],
        );
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        z.write_all(&mask).expect("in memory");
        let compressed = z.finish().expect("in memory");
        bytes.extend_from_slice(&MI_COMPRESSED.to_le_bytes());
        bytes.extend_from_slice(&(compressed.len() as u32).to_le_bytes());
        bytes.extend_from_slice(&compressed);
        bytes
    }

    #[test]
    fn reads_plain_and_compressed_matrices_with_narrow_storage() {
        let f = MatFile::parse(Path::new("t.mat"), &test_file()).expect("valid");
        let (dims, bb) = f.f64_array("BB").expect("BB");
        assert_eq!(dims, vec![2, 3]);
        assert_eq!(bb, vec![1.0, 4.0, 2.0, 5.0, 3.0, 6.0]);
        assert_eq!(f.f64_values("Res", 1).expect("Res"), vec![4.0]);
        let (dims, mask) = f.u8_array("ObsMask").expect("mask");
        assert_eq!(dims, vec![2, 2, 2]);
        assert_eq!(mask, vec![1, 0, 0, 1, 1, 1, 0, 0]);
    }

    #[test]
    fn bad_files_give_typed_errors() {
        let p = Path::new("t.mat");
        let good = test_file();
        let cut = &good[..good.len() - 20];
        assert!(matches!(
            MatFile::parse(p, cut),
            Err(MatError::Corrupt { .. })
        ));
        assert!(matches!(
            MatFile::parse(p, b"hello"),
            Err(MatError::NotMat { .. })
        ));
        let f = MatFile::parse(p, &good).expect("valid");
        let e = f.get("P").expect_err("no P");
        assert!(e.to_string().contains("no variable 'P'") && e.to_string().contains("ObsMask"));
        assert!(matches!(
            f.f64_values("BB", 4),
            Err(MatError::BadVariable { .. })
        ));
        let missing = MatFile::read(Path::new("/nonexistent/ObsMask1_10.mat"));
        let e = missing.expect_err("missing");
        assert!(matches!(e, MatError::Io { .. }));
        assert!(e.to_string().contains("ObsMask1_10.mat"));
    }

    #[test]
    fn reads_the_dtu_fixture_files() {
        let Some(dir) = scene::test_data::data_path(
            "reads_the_dtu_fixture_files",
            "eval_fixture_bunny_mm/gt/ObsMask",
        ) else {
            return;
        };
        let plane = MatFile::read(&dir.join("Plane1.mat")).expect("plane");
        assert_eq!(
            plane.f64_values("P", 4).expect("P"),
            vec![0.0, 0.0, 0.0, 1.0]
        );
        let obs = MatFile::read(&dir.join("ObsMask1_10.mat")).expect("mask");
        let (dims, mask) = obs.u8_array("ObsMask").expect("ObsMask");
        assert_eq!(dims, vec![167, 166, 132]);
        assert!(mask.len() == 167 * 166 * 132 && mask.iter().all(|&m| m == 1));
        assert_eq!(obs.f64_values("Res", 1).expect("Res"), vec![1.0]);
        let bb = obs.f64_values("BB", 6).expect("BB");
        assert!(bb.iter().all(|v| v.is_finite()) && bb[1] > bb[0]);
    }
}
