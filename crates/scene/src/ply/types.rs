//! The PLY data model: scalar types, typed column buffers, elements and the whole file, plus the
//! typed error every PLY operation returns. Columns keep the file's own types so a read/write
//! round trip is lossless; accessors convert on request.

use std::path::{Path, PathBuf};

/// One of the eight PLY scalar types.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScalarType {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl ScalarType {
    /// Parses a PLY type name, classic (`uchar`) or sized (`uint8`).
    pub fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }

    /// The classic type name written in headers (`uchar`, `float`, ...), which every reader knows.
    pub fn name(self) -> &'static str {
        match self {
            Self::I8 => "char",
            Self::U8 => "uchar",
            Self::I16 => "short",
            Self::U16 => "ushort",
            Self::I32 => "int",
            Self::U32 => "uint",
            Self::F32 => "float",
            Self::F64 => "double",
        }
    }

    /// Size in bytes in the binary formats.
    pub fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    /// Whether this is an integer type.
    pub fn is_integer(self) -> bool {
        !matches!(self, Self::F32 | Self::F64)
    }
}

/// A typed buffer of scalars, one variant per PLY type.
#[derive(Clone, Debug, PartialEq)]
pub enum Values {
    I8(Vec<i8>),
    U8(Vec<u8>),
    I16(Vec<i16>),
    U16(Vec<u16>),
    I32(Vec<i32>),
    U32(Vec<u32>),
    F32(Vec<f32>),
    F64(Vec<f64>),
}

macro_rules! each_values {
    ($v:expr, $x:ident => $body:expr) => {
        match $v {
            Values::I8($x) => $body,
            Values::U8($x) => $body,
            Values::I16($x) => $body,
            Values::U16($x) => $body,
            Values::I32($x) => $body,
            Values::U32($x) => $body,
            Values::F32($x) => $body,
            Values::F64($x) => $body,
        }
    };
}
pub(crate) use each_values;

impl Values {
    /// An empty buffer of type `t` with room for `capacity` values.
    pub fn with_capacity(t: ScalarType, capacity: usize) -> Self {
        match t {
            ScalarType::I8 => Self::I8(Vec::with_capacity(capacity)),
            ScalarType::U8 => Self::U8(Vec::with_capacity(capacity)),
            ScalarType::I16 => Self::I16(Vec::with_capacity(capacity)),
            ScalarType::U16 => Self::U16(Vec::with_capacity(capacity)),
            ScalarType::I32 => Self::I32(Vec::with_capacity(capacity)),
            ScalarType::U32 => Self::U32(Vec::with_capacity(capacity)),
            ScalarType::F32 => Self::F32(Vec::with_capacity(capacity)),
            ScalarType::F64 => Self::F64(Vec::with_capacity(capacity)),
        }
    }

    /// The element type.
    pub fn scalar_type(&self) -> ScalarType {
        match self {
            Self::I8(_) => ScalarType::I8,
            Self::U8(_) => ScalarType::U8,
            Self::I16(_) => ScalarType::I16,
            Self::U16(_) => ScalarType::U16,
            Self::I32(_) => ScalarType::I32,
            Self::U32(_) => ScalarType::U32,
            Self::F32(_) => ScalarType::F32,
            Self::F64(_) => ScalarType::F64,
        }
    }

    /// Number of values.
    pub fn len(&self) -> usize {
        each_values!(self, v => v.len())
    }

    /// Whether the buffer is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Value `i` as f64 (exact for every PLY type), `None` past the end.
    #[allow(clippy::useless_conversion)] // the f64 arm of the macro
    pub fn get_f64(&self, i: usize) -> Option<f64> {
        each_values!(self, v => v.get(i).map(|&x| f64::from(x)))
    }

    /// All values converted to f32 (rounding doubles and large integers).
    pub fn to_f32(&self) -> Vec<f32> {
        match self {
            Self::F32(v) => v.clone(),
            #[allow(clippy::cast_possible_truncation)]
            Self::F64(v) => v.iter().map(|&x| x as f32).collect(),
            #[allow(clippy::cast_precision_loss)]
            Self::I32(v) => v.iter().map(|&x| x as f32).collect(),
            #[allow(clippy::cast_precision_loss)]
            Self::U32(v) => v.iter().map(|&x| x as f32).collect(),
            Self::I8(v) => v.iter().map(|&x| f32::from(x)).collect(),
            Self::U8(v) => v.iter().map(|&x| f32::from(x)).collect(),
            Self::I16(v) => v.iter().map(|&x| f32::from(x)).collect(),
            Self::U16(v) => v.iter().map(|&x| f32::from(x)).collect(),
        }
    }

    /// All values converted to f64 (exact).
    #[allow(clippy::useless_conversion)] // the f64 arm of the macro
    pub fn to_f64(&self) -> Vec<f64> {
        each_values!(self, v => v.iter().map(|&x| f64::from(x)).collect())
    }

