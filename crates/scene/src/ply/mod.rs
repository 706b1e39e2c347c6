//! A small generic PLY reader/writer shared by the surfel, mesh and point-cloud formats.
//!
//! Reads ascii, binary little-endian and binary big-endian files with any elements and property
//! order, all eight scalar types (classic names and `int8`/`uint8`/... aliases) and list
//! properties with any count and item types, into typed columns ([`PlyData`]). Writes any of the
//! three encodings. Hand-written because the workspace's dependency policy admits no PLY crate;
//! it is small, bounds-checked everywhere and fuzzed in its tests.

mod read;
mod types;
mod write;

pub use read::{parse_ply, read_ply};
pub use types::{Column, Element, Format, PlyData, PlyError, Property, ScalarType, Values};
pub use write::{encode_ply, write_ply};

#[cfg(test)]
mod tests;
