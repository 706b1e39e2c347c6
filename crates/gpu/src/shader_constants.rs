//! The numbers a shader shares with Rust, stated once in Rust and handed to WGSL as a generated
//! header of `const NAME: type = value;` lines that [`crate::pipeline::ComputeKernel::new`]
//! compiles in front of every kernel's source ([`crate::pipeline::KernelSpec::constants`]).
//!
//! Each value is the owner's constant itself: algorithm constants come from where the CPU twin
//! reads them (`splat`, `mesh`, `scene`: a constant the trainer's CPU losses share with a kernel
//! lives there too, below both), buffer layouts and workgroup sizes from the gpu module that
//! dispatches and reads the kernel. A WGSL file declares none of them, so a shader that names a
//! constant its kernel does not list, or one that restates it, fails to compile (and the parse
//! test of every kernel in this module's tests).
//!
//! f32 values are written in Rust's shortest round-trip form with the `f` suffix, which WGSL reads
//! as the f32 nearest to the decimal: the Rust bits exactly.

/// The value of one header constant, in the WGSL type it is declared with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ConstValue {
    U32(u32),
    I32(i32),
    F32(f32),
}

/// One `const` of a kernel's header: its WGSL name and value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShaderConst {
    pub name: &'static str,
    pub value: ConstValue,
}

/// The constructors check their values when a static is built (a failed check fails the build);
/// they are the crate's, for its kernels' statics.
impl ShaderConst {
    pub(crate) const fn u32(name: &'static str, value: u32) -> Self {
        Self {
            name,
            value: ConstValue::U32(value),
        }
    }

    pub(crate) const fn i32(name: &'static str, value: i32) -> Self {
        Self {
            name,
            value: ConstValue::I32(value),
        }
    }

    /// A finite f32 (WGSL has no constant infinities or NaN).
    pub(crate) const fn f32(name: &'static str, value: f32) -> Self {
        assert!(value.is_finite(), "WGSL constants must be finite");
        Self {
            name,
            value: ConstValue::F32(value),
        }
    }

    /// A Rust `usize` count or offset as a WGSL i32, for signed index arithmetic (checked, not
    /// wrapped).
    pub(crate) const fn signed_count(name: &'static str, value: usize) -> Self {
        assert!(value <= i32::MAX as usize, "WGSL i32 constant out of range");
        Self::i32(name, value as i32)
    }

    /// A Rust `usize` count or offset as a WGSL u32 (checked, not wrapped).
    pub(crate) const fn count(name: &'static str, value: usize) -> Self {
        assert!(value <= u32::MAX as usize, "WGSL u32 constant out of range");
        Self::u32(name, value as u32)
    }

    /// The WGSL declaration, one line.
    pub fn declaration(&self) -> String {
        let name = self.name;
        match self.value {
            ConstValue::U32(v) => format!("const {name}: u32 = {v}u;\n"),
            // i32::MIN has no literal (its magnitude overflows before the negation applies).
            ConstValue::I32(i32::MIN) => format!("const {name}: i32 = -2147483647i - 1i;\n"),
            ConstValue::I32(v) => format!("const {name}: i32 = {v}i;\n"),
            ConstValue::F32(v) => format!("const {name}: f32 = {v:?}f;\n"),
        }
    }
}

/// The WGSL declarations of `groups`, in order.
pub fn header(groups: &[&[ShaderConst]]) -> String {
    groups
        .iter()
        .flat_map(|g| g.iter())
        .map(ShaderConst::declaration)
        .collect()
}

/// `splat::render::TILE`: the tile edge in pixels of binning and compositing (`common.wgsl`).
pub static TILING: [ShaderConst; 1] = [ShaderConst::count("TILE", splat::TILE)];

