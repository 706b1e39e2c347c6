//! The host twins of the WGSL structs a kernel shares with Rust.
//!
//! A twin is declared through [`shader_struct!`], which derives `encase::ShaderType`: encase
//! places every member where WGSL's alignment rules do, so neither side spells out padding and a
//! member can be added without recounting pads. The bytes a kernel reads come from
//! [`crate::buffers::uniform_bytes`] and the record helpers beside it. The layout test below
//! parses every kernel as it is compiled and checks each twin against naga's layout of its WGSL
//! struct: size, member names and member types, in order.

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

/// Declares a struct shared with WGSL: the struct as written, deriving `encase::ShaderType`,
/// and (in tests) its [`Members`], taken from the same tokens so the list cannot drift from the
/// fields.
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

        #[cfg(test)]
        impl $crate::wgsl_types::Members for $name {
            const MEMBERS: &'static [&'static str] = &[$(stringify!($field)),*];
            const TYPES: &'static [&'static str] = &[$(stringify!($ty)),*];
        }
    };
}
pub(crate) use shader_struct;

/// The fields of a [`shader_struct!`], in declaration order: names, and types as written.
#[cfg(test)]
pub(crate) trait Members {
    const MEMBERS: &'static [&'static str];
    const TYPES: &'static [&'static str];
}

#[cfg(test)]
mod tests {
    use super::Members;
    use crate::pipeline::{Binding, KernelSpec};
    use crate::shader_constants::tests::{kernels, parse};
    use encase::ShaderType;
    use std::collections::{BTreeSet, HashMap};
    use std::num::NonZeroU64;
    use wgpu::naga;

