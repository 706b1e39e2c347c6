//! The host twins of the WGSL structs a kernel shares with Rust.
//!
//! A twin is declared through [`shader_struct!`], which derives `encase::ShaderType`: encase
//! places every member where WGSL's alignment rules do, so neither side spells out padding and a
//! member can be added without recounting pads. The bytes a kernel reads come from
//! [`crate::buffers::uniform_bytes`] and, for records, `storage_from_records` and
//! `read_records` beside it.

/// The WGSL vector types the twins use, as newtypes encase can lay out (its own vector support
/// comes through math crates this crate does not use).
macro_rules! wgsl_vector {
    ($(#[$doc:meta])* $name:ident, $n:literal, $el:ty) => {
        $(#[$doc])*
        #[derive(Clone, Copy, Debug, Default, PartialEq)]
        pub struct $name(pub [$el; $n]);

        impl AsRef<[$el; $n]> for $name {
            fn as_ref(&self) -> &[$el; $n] {
                &self.0
            }
        }

        impl AsMut<[$el; $n]> for $name {
            fn as_mut(&mut self) -> &mut [$el; $n] {
                &mut self.0
            }
        }

        impl From<[$el; $n]> for $name {
            fn from(parts: [$el; $n]) -> Self {
                Self(parts)
            }
        }

        // All three: encase's read impls bound the concrete type on them, which must hold.
        encase::impl_vector!($n, $name, $el; using AsRef AsMut From);
    };
}

wgsl_vector!(
    /// WGSL `vec3<f32>`: 12 bytes aligned to 16, so a scalar after it takes the fourth lane.
    Vec3,
    3,
    f32
);
wgsl_vector!(
    /// WGSL `vec4<f32>`.
    Vec4,
    4,
    f32
);
wgsl_vector!(
    /// WGSL `vec4<u32>`.
    UVec4,
    4,
    u32
);

/// Declares a struct shared with WGSL: the struct as written, deriving `encase::ShaderType`.
macro_rules! shader_struct {
    (
        $(#[$attr:meta])*
        $vis:vis struct $name:ident {
            $( $(#[$field_attr:meta])* $field_vis:vis $field:ident : $ty:ty ),* $(,)?
        }
    ) => {
        $(#[$attr])*
        #[derive(encase::ShaderType)]
        $vis struct $name {
            $( $(#[$field_attr])* $field_vis $field: $ty ),*
        }
    };
}
pub(crate) use shader_struct;