    /// Integer values as i64; `None` for float buffers.
    pub fn to_i64(&self) -> Option<Vec<i64>> {
        match self {
            Self::F32(_) | Self::F64(_) => None,
            Self::I8(v) => Some(v.iter().map(|&x| i64::from(x)).collect()),
            Self::U8(v) => Some(v.iter().map(|&x| i64::from(x)).collect()),
            Self::I16(v) => Some(v.iter().map(|&x| i64::from(x)).collect()),
            Self::U16(v) => Some(v.iter().map(|&x| i64::from(x)).collect()),
            Self::I32(v) => Some(v.iter().map(|&x| i64::from(x)).collect()),
            Self::U32(v) => Some(v.iter().map(|&x| i64::from(x)).collect()),
        }
    }
}

/// One property's data for every row of its element.
#[derive(Clone, Debug, PartialEq)]
pub enum Column {
    /// One scalar per row.
    Scalar(Values),
    /// A variable-length list per row: row `r` holds `values[offsets[r]..offsets[r + 1]]`;
    /// `offsets.len() == rows + 1`. `count_type` is the type of the stored list length.
    List {
        count_type: ScalarType,
        offsets: Vec<usize>,
        values: Values,
    },
}

impl Column {
    /// Number of rows.
    pub fn rows(&self) -> usize {
        match self {
            Self::Scalar(v) => v.len(),
            Self::List { offsets, .. } => offsets.len().saturating_sub(1),
        }
    }
}

/// A named property column.
#[derive(Clone, Debug, PartialEq)]
pub struct Property {
    pub name: String,
    pub column: Column,
}

/// A PLY element (`vertex`, `face`, ...) with its rows stored column by column.
#[derive(Clone, Debug, PartialEq)]
pub struct Element {
    pub name: String,
    pub count: usize,
    pub properties: Vec<Property>,
}

impl Element {
    /// An element with no properties yet; `count` is set by the first column added.
    pub fn new(name: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            count: 0,
            properties: Vec::new(),
        }
    }

    /// Adds a scalar column (builder style). The caller keeps columns the same length; writing
    /// checks it.
    #[must_use]
    pub fn with_scalar(mut self, name: impl Into<String>, values: Values) -> Self {
        self.count = values.len();
        self.properties.push(Property {
            name: name.into(),
            column: Column::Scalar(values),
        });
        self
    }

    /// Adds a list column (builder style); `offsets.len()` must be rows + 1.
    #[must_use]
    pub fn with_list(
        mut self,
        name: impl Into<String>,
        count_type: ScalarType,
        offsets: Vec<usize>,
        values: Values,
    ) -> Self {
        self.count = offsets.len().saturating_sub(1);
        self.properties.push(Property {
            name: name.into(),
            column: Column::List {
                count_type,
                offsets,
                values,
            },
        });
        self
    }

    /// The column of property `name`, if present.
    pub fn column(&self, name: &str) -> Option<&Column> {
        self.properties
            .iter()
            .find(|p| p.name == name)
            .map(|p| &p.column)
    }

    /// Whether the element has a property `name`.
    pub fn has(&self, name: &str) -> bool {
        self.column(name).is_some()
    }
}

/// The three PLY encodings.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Ascii,
    BinaryLittleEndian,
    BinaryBigEndian,
}

impl Format {
    /// The name used on the `format` header line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ascii => "ascii",
            Self::BinaryLittleEndian => "binary_little_endian",
            Self::BinaryBigEndian => "binary_big_endian",
        }
    }
}

/// A whole PLY file in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct PlyData {
    /// Encoding the file was read in (writing may choose another).
    pub format: Format,
    /// `comment` and `obj_info` lines, without the keyword.
    pub comments: Vec<String>,
    pub elements: Vec<Element>,
    /// Where the data came from, used to name the file in errors of the accessors.
    pub source: PathBuf,
}