/// `splat::sh`'s basis constants in f32 as the CPU casts them (`sh_eval.wgsl`), the highest
/// degree and the coefficients per colour channel of `splat::Surfels::sh`.
pub static SH_BASIS: [ShaderConst; 16] = {
    use splat::sh::{C0, C1, C2, C3, MAX_SH_DEGREE};
    [
        ShaderConst::count("SH_COEFFS", splat::SH_COEFFS),
        ShaderConst::count("MAX_SH_DEGREE", MAX_SH_DEGREE),
        ShaderConst::f32("C0", C0 as f32),
        ShaderConst::f32("C1", C1 as f32),
        ShaderConst::f32("C2_0", C2[0] as f32),
        ShaderConst::f32("C2_1", C2[1] as f32),
        ShaderConst::f32("C2_2", C2[2] as f32),
        ShaderConst::f32("C2_3", C2[3] as f32),
        ShaderConst::f32("C2_4", C2[4] as f32),
        ShaderConst::f32("C3_0", C3[0] as f32),
        ShaderConst::f32("C3_1", C3[1] as f32),
        ShaderConst::f32("C3_2", C3[2] as f32),
        ShaderConst::f32("C3_3", C3[3] as f32),
        ShaderConst::f32("C3_4", C3[4] as f32),
        ShaderConst::f32("C3_5", C3[5] as f32),
        ShaderConst::f32("C3_6", C3[6] as f32),
    ]
};

/// `splat`'s alpha clamp and threshold and plane-depth epsilon in f32 as the CPU casts them
/// (`composite.wgsl`, `composite_backward.wgsl`).
pub static COMPOSITING: [ShaderConst; 3] = [
    ShaderConst::f32("ALPHA_MAX", splat::ALPHA_MAX as f32),
    ShaderConst::f32("ALPHA_MIN", splat::ALPHA_MIN as f32),
    ShaderConst::f32("PLANE_DEPTH_EPS", splat::plane_depth::EPS as f32),
];

/// The planes of a render's images and of the backward's upstream gradients
/// ([`crate::composite`]), in units of the pixel count.
pub static IMAGE_PLANES: [ShaderConst; 5] = {
    use crate::composite::{ALPHA_PLANE, DEPTH_PLANE, DISTANCE_PLANE, NORMAL_PLANE, T_FINAL_PLANE};
    [
        ShaderConst::count("ALPHA_PLANE", ALPHA_PLANE),
        ShaderConst::count("NORMAL_PLANE", NORMAL_PLANE),
        ShaderConst::count("DISTANCE_PLANE", DISTANCE_PLANE),
        ShaderConst::count("DEPTH_PLANE", DEPTH_PLANE),
        ShaderConst::count("T_FINAL_PLANE", T_FINAL_PLANE),
    ]
};

