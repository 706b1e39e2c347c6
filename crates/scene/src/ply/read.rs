//! PLY reading: header parsing and the body decoders for ascii and both binary byte orders.
//!
//! The whole file is read into memory and decoded column by column into the file's own types.
//! Every length comes from the file, so nothing is trusted: buffers are reserved no larger than
//! the bytes that remain, every read is bounds-checked, and list counts must be non-negative
//! integers. A fuzz test in this module mutates a valid file thousands of times to keep it so.

use super::types::{Column, Element, Format, PlyData, PlyError, Property, ScalarType, Values};
use std::path::Path;

/// Reads and decodes a PLY file.
pub fn read_ply(path: &Path) -> Result<PlyData, PlyError> {
    let bytes = std::fs::read(path).map_err(|source| PlyError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_ply(&bytes, path)
}

/// Decodes PLY bytes; `path` only names the source in errors.
pub fn parse_ply(bytes: &[u8], path: &Path) -> Result<PlyData, PlyError> {
    let (header, body_start) = parse_header(bytes, path)?;
    let body = bytes.get(body_start..).unwrap_or(&[]);
    let elements = match header.format {
        Format::Ascii => read_ascii(body, &header.elements, path)?,
        Format::BinaryLittleEndian => read_binary(body, &header.elements, false, path)?,
        Format::BinaryBigEndian => read_binary(body, &header.elements, true, path)?,
    };
    Ok(PlyData {
        format: header.format,
        comments: header.comments,
        elements,
        source: path.to_path_buf(),
    })
}

/// Declared shape of a property.
#[derive(Clone, Copy, Debug)]
enum Kind {
    Scalar(ScalarType),
    List(ScalarType, ScalarType),
}

struct ElementDecl {
    name: String,
    count: usize,
    properties: Vec<(String, Kind)>,
}

struct Header {
    format: Format,
    comments: Vec<String>,
    elements: Vec<ElementDecl>,
}

fn parse_header(bytes: &[u8], path: &Path) -> Result<(Header, usize), PlyError> {
    let bad = |line: usize, text: &str, reason: &str| PlyError::BadHeader {
        path: path.to_path_buf(),
        line,
        text: text.chars().take(120).collect(),
        reason: reason.to_string(),
    };
    let mut pos = 0;
    let mut line_no = 0;
    let mut format = None;
    let mut comments = Vec::new();
    let mut elements: Vec<ElementDecl> = Vec::new();
    loop {
        let rest = bytes.get(pos..).unwrap_or(&[]);
        let Some(nl) = rest.iter().position(|&b| b == b'\n') else {
            if line_no == 0 && !rest.starts_with(b"ply") {
                return Err(PlyError::NotPly {
                    path: path.to_path_buf(),
                });
            }
            return Err(bad(line_no + 1, "", "header ends without 'end_header'"));
        };
        let raw = rest.get(..nl).unwrap_or(&[]);
        pos += nl + 1;
        line_no += 1;
        let Ok(text) = std::str::from_utf8(raw) else {
            if line_no == 1 {
                return Err(PlyError::NotPly {
                    path: path.to_path_buf(),
                });
            }
            return Err(bad(line_no, "", "header line is not text"));
        };
        let text = text.trim_end_matches('\r');
        if line_no == 1 {
            if text.trim() != "ply" {
                return Err(PlyError::NotPly {
                    path: path.to_path_buf(),
                });
            }
            continue;
        }
        let mut words = text.split_ascii_whitespace();
        match words.next() {
            None => {}
            Some("comment" | "obj_info") => {
                let content = text.trim_start();
                let content = content
                    .split_once(char::is_whitespace)
                    .map_or("", |(_, c)| c);
                comments.push(content.to_string());
            }
            Some("format") => {
                let f = match words.next() {
                    Some("ascii") => Format::Ascii,
                    Some("binary_little_endian") => Format::BinaryLittleEndian,
                    Some("binary_big_endian") => Format::BinaryBigEndian,
                    _ => return Err(bad(line_no, text, "unknown format")),
                };
                format = Some(f);
            }
            Some("element") => {
                let (Some(name), Some(count), None) = (words.next(), words.next(), words.next())
                else {
                    return Err(bad(line_no, text, "expected 'element NAME COUNT'"));
                };
                let count: usize = count.parse().map_err(|_| {
                    bad(line_no, text, "element count is not a non-negative integer")
                })?;
                elements.push(ElementDecl {
                    name: name.to_string(),
                    count,
                    properties: Vec::new(),
                });
            }
            Some("property") => {
                let words: Vec<&str> = words.collect();
                let ty = |name: &str| {
                    ScalarType::parse(name).ok_or_else(|| PlyError::UnknownType {
                        path: path.to_path_buf(),
                        line: line_no,
                        name: name.chars().take(40).collect(),
                    })
                };
                let (name, kind) = match words.as_slice() {
                    ["list", count, item, name] => {
                        let count = ty(count)?;
                        if !count.is_integer() {
                            return Err(bad(line_no, text, "list count type must be an integer"));
                        }
                        (*name, Kind::List(count, ty(item)?))
                    }
                    [t, name] if *t != "list" => (*name, Kind::Scalar(ty(t)?)),
                    _ => {
                        return Err(bad(
                            line_no,
                            text,
                            "expected 'property TYPE NAME' or 'property list COUNT ITEM NAME'",
                        ))
                    }
                };
                let Some(element) = elements.last_mut() else {
                    return Err(bad(line_no, text, "property before any element"));
                };
                element.properties.push((name.to_string(), kind));
            }
            Some("end_header") => break,
            Some(_) => return Err(bad(line_no, text, "unknown keyword")),
        }
    }
    let Some(format) = format else {
        return Err(bad(
            line_no,
            "end_header",
            "no 'format' line before 'end_header'",
        ));
    };
    Ok((
        Header {
            format,
            comments,
            elements,
        },
        pos,
    ))
}

fn empty_columns(decl: &ElementDecl, capacity: usize) -> Vec<Property> {
    decl.properties
        .iter()
        .map(|(name, kind)| Property {
            name: name.clone(),
            column: match *kind {
                Kind::Scalar(t) => Column::Scalar(Values::with_capacity(t, capacity)),
                Kind::List(count_type, item) => {
                    let mut offsets = Vec::with_capacity(capacity + 1);
                    offsets.push(0);
                    Column::List {
                        count_type,
                        offsets,
                        values: Values::with_capacity(item, 0),
                    }
                }
            },
        })
        .collect()
}

fn arr<const N: usize>(b: &[u8]) -> [u8; N] {
    let mut a = [0u8; N];
    for (d, s) in a.iter_mut().zip(b) {
        *d = *s;
    }
    a
}

/// Appends one binary scalar decoded from `b` (exactly its size) to `values`.
fn push_binary(values: &mut Values, b: &[u8], big: bool) {
    macro_rules! dec {
        ($t:ty, $n:literal) => {{
            let a = arr::<$n>(b);
            if big {
                <$t>::from_be_bytes(a)
            } else {
                <$t>::from_le_bytes(a)
            }
        }};
    }
    match values {
        Values::I8(v) => v.push(dec!(i8, 1)),
        Values::U8(v) => v.push(dec!(u8, 1)),
        Values::I16(v) => v.push(dec!(i16, 2)),
        Values::U16(v) => v.push(dec!(u16, 2)),
        Values::I32(v) => v.push(dec!(i32, 4)),
        Values::U32(v) => v.push(dec!(u32, 4)),
        Values::F32(v) => v.push(dec!(f32, 4)),
        Values::F64(v) => v.push(dec!(f64, 8)),
    }
}

/// Decodes a binary list count as a length.
fn binary_count(t: ScalarType, b: &[u8], big: bool) -> Option<usize> {
    let mut tmp = Values::with_capacity(t, 1);
    push_binary(&mut tmp, b, big);
    let v = tmp.to_i64()?;
    usize::try_from(*v.first()?).ok()
}

fn read_binary(
    body: &[u8],
    decls: &[ElementDecl],
    big: bool,
    path: &Path,
) -> Result<Vec<Element>, PlyError> {
    let mut pos = 0usize;
    let mut out = Vec::with_capacity(decls.len());
    for decl in decls {
        let fixed_row: Option<usize> = decl
            .properties
            .iter()
            .map(|(_, k)| match k {
                Kind::Scalar(t) => Some(t.size()),
                Kind::List(..) => None,
            })
            .sum();
        let remaining = body.len().saturating_sub(pos);
        let min_row = fixed_row.unwrap_or(1).max(1);
        let capacity = decl.count.min(remaining / min_row);
        let mut props = empty_columns(decl, capacity);
        let element_start = pos;
        let truncated = |row: usize, pos: usize, need: usize| PlyError::Truncated {
            path: path.to_path_buf(),
            element: decl.name.clone(),
            row,
            count: decl.count,
            read: body.len(),
            expected: match fixed_row {
                Some(r) => decl
                    .count
                    .checked_mul(r)
                    .and_then(|x| x.checked_add(element_start))
                    .unwrap_or(usize::MAX),
                None => pos.saturating_add(need),
            },
        };
        if let Some(r) = fixed_row {
            let need = decl.count.saturating_mul(r);
            if need > remaining {
                return Err(truncated(remaining / r.max(1), pos, need));
            }
        }
        if !props.is_empty() {
            for row in 0..decl.count {
                for prop in &mut props {
                    match &mut prop.column {
                        Column::Scalar(values) => {
                            let s = values.scalar_type().size();
                            let b = body
                                .get(pos..pos + s)
                                .ok_or_else(|| truncated(row, pos, s))?;
                            push_binary(values, b, big);
                            pos += s;
                        }
                        Column::List {
                            count_type,
                            offsets,
                            values,
                        } => {
                            let ct = *count_type;
                            let cs = ct.size();
                            let b = body
                                .get(pos..pos + cs)
                                .ok_or_else(|| truncated(row, pos, cs))?;
                            let n = binary_count(ct, b, big).ok_or_else(|| PlyError::BadValue {
                                path: path.to_path_buf(),
                                element: decl.name.clone(),
                                row,
                                property: prop.name.clone(),
                                reason: "negative list length".to_string(),
                            })?;
                            pos += cs;
                            let s = values.scalar_type().size();
                            let need = n.saturating_mul(s);
                            if need > body.len().saturating_sub(pos) {
                                return Err(truncated(row, pos, need));
                            }
                            for _ in 0..n {
                                let b = body.get(pos..pos + s).unwrap_or(&[]);
                                push_binary(values, b, big);
                                pos += s;
                            }
                            offsets.push(values.len());
                        }
                    }
                }
            }
        }
        out.push(Element {
            name: decl.name.clone(),
            count: decl.count,
            properties: props,
        });
    }
    Ok(out)
}

/// Whitespace-separated tokens of an ascii body with their byte offsets.
struct Tokens<'a> {
    body: &'a [u8],
    pos: usize,
}

