//! Which instruction set the lane kernels run on, chosen once per process at run time.
//!
//! The lane kernels (rows of pixels in `splat`, written with `pulp`'s vector types; block rows
//! of voxels in `mesh::tsdf`, plain Rust loops over fixed-size rows) run inside [`run`], which
//! compiles and calls them inside a function built for the widest instruction set the CPU has
//! (AVX-512 or AVX2+FMA on x86-64, NEON on aarch64, through `pulp`), so one binary uses what
//! every machine offers without a `target-cpu` flag and without `unsafe` here. Rust never fuses
//! a multiply and an add on its own, so a lane kernel gives the same bits on every instruction
//! set; only the order of its sums over pixels differs from the scalar reference loops.
//! Everything a kernel calls must be inlined into it: a closure is a separate function that does
//! not inherit the instruction set, so vector code inside one becomes calls.
//!
//! `TOPOSURFEL_SIMD` (read once) overrides the choice: `reference` runs the scalar reference
//! loops, `baseline` the lane kernels without wide instructions, `avx2` / `avx512` a narrower set
//! than the best (to measure each on one machine), `auto` (or unset) the best available.

use std::sync::OnceLock;

/// The environment variable that overrides the instruction set.
pub const ENV: &str = "TOPOSURFEL_SIMD";

/// An instruction set for the lane kernels (or the scalar reference loops).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    /// The scalar reference loops, not the lane kernels.
    Reference,
    /// The lane kernels compiled for the build's baseline (SSE2 on x86-64).
    Baseline,
    /// x86-64-v3: AVX2 and FMA.
    Avx2,
    /// x86-64-v4: AVX-512 (F, BW, CD, DQ, VL).
    Avx512,
    /// aarch64 with NEON (every aarch64 Linux machine).
    Neon,
}

#[derive(Debug, thiserror::Error)]
pub enum SimdError {
    #[error("{ENV}={0:?} is not one of auto, avx512, avx2, baseline, reference")]
    Unknown(String),
    #[error("{ENV}={0} asks for an instruction set this CPU does not have (best here: {1})")]
    Unsupported(String, &'static str),
}

impl Level {
    /// A short name for logs and benchmark records.
    pub fn name(self) -> &'static str {
        match self {
            Level::Reference => "reference",
            Level::Baseline => "baseline",
            Level::Avx2 => "avx2",
            Level::Avx512 => "avx512",
            Level::Neon => "neon",
        }
    }

    /// Whether the lane kernels run (every level except [`Level::Reference`]).
    pub fn lanes(self) -> bool {
        self != Level::Reference
    }
}

/// The widest instruction set this CPU supports.
pub fn best() -> Level {
    #[cfg(target_arch = "x86_64")]
    {
        use pulp::x86::{V3, V4};
        if V4::try_new().is_some() {
            return Level::Avx512;
        }
        if V3::try_new().is_some() {
            return Level::Avx2;
        }
        Level::Baseline
    }
    #[cfg(target_arch = "aarch64")]
    {
        match pulp::Arch::new() {
            pulp::Arch::Scalar => Level::Baseline,
            _ => Level::Neon,
        }
    }
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    {
        Level::Baseline
    }
}

/// The level an override value asks for (`None` or `auto`: the best).
pub fn parse(value: Option<&str>) -> Result<Level, SimdError> {
    let best = best();
    let wanted = match value.map(str::trim) {
        None | Some("") | Some("auto") => return Ok(best),
        Some("reference") | Some("scalar") => return Ok(Level::Reference),
        Some("baseline") => return Ok(Level::Baseline),
        Some("avx2") => Level::Avx2,
        Some("avx512") => Level::Avx512,
        Some(other) => return Err(SimdError::Unknown(other.to_string())),
    };
    let ok = matches!((wanted, best), (Level::Avx2, Level::Avx2 | Level::Avx512))
        || (wanted, best) == (Level::Avx512, Level::Avx512);
    if ok {
        Ok(wanted)
    } else {
        Err(SimdError::Unsupported(wanted.name().into(), best.name()))
    }
}

/// The level `TOPOSURFEL_SIMD` asks for, checked (the CLI calls this first, so a bad value is a
/// readable error rather than the fallback of [`level`]).
pub fn from_env() -> Result<Level, SimdError> {
    parse(std::env::var(ENV).ok().as_deref())
}

/// The level of this process, fixed at the first call. A bad override logs a warning and
/// uses the best level (the CLI has already refused it).
pub fn level() -> Level {
    static LEVEL: OnceLock<Level> = OnceLock::new();
    *LEVEL.get_or_init(|| {
        from_env().unwrap_or_else(|e| {
            tracing::warn!("{e}; using {}", best().name());
            best()
        })
    })
}

/// Runs `kernel` compiled for `level`. Its `with_simd` and everything it calls must be
/// `#[inline(always)]`, so the body is built inside the dispatched function (a closure would
/// not do: its body stays a separate function built for the baseline). [`Level::Reference`] and
/// [`Level::Baseline`] run it as built.
#[inline(always)]
pub fn run_at<K: pulp::WithSimd>(level: Level, kernel: K) -> K::Output {
    #[cfg(target_arch = "x86_64")]
    {
        use pulp::x86::{V3, V4};
        match level {
            Level::Avx512 => {
                if let Some(s) = V4::try_new() {
                    return pulp::Simd::vectorize(s, kernel);
                }
            }
            Level::Avx2 => {
                if let Some(s) = V3::try_new() {
                    return pulp::Simd::vectorize(s, kernel);
                }
            }
            _ => {}
        }
        kernel.with_simd(pulp::Scalar::new())
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        match level {
            Level::Neon => pulp::Arch::new().dispatch(kernel),
            _ => kernel.with_simd(pulp::Scalar::new()),
        }
    }
}

/// [`run_at`] with the process's [`level`].
#[inline(always)]
pub fn run<K: pulp::WithSimd>(kernel: K) -> K::Output {
    run_at(level(), kernel)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_parse_and_unknown_or_unsupported_ones_are_refused() {
        assert_eq!(parse(None).expect("parses"), best());
        assert_eq!(parse(Some("auto")).expect("parses"), best());
        assert_eq!(parse(Some("reference")).expect("parses"), Level::Reference);
        assert_eq!(parse(Some("baseline")).expect("parses"), Level::Baseline);
        assert!(matches!(parse(Some("sse9")), Err(SimdError::Unknown(_))));
        match best() {
            Level::Avx512 => assert_eq!(parse(Some("avx2")).expect("parses"), Level::Avx2),
            _ => assert!(matches!(
                parse(Some("avx512")),
                Err(SimdError::Unsupported(..))
            )),
        }
    }

    #[test]
    fn every_level_computes_the_same_bits() {
        let xs: Vec<f32> = (0..64).map(|i| i as f32 * 0.37 - 11.0).collect();
        struct Poly<'a>(&'a [f32]);
        impl pulp::WithSimd for Poly<'_> {
            type Output = Vec<f32>;
            #[inline(always)]
            fn with_simd<S: pulp::Simd>(self, _: S) -> Vec<f32> {
                self.0
                    .iter()
                    .map(|&x| x * x * 0.5 + x * 3.0 - 1.0)
                    .collect()
            }
        }
        let reference = run_at(Level::Reference, Poly(&xs));
        for level in [Level::Baseline, best()] {
            assert_eq!(run_at(level, Poly(&xs)), reference, "{}", level.name());
        }
    }
}