/// The packed per-surfel gradient record of [`crate::GpuSurfelGrads::grads`]
/// ([`crate::backward::GRAD_STRIDE`] f32, groups at [`crate::backward::GRAD_OFFSETS`]), for every
/// shader that writes or reads it.
pub static GRAD_LAYOUT: [ShaderConst; 8] = {
    use crate::backward::{GRAD_OFFSETS, GRAD_STRIDE, MEAN2D_ABS_AT, MEAN2D_AT};
    [
        ShaderConst::count("GRAD_STRIDE", GRAD_STRIDE),
        ShaderConst::count("MEANS_AT", GRAD_OFFSETS[0]),
        ShaderConst::count("ROTATIONS_AT", GRAD_OFFSETS[1]),
        ShaderConst::count("LOG_SCALES_AT", GRAD_OFFSETS[2]),
        ShaderConst::count("OPACITY_AT", GRAD_OFFSETS[3]),
        ShaderConst::count("SH_AT", GRAD_OFFSETS[4]),
        ShaderConst::count("MEAN2D_AT", MEAN2D_AT),
        ShaderConst::count("MEAN2D_ABS_AT", MEAN2D_ABS_AT),
    ]
};

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::pipeline::KernelSpec;
    use std::collections::BTreeSet;
    use std::path::Path;
    use wgpu::naga;

    /// Every kernel of the crate (checked against the sources by
    /// `every_kernel_spec_of_the_crate_is_listed`).
    pub(crate) fn kernels() -> Vec<&'static KernelSpec> {
        vec![
            &crate::adam::ADAM,
            &crate::backward::COMPOSITE_BACKWARD,
            &crate::backward::SURFEL_REDUCE,
            &crate::backward::PROJECT_BACKWARD,
            &crate::bins::BINS,
            &crate::composite::COMPOSITE,
            &crate::depth_normal::DEPTH_NORMAL,
            &crate::dpsr::SCATTER,
            &crate::dpsr::SPECTRAL,
            &crate::dpsr::NORMALISE,
            &crate::dpsr::backward::GRID,
            &crate::dpsr::backward::POINTS,
            &crate::dpsr::fft::FFT,
            &crate::isosurface::COUNT,
            &crate::isosurface::VERTICES,
            &crate::isosurface::TRIANGLES,
            &crate::isosurface_backward::WORLD,
            &crate::isosurface_backward::FIELD,
            &crate::losses::SSIM_LOSS,
            &crate::mask_loss::MASK_LOSS,
            &crate::mesh_loss::MESH_LOSS,
            &crate::multiview::GEOMETRIC,
            &crate::multiview::NCC,
            &crate::multiview::ADD,
            &crate::orientation::ACCUMULATE,
            &crate::points::CLASSIFY,
            &crate::points::EMIT,
            &crate::points::BACKWARD,
            &crate::project::PROJECT,
            &crate::raster::COVER,
            &crate::raster::SHADE,
            &crate::raster::FACE_GRADS,
            &crate::raster::VERTEX_GRADS,
            &crate::scan::SCAN,
            &crate::sh::SH,
            &crate::sort::RADIX,
            &crate::stage2_terms::STAGE2_TERMS,
            &crate::surfel_terms::DENSITY_STATS,
            &crate::surfel_terms::SCALE_LOSS,
            &crate::surfel_terms::IMAGE_ERROR,
            &crate::tsdf::INTEGRATE,
        ]
    }

    fn constants(spec: &KernelSpec) -> impl Iterator<Item = &ShaderConst> {
        spec.constants.iter().flat_map(|g| g.iter())
    }

    pub(crate) fn parse(what: &str, source: &str) -> naga::Module {
        naga::front::wgsl::parse_str(source)
            .unwrap_or_else(|e| panic!("{what}: {}", e.emit_to_string(source)))
    }

    /// The value naga gives the module constant `name`.
    fn value_of(module: &naga::Module, name: &str) -> Option<ConstValue> {
        let (_, c) = module
            .constants
            .iter()
            .find(|(_, c)| c.name.as_deref() == Some(name))?;
        match module.global_expressions[c.init] {
            naga::Expression::Literal(naga::Literal::U32(v)) => Some(ConstValue::U32(v)),
            naga::Expression::Literal(naga::Literal::I32(v)) => Some(ConstValue::I32(v)),
            naga::Expression::Literal(naga::Literal::F32(v)) => Some(ConstValue::F32(v)),
            _ => None,
        }
    }

    /// Equal as bits, so -0.0 and 0.0 differ.
    fn same_bits(a: ConstValue, b: ConstValue) -> bool {
        match (a, b) {
            (ConstValue::F32(x), ConstValue::F32(y)) => x.to_bits() == y.to_bits(),
            _ => a == b,
        }
    }

    /// The `.rs` files under `dir`, recursively.
    fn rust_sources(dir: &Path, out: &mut Vec<String>) {
        for entry in std::fs::read_dir(dir).expect("read src") {
            let path = entry.expect("dir entry").path();
            if path.is_dir() {
                rust_sources(&path, out);
            } else if path.extension().is_some_and(|e| e == "rs") {
                out.push(std::fs::read_to_string(&path).expect("read source"));
            }
        }
    }

    #[test]
    fn every_kernel_spec_of_the_crate_is_listed() {
        let mut sources = Vec::new();
        rust_sources(
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("src"),
            &mut sources,
        );
        // Split so that this file does not declare a kernel itself.
        let declaration = concat!(": KernelSpec", " = KernelSpec {");
        let declared: BTreeSet<String> = sources
            .iter()
            .flat_map(|s| s.split(declaration).skip(1))
            .map(|rest| {
                let label = rest.split("label: \"").nth(1).expect("a label");
                label[..label.find('"').expect("label end")].to_string()
            })
            .collect();
        let listed: BTreeSet<String> = kernels().iter().map(|k| k.label.to_string()).collect();
        assert_eq!(declared, listed);
        assert_eq!(listed.len(), kernels().len(), "labels must be unique");
    }

    #[test]
    fn every_kernel_compiles_with_its_header_and_reads_the_rust_values() {
        let mut failures = Vec::new();
        for spec in kernels() {
            let source = spec.wgsl();
            let module = match naga::front::wgsl::parse_str(&source) {
                Ok(m) => m,
                Err(e) => {
                    failures.push(format!("{}: {}", spec.label, e.emit_to_string(&source)));
                    continue;
                }
            };
            if let Err(e) = naga::valid::Validator::new(
                naga::valid::ValidationFlags::all(),
                naga::valid::Capabilities::default(),
            )
            .validate(&module)
            {
                failures.push(format!("{}: {}", spec.label, e.emit_to_string(&source)));
            }
            for c in constants(spec) {
                let got = value_of(&module, c.name);
                if !got.is_some_and(|v| same_bits(v, c.value)) {
                    failures.push(format!(
                        "{} {}: WGSL reads {got:?}, Rust has {:?}",
                        spec.label, c.name, c.value
                    ));
                }
            }
        }
        assert!(failures.is_empty(), "{}", failures.join("\n"));
    }

    /// Whether `name` occurs in `source` as a whole identifier.
    fn mentions(source: &str, name: &str) -> bool {
        let is_ident = |b: u8| b.is_ascii_alphanumeric() || b == b'_';
        let bytes = source.as_bytes();
        source.match_indices(name).any(|(at, _)| {
            let end = at + name.len();
            (at == 0 || !is_ident(bytes[at - 1])) && (end == bytes.len() || !is_ident(bytes[end]))
        })
    }

    /// A group is stated together (a record layout, a basis), so a kernel may use part of one;
    /// but a group none of whose names the kernel uses should not be in its header.
    #[test]
    fn every_header_group_is_used_by_its_kernel() {
        let mut unused = Vec::new();
        for spec in kernels() {
            for group in spec.constants {
                if !group.iter().any(|c| mentions(spec.source, c.name)) {
                    let names: Vec<&str> = group.iter().map(|c| c.name).collect();
                    unused.push(format!("{}: {names:?}", spec.label));
                }
            }
        }
        assert!(unused.is_empty(), "unused header groups: {unused:?}");
    }

    #[test]
    fn header_values_survive_wgsl_bit_for_bit() {
        let values = [
            ShaderConst::f32("A", 0.1),
            ShaderConst::f32("B", 1e-12),
            ShaderConst::f32("C", f32::MAX),
            ShaderConst::f32("D", f32::MIN_POSITIVE),
            ShaderConst::f32("E", f32::from_bits(1)),
            ShaderConst::f32("F", -0.0),
            ShaderConst::f32("G", 1.0 / 3.0),
            ShaderConst::f32("H", -1.092_548_5),
            ShaderConst::u32("I", u32::MAX),
            ShaderConst::i32("J", i32::MIN),
            ShaderConst::i32("K", i32::MAX),
            ShaderConst::i32("L", -3),
        ];
        let source = header(&[&values]);
        let module = parse("header", &source);
        for c in &values {
            let got = value_of(&module, c.name);
            assert!(
                got.is_some_and(|v| same_bits(v, c.value)),
                "{}: {got:?} from {source}",
                c.name
            );
        }
    }
}