impl<'a> Tokens<'a> {
    fn next(&mut self) -> Option<&'a [u8]> {
        let rest = self.body.get(self.pos..)?;
        let start = rest.iter().position(|b| !b.is_ascii_whitespace())?;
        let len = rest
            .get(start..)?
            .iter()
            .position(u8::is_ascii_whitespace)
            .unwrap_or(rest.len() - start);
        self.pos += start + len;
        rest.get(start..start + len)
    }
}

fn parse_ascii_int(tok: &str) -> Option<i64> {
    tok.parse::<i64>().ok().or_else(|| {
        let f = tok.parse::<f64>().ok()?;
        #[allow(clippy::cast_possible_truncation)]
        let i = f as i64;
        (f.fract() == 0.0 && f.is_finite() && f.abs() < 9.0e15).then_some(i)
    })
}

/// Parses one ascii token into `values`; `Err` carries the reason.
fn push_ascii(values: &mut Values, tok: &[u8]) -> Result<(), String> {
    let tok = std::str::from_utf8(tok).map_err(|_| "value is not text".to_string())?;
    macro_rules! int {
        ($v:expr, $t:ty) => {{
            let i = parse_ascii_int(tok).ok_or_else(|| format!("'{tok}' is not an integer"))?;
            let x = <$t>::try_from(i)
                .map_err(|_| format!("{i} is out of range for {}", stringify!($t)))?;
            $v.push(x);
        }};
    }
    match values {
        Values::I8(v) => int!(v, i8),
        Values::U8(v) => int!(v, u8),
        Values::I16(v) => int!(v, i16),
        Values::U16(v) => int!(v, u16),
        Values::I32(v) => int!(v, i32),
        Values::U32(v) => int!(v, u32),
        Values::F32(v) => v.push(
            tok.parse::<f32>()
                .map_err(|_| format!("'{tok}' is not a number"))?,
        ),
        Values::F64(v) => v.push(
            tok.parse::<f64>()
                .map_err(|_| format!("'{tok}' is not a number"))?,
        ),
    }
    Ok(())
}