/// Why a PLY file cannot be read, written or used. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum PlyError {
    #[error("{}: cannot access file: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: not a PLY file (it must start with 'ply')", path.display())]
    NotPly { path: PathBuf },
    #[error("{}: bad PLY header line {line} '{text}': {reason}", path.display())]
    BadHeader {
        path: PathBuf,
        line: usize,
        text: String,
        reason: String,
    },
    #[error("{}: unknown PLY type '{name}' on header line {line}", path.display())]
    UnknownType {
        path: PathBuf,
        line: usize,
        name: String,
    },
    #[error("{}: element '{element}' row {row} of {count}: truncated after {read} of {expected} bytes", path.display())]
    Truncated {
        path: PathBuf,
        element: String,
        row: usize,
        count: usize,
        read: usize,
        expected: usize,
    },
    #[error("{}: element '{element}' row {row}, property '{property}': {reason}", path.display())]
    BadValue {
        path: PathBuf,
        element: String,
        row: usize,
        property: String,
        reason: String,
    },
    #[error("{}: no element '{element}'", path.display())]
    MissingElement { path: PathBuf, element: String },
    #[error("{}: element '{element}' has no property '{property}'", path.display())]
    MissingProperty {
        path: PathBuf,
        element: String,
        property: String,
    },
    #[error("{}: element '{element}' property '{property}' is {found}, expected {expected}", path.display())]
    WrongKind {
        path: PathBuf,
        element: String,
        property: String,
        found: &'static str,
        expected: &'static str,
    },
    #[error("{}: element '{element}' property '{property}' has {rows} rows, the element has {count}", path.display())]
    Inconsistent {
        path: PathBuf,
        element: String,
        property: String,
        rows: usize,
        count: usize,
    },
}

impl PlyData {
    /// An empty binary little-endian file with no elements.
    pub fn new() -> Self {
        Self {
            format: Format::BinaryLittleEndian,
            comments: Vec::new(),
            elements: Vec::new(),
            source: PathBuf::new(),
        }
    }

    /// The element `name`, if present.
    pub fn element(&self, name: &str) -> Option<&Element> {
        self.elements.iter().find(|e| e.name == name)
    }

    /// The element `name` or a [`PlyError::MissingElement`].
    pub fn require_element(&self, name: &str) -> Result<&Element, PlyError> {
        self.element(name).ok_or_else(|| PlyError::MissingElement {
            path: self.source.clone(),
            element: name.to_string(),
        })
    }

    fn scalar(&self, element: &str, property: &str) -> Result<&Values, PlyError> {
        let e = self.require_element(element)?;
        match e.column(property) {
            Some(Column::Scalar(v)) => Ok(v),
            Some(Column::List { .. }) => Err(PlyError::WrongKind {
                path: self.source.clone(),
                element: element.to_string(),
                property: property.to_string(),
                found: "a list",
                expected: "a scalar",
            }),
            None => Err(self.missing(element, property)),
        }
    }

    fn missing(&self, element: &str, property: &str) -> PlyError {
        PlyError::MissingProperty {
            path: self.source.clone(),
            element: element.to_string(),
            property: property.to_string(),
        }
    }

    /// Scalar property `property` of `element` converted to f32.
    pub fn column_f32(&self, element: &str, property: &str) -> Result<Vec<f32>, PlyError> {
        Ok(self.scalar(element, property)?.to_f32())
    }

    /// Scalar property `property` of `element` converted to f64 (exact).
    pub fn column_f64(&self, element: &str, property: &str) -> Result<Vec<f64>, PlyError> {
        Ok(self.scalar(element, property)?.to_f64())
    }

    /// Scalar property with its file type.
    pub fn column_values(&self, element: &str, property: &str) -> Result<&Values, PlyError> {
        self.scalar(element, property)
    }

    /// List property `property` of `element` as (offsets, integer values): row `r` is
    /// `values[offsets[r]..offsets[r + 1]]`. Float lists are rejected.
    pub fn list_i64(
        &self,
        element: &str,
        property: &str,
    ) -> Result<(&[usize], Vec<i64>), PlyError> {
        let e = self.require_element(element)?;
        let wrong = |found| PlyError::WrongKind {
            path: self.source.clone(),
            element: element.to_string(),
            property: property.to_string(),
            found,
            expected: "an integer list",
        };
        match e.column(property) {
            Some(Column::List {
                offsets, values, ..
            }) => {
                let v = values.to_i64().ok_or_else(|| wrong("a float list"))?;
                Ok((offsets.as_slice(), v))
            }
            Some(Column::Scalar(_)) => Err(wrong("a scalar")),
            None => Err(self.missing(element, property)),
        }
    }

    /// List property as (offsets, f32 values).
    pub fn list_f32(
        &self,
        element: &str,
        property: &str,
    ) -> Result<(&[usize], Vec<f32>), PlyError> {
        let e = self.require_element(element)?;
        match e.column(property) {
            Some(Column::List {
                offsets, values, ..
            }) => Ok((offsets.as_slice(), values.to_f32())),
            Some(Column::Scalar(_)) => Err(PlyError::WrongKind {
                path: self.source.clone(),
                element: element.to_string(),
                property: property.to_string(),
                found: "a scalar",
                expected: "a list",
            }),
            None => Err(self.missing(element, property)),
        }
    }

    /// Sets the path used in error messages.
    #[must_use]
    pub fn with_source(mut self, path: &Path) -> Self {
        self.source = path.to_path_buf();
        self
    }
}

impl Default for PlyData {
    fn default() -> Self {
        Self::new()
    }
}