    /// A host twin and the kernels whose sources declare its WGSL struct.
    struct Twin {
        rust: &'static str,
        wgsl: &'static str,
        kernels: Vec<&'static KernelSpec>,
        size: u64,
        members: &'static [&'static str],
        types: &'static [&'static str],
        assert_uniform_compat: fn(),
    }

    fn twin<T: ShaderType + Members>(wgsl: &'static str, kernels: &[&'static KernelSpec]) -> Twin {
        Twin {
            rust: std::any::type_name::<T>(),
            wgsl,
            kernels: kernels.to_vec(),
            size: T::min_size().get(),
            members: T::MEMBERS,
            types: T::TYPES,
            assert_uniform_compat: T::assert_uniform_compat,
        }
    }

    /// Every struct the host shares with a kernel, uniform or storage.
    fn twins() -> Vec<Twin> {
        use crate::{
            adam, backward, bins, composite, depth_normal, dpsr, isosurface, isosurface_backward,
            losses, mask_loss, mesh_loss, multiview, orientation, points, project, raster, scan,
            sh, sort, stage2_terms, surfel_terms, tsdf,
        };
        vec![
            twin::<adam::Params>("Params", &[&adam::ADAM]),
            twin::<backward::CompositeParams>("Params", &[&backward::COMPOSITE_BACKWARD]),
            twin::<backward::ReduceParams>("Params", &[&backward::SURFEL_REDUCE]),
            twin::<bins::Params>("Params", &[&bins::BINS]),
            twin::<composite::Params>("Params", &[&composite::COMPOSITE]),
            twin::<depth_normal::Params>("Params", &[&depth_normal::DEPTH_NORMAL]),
            twin::<dpsr::ScatterParams>("Params", &[&dpsr::SCATTER]),
            twin::<dpsr::SpectralParams>("Params", &[&dpsr::SPECTRAL]),
            twin::<dpsr::NormaliseParams>("Params", &[&dpsr::NORMALISE]),
            twin::<dpsr::backward::BackwardParams>(
                "Params",
                &[&dpsr::backward::GRID, &dpsr::backward::POINTS],
            ),
            twin::<dpsr::fft::PassParams>("Params", &[&dpsr::fft::FFT]),
            twin::<isosurface::Params>(
                "Params",
                &[
                    &isosurface::COUNT,
                    &isosurface::VERTICES,
                    &isosurface::TRIANGLES,
                ],
            ),
            twin::<isosurface_backward::Params>(
                "Params",
                &[&isosurface_backward::WORLD, &isosurface_backward::FIELD],
            ),
            twin::<losses::Params>("Params", &[&losses::SSIM_LOSS]),
            twin::<mask_loss::Params>("Params", &[&mask_loss::MASK_LOSS]),
            twin::<mesh_loss::Params>("Params", &[&mesh_loss::MESH_LOSS]),
            twin::<multiview::GeoParams>("Params", &[&multiview::GEOMETRIC]),
            twin::<multiview::NccParams>("Params", &[&multiview::NCC]),
            twin::<multiview::AddParams>("Params", &[&multiview::ADD]),
            twin::<multiview::GeoRec>("GeoRec", &[&multiview::GEOMETRIC, &multiview::NCC]),
            twin::<multiview::NccRec>("NccRec", &[&multiview::NCC]),
            twin::<orientation::Params>("Params", &[&orientation::ACCUMULATE]),
            twin::<points::Params>(
                "Params",
                &[&points::CLASSIFY, &points::EMIT, &points::BACKWARD],
            ),
            twin::<project::CameraParams>(
                "Camera",
                &[&project::PROJECT, &backward::PROJECT_BACKWARD],
            ),
            twin::<project::GpuSplat>(
                "Splat",
                &[
                    &project::PROJECT,
                    &bins::BINS,
                    &composite::COMPOSITE,
                    &backward::COMPOSITE_BACKWARD,
                ],
            ),
            twin::<raster::Params>(
                "Params",
                &[
                    &raster::COVER,
                    &raster::SHADE,
                    &raster::FACE_GRADS,
                    &raster::VERTEX_GRADS,
                ],
            ),
            twin::<raster::Face>("Face", &[&raster::COVER, &raster::SHADE]),
            twin::<scan::Params>("Params", &[&scan::SCAN]),
            twin::<sh::Params>("Params", &[&sh::SH]),
            twin::<sort::Params>("Params", &[&sort::RADIX]),
            twin::<stage2_terms::Params>("Params", &[&stage2_terms::STAGE2_TERMS]),
            twin::<surfel_terms::DensityParams>("Params", &[&surfel_terms::DENSITY_STATS]),
            twin::<surfel_terms::ScaleLossParams>("Params", &[&surfel_terms::SCALE_LOSS]),
            twin::<surfel_terms::ImageErrorParams>("Params", &[&surfel_terms::IMAGE_ERROR]),
            twin::<tsdf::Params>("Params", &[&tsdf::INTEGRATE]),
            twin::<tsdf::Slot>("Slot", &[&tsdf::INTEGRATE]),
        ]
    }

    /// A naga type as a twin spells it; array lengths as `_` (the twins name them by constants,
    /// and the struct size checks them).
    fn spelling(module: &naga::Module, ty: naga::Handle<naga::Type>) -> String {
        let scalar = |s: naga::Scalar| match s {
            naga::Scalar::F32 => "f32",
            naga::Scalar::U32 => "u32",
            naga::Scalar::I32 => "i32",
            _ => "?",
        };
        match module.types[ty].inner {
            naga::TypeInner::Scalar(s) => scalar(s).to_string(),
            naga::TypeInner::Vector { size, scalar: s } => {
                let prefix = match s {
                    naga::Scalar::U32 => "U",
                    naga::Scalar::I32 => "I",
                    _ => "",
                };
                format!("{prefix}Vec{}", size as u8)
            }
            naga::TypeInner::Array { base, .. } => format!("[{}; _]", spelling(module, base)),
            ref other => format!("{other:?}"),
        }
    }

    fn without_length(ty: &str) -> String {
        match ty.split_once(';') {
            Some((element, _)) if ty.starts_with('[') => format!("{element}; _]"),
            _ => ty.to_string(),
        }
    }

    /// The struct a binding holds: itself, or the element of a storage array; with its size.
    fn bound_struct(module: &naga::Module, ty: naga::Handle<naga::Type>) -> Option<(&str, u32)> {
        let t = &module.types[ty];
        match t.inner {
            naga::TypeInner::Struct { span, .. } => Some((t.name.as_deref()?, span)),
            naga::TypeInner::Array { base, .. } => bound_struct(module, base),
            _ => None,
        }
    }

    /// How `twin` differs from naga's layout of its WGSL struct in `module`, if it does.
    fn layout_mismatch(module: &naga::Module, twin: &Twin) -> Option<String> {
        let Some((members, span)) = module.types.iter().find_map(|(_, t)| match &t.inner {
            naga::TypeInner::Struct { members, span } if t.name.as_deref() == Some(twin.wgsl) => {
                Some((members, *span))
            }
            _ => None,
        }) else {
            return Some("no such WGSL struct".into());
        };
        let names: Vec<&str> = members
            .iter()
            .map(|m| m.name.as_deref().unwrap_or(""))
            .collect();
        let types: Vec<String> = members.iter().map(|m| spelling(module, m.ty)).collect();
        let rust_types: Vec<String> = twin.types.iter().map(|t| without_length(t)).collect();
        (u64::from(span) != twin.size || names != twin.members || types != rust_types).then(|| {
            format!(
                "WGSL {span} bytes {names:?} {types:?}, Rust {} bytes {:?} {rust_types:?}",
                twin.size, twin.members
            )
        })
    }

    /// For every kernel as it is compiled (header and source): each twin matches naga's layout
    /// of its WGSL struct (size, member names and types in order), every struct bound as a
    /// uniform or a storage record has a twin, and every uniform binding carries its size.
    #[test]
    fn every_shared_struct_matches_its_wgsl_layout() {
        let modules: HashMap<&str, naga::Module> = kernels()
            .into_iter()
            .map(|k| (k.label, parse(k.label, &k.wgsl())))
            .collect();
        let twins = twins();
        let twinned: BTreeSet<(&str, &str)> = twins
            .iter()
            .flat_map(|t| t.kernels.iter().map(|k| (k.label, t.wgsl)))
            .collect();
        let mut failures = Vec::new();
        let mut uniforms = BTreeSet::new();
        for spec in kernels() {
            let module = &modules[spec.label];
            for (_, var) in module.global_variables.iter() {
                let (Some(binding), Some((name, span))) =
                    (&var.binding, bound_struct(module, var.ty))
                else {
                    continue;
                };
                if !twinned.contains(&(spec.label, name)) {
                    failures.push(format!("{}: {name} is bound but has no twin", spec.label));
                }
                if var.space == naga::AddressSpace::Uniform {
                    uniforms.insert((spec.label, name));
                    let declared = spec.bindings.get(binding.binding as usize).copied();
                    if declared != NonZeroU64::new(span.into()).map(Binding::Uniform) {
                        failures.push(format!(
                            "{}: uniform {name} of {span} bytes, the spec has {declared:?}",
                            spec.label
                        ));
                    }
                }
            }
        }
        for t in &twins {
            for spec in &t.kernels {
                if let Some(m) = layout_mismatch(&modules[spec.label], t) {
                    failures.push(format!("{} {} / {}: {m}", spec.label, t.wgsl, t.rust));
                }
                if uniforms.contains(&(spec.label, t.wgsl)) {
                    // Panics (failing the test) if WGSL's uniform rules reject the twin.
                    (t.assert_uniform_compat)();
                }
            }
        }
        assert!(failures.is_empty(), "{}", failures.join("\n"));
    }
}