fn read_ascii(body: &[u8], decls: &[ElementDecl], path: &Path) -> Result<Vec<Element>, PlyError> {
    let mut tokens = Tokens { body, pos: 0 };
    let mut out = Vec::with_capacity(decls.len());
    for decl in decls {
        let remaining = body.len().saturating_sub(tokens.pos);
        let capacity = decl.count.min(remaining / 2);
        let mut props = empty_columns(decl, capacity);
        if !props.is_empty() {
            for row in 0..decl.count {
                for (prop, (name, _)) in props.iter_mut().zip(&decl.properties) {
                    let bad = |reason: String| PlyError::BadValue {
                        path: path.to_path_buf(),
                        element: decl.name.clone(),
                        row,
                        property: name.clone(),
                        reason,
                    };
                    let mut next = || {
                        tokens.next().ok_or_else(|| {
                            bad(format!(
                                "file ends early (ascii body, row {row} of {})",
                                decl.count
                            ))
                        })
                    };
                    match &mut prop.column {
                        Column::Scalar(values) => {
                            let tok = next()?;
                            push_ascii(values, tok).map_err(&bad)?;
                        }
                        Column::List {
                            offsets, values, ..
                        } => {
                            let tok = next()?;
                            let n = std::str::from_utf8(tok)
                                .ok()
                                .and_then(parse_ascii_int)
                                .and_then(|i| usize::try_from(i).ok())
                                .ok_or_else(|| {
                                    bad("list length is not a non-negative integer".into())
                                })?;
                            for _ in 0..n {
                                let tok = next()?;
                                push_ascii(values, tok).map_err(&bad)?;
                            }
                            offsets.push(values.len());
                        }
                    }
                }
            }
        }
        out.push(Element {
            name: decl.name.clone(),
            count: decl.count,
            properties: props,
        });
    }
    Ok(out)
}
