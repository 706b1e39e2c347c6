//! `checkpoint.bin`: everything needed to continue a run bit for bit (`train --resume OUT`):
//! the resolved configuration, the iteration, the random generator, the remaining view order and
//! the whole model (parameters, Adam moments, step counter, SH degree, densification
//! accumulators) and the per-image exposure with its Adam state. Little-endian; layout: magic
//! `TSCKPT\0\0`, version u32, then length-prefixed sections (u64 count + values). Written to a
//! temporary file and renamed, so a run killed while saving keeps the previous checkpoint.
//!
//! Versions: 2 appends the exposure (Adam step u64, then `[a, b]` per image, first and second
//! moments, each length-prefixed; empty with `--exposure` off). Version 1 files (no exposure)
//! are still read, with an empty exposure.

use crate::config::TrainConfig;
use crate::error::TrainError;
use crate::exposure::Exposure;
use crate::model::Model;
use crate::trainer::TrainerState;
use scene::rng::Xoshiro256PlusPlus;
use splat::adam::Moments;
use splat::{Surfels, SH_COEFFS};
use std::path::Path;

const MAGIC: &[u8; 8] = b"TSCKPT\0\0";
const VERSION: u32 = 2;
/// The oldest version this program reads.
const OLDEST_VERSION: u32 = 1;

/// Little-endian writer of length-prefixed sections (shared with the stage-2 checkpoint).
pub(crate) struct Writer(pub(crate) Vec<u8>);

impl Writer {
    pub(crate) fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    pub(crate) fn f32s(&mut self, v: &[f32]) {
        self.u64(v.len() as u64);
        for x in v {
            self.0.extend_from_slice(&x.to_le_bytes());
        }
    }
    pub(crate) fn u32s(&mut self, v: &[u32]) {
        self.u64(v.len() as u64);
        for x in v {
            self.0.extend_from_slice(&x.to_le_bytes());
        }
    }
    pub(crate) fn bytes(&mut self, v: &[u8]) {
        self.u64(v.len() as u64);
        self.0.extend_from_slice(v);
    }
}

/// Reader of what [`Writer`] writes; every failure names the file and the byte offset.
pub(crate) struct Reader<'a> {
    pub(crate) data: &'a [u8],
    pub(crate) at: usize,
    pub(crate) path: &'a Path,
}

impl Reader<'_> {
    pub(crate) fn fail(&self, what: &str) -> TrainError {
        TrainError::Checkpoint {
            path: self.path.to_path_buf(),
            what: format!("{what} (at byte {} of {})", self.at, self.data.len()),
        }
    }
    pub(crate) fn take(&mut self, n: usize, what: &str) -> Result<&[u8], TrainError> {
        if self.data.len() - self.at < n {
            return Err(self.fail(&format!("truncated while reading {what}")));
        }
        let s = &self.data[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }
    pub(crate) fn u64(&mut self, what: &str) -> Result<u64, TrainError> {
        let b = self.take(8, what)?;
        Ok(u64::from_le_bytes(b.try_into().unwrap_or([0; 8])))
    }
    pub(crate) fn len(&mut self, elem: usize, what: &str) -> Result<usize, TrainError> {
        let n = self.u64(what)? as usize;
        if n.checked_mul(elem)
            .is_none_or(|b| b > self.data.len() - self.at)
        {
            return Err(self.fail(&format!(
                "truncated: {what} has length {n}, past the end of the file"
            )));
        }
        Ok(n)
    }
    pub(crate) fn f32s(&mut self, what: &str) -> Result<Vec<f32>, TrainError> {
        let n = self.len(4, what)?;
        let b = self.take(4 * n, what)?;
        Ok(b.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    }
    pub(crate) fn u32s(&mut self, what: &str) -> Result<Vec<u32>, TrainError> {
        let n = self.len(4, what)?;
        let b = self.take(4 * n, what)?;
        Ok(b.chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    }
    pub(crate) fn bytes(&mut self, what: &str) -> Result<Vec<u8>, TrainError> {
        let n = self.len(1, what)?;
        Ok(self.take(n, what)?.to_vec())
    }
}

fn rows<const K: usize>(flat: Vec<f32>) -> Vec<[f32; K]> {
    flat.chunks_exact(K)
        .map(|c| std::array::from_fn(|i| c[i]))
        .collect()
}

/// Serialises a trainer state and its configuration.
pub fn encode(config: &TrainConfig, state: &TrainerState) -> Vec<u8> {
    let mut w = Writer(Vec::new());
    w.0.extend_from_slice(MAGIC);
    w.0.extend_from_slice(&VERSION.to_le_bytes());
    w.bytes(serde_json::to_string(config).unwrap_or_default().as_bytes());
    w.u64(state.iteration as u64);
    for s in state.rng.state {
        w.u64(s);
    }
    w.u64(state.order.len() as u64);
    for &o in &state.order {
        w.u64(o as u64);
    }
    let m = &state.model;
    w.u64(m.step);
    w.u64(m.sh_degree as u64);
    let s = &m.surfels;
    w.f32s(s.means.as_flattened());
    w.f32s(s.rotations.as_flattened());
    w.f32s(s.log_scales.as_flattened());
    w.f32s(&s.opacity_logits);
    w.f32s(s.sh.as_flattened());
    for mo in [
        &m.means_moments,
        &m.rotations_moments,
        &m.log_scales_moments,
        &m.opacity_moments,
        &m.sh_moments,
    ] {
        w.f32s(&mo.m);
        w.f32s(&mo.v);
    }
    w.f32s(&m.grad_accum);
    w.f32s(&m.abs_grad_accum);
    w.u32s(&m.denom);
    w.f32s(&m.max_radii);
    let e = &state.exposure;
    w.u64(e.step);
    w.f32s(&e.ab);
    w.f32s(&e.moments.m);
    w.f32s(&e.moments.v);
    w.0
}

/// Parses a checkpoint; every inconsistency is an error naming the file.
pub fn decode(data: &[u8], path: &Path) -> Result<(TrainConfig, TrainerState), TrainError> {
    let mut r = Reader { data, at: 0, path };
    if r.take(8, "magic")? != MAGIC {
        return Err(r.fail("wrong magic: not a toposurfel checkpoint"));
    }
    let version = u32::from_le_bytes(r.take(4, "version")?.try_into().unwrap_or([0; 4]));
    if !(OLDEST_VERSION..=VERSION).contains(&version) {
        return Err(r.fail(&format!(
            "version {version}, this program reads versions {OLDEST_VERSION} to {VERSION}"
        )));
    }
    let json = r.bytes("configuration")?;
    let config: TrainConfig =
        serde_json::from_slice(&json).map_err(|e| r.fail(&format!("configuration: {e}")))?;
    let iteration = r.u64("iteration")? as usize;
    let mut rng = Xoshiro256PlusPlus::new(0);
    for s in &mut rng.state {
        *s = r.u64("random state")?;
    }
    let n_order = r.len(8, "view order")?;
    let mut order = Vec::with_capacity(n_order);
    for _ in 0..n_order {
        order.push(r.u64("view order")? as usize);
    }
    let step = r.u64("Adam step")?;
    let sh_degree = r.u64("SH degree")? as usize;
    let surfels = Surfels {
        means: rows::<3>(r.f32s("means")?),
        rotations: rows::<4>(r.f32s("rotations")?),
        log_scales: rows::<3>(r.f32s("log_scales")?),
        opacity_logits: r.f32s("opacity_logits")?,
        sh: rows::<3>(r.f32s("sh")?),
    };
    let mut moments = Vec::with_capacity(5);
    for name in ["means", "rotations", "log_scales", "opacity", "sh"] {
        let m = r.f32s(name)?;
        let v = r.f32s(name)?;
        moments.push(Moments { m, v });
    }
    let mut it = moments.into_iter();
    let mut next = || it.next().unwrap_or_default();
    let model = Model {
        surfels,
        means_moments: next(),
        rotations_moments: next(),
        log_scales_moments: next(),
        opacity_moments: next(),
        sh_moments: next(),
        step,
        sh_degree,
        grad_accum: r.f32s("grad_accum")?,
        abs_grad_accum: r.f32s("abs_grad_accum")?,
        denom: r.u32s("denom")?,
        max_radii: r.f32s("max_radii")?,
    };
    if !model.is_consistent() || model.surfels.sh.len() != SH_COEFFS * model.count() {
        return Err(r.fail("buffers disagree on the surfel count"));
    }
    let mut exposure = Exposure::default();
    if version >= 2 {
        exposure.step = r.u64("exposure Adam step")?;
        exposure.ab = r.f32s("exposure")?;
        exposure.moments = Moments {
            m: r.f32s("exposure moments")?,
            v: r.f32s("exposure moments")?,
        };
        if !exposure.is_consistent() {
            return Err(r.fail("exposure buffers disagree on the image count"));
        }
    }
    if r.at != data.len() {
        return Err(r.fail("trailing bytes"));
    }
    Ok((
        config,
        TrainerState {
            model,
            rng,
            iteration,
            order,
            exposure,
        },
    ))
}

/// Writes `checkpoint.bin` atomically (temporary file + rename).
pub fn save(path: &Path, config: &TrainConfig, state: &TrainerState) -> Result<(), TrainError> {
    let tmp = path.with_extension("bin.tmp");
    std::fs::write(&tmp, encode(config, state)).map_err(|e| TrainError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| TrainError::io(path, e))
}

/// Reads `checkpoint.bin`.
pub fn load(path: &Path) -> Result<(TrainConfig, TrainerState), TrainError> {
    let data = std::fs::read(path).map_err(|e| TrainError::io(path, e))?;
    decode(&data, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_corruption() {
        let surfels = crate::synthetic::sphere_surfels(10);
        let mut model = Model::new(surfels);
        model.step = 17;
        model.sh_degree = 2;
        model.sh_moments.v[5] = 0.25;
        model.denom[3] = 4;
        let mut exposure = Exposure::zeros(3);
        exposure.optimiser_step(1, [0.5, -0.25], 1e-3);
        let state = TrainerState {
            model,
            rng: Xoshiro256PlusPlus::new(9),
            iteration: 17,
            order: vec![3, 1, 2],
            exposure,
        };
        let config = TrainConfig {
            iterations: 99,
            ..TrainConfig::default()
        };
        let bytes = encode(&config, &state);
        let p = Path::new("checkpoint.bin");
        let (c, s) = decode(&bytes, p).expect("decode");
        assert_eq!(c, config);
        assert_eq!(s, state);
        let e = decode(&bytes[..bytes.len() - 3], p)
            .expect_err("truncated")
            .to_string();
        assert!(
            e.contains("truncated") && e.contains("checkpoint.bin"),
            "{e}"
        );
        let mut bad = bytes.clone();
        bad[0] = b'X';
        assert!(decode(&bad, p)
            .expect_err("magic")
            .to_string()
            .contains("magic"));
        let mut future = bytes.clone();
        future[8..12].copy_from_slice(&3u32.to_le_bytes());
        let e = decode(&future, p).expect_err("version").to_string();
        assert!(e.contains("version 3") && e.contains("1 to 2"), "{e}");
    }

    #[test]
    fn version_1_checkpoints_load_without_exposure() {
        let state = TrainerState {
            model: Model::new(crate::synthetic::sphere_surfels(4)),
            rng: Xoshiro256PlusPlus::new(3),
            iteration: 5,
            order: vec![0],
            exposure: Exposure::default(),
        };
        let config = TrainConfig::default();
        // A version-1 file is a version-2 file without the exposure section (step + 3 empty
        // length-prefixed buffers = 32 bytes).
        let mut v1 = encode(&config, &state);
        v1.truncate(v1.len() - 32);
        v1[8..12].copy_from_slice(&1u32.to_le_bytes());
        let p = Path::new("checkpoint.bin");
        let (_, s) = decode(&v1, p).expect("version 1");
        assert_eq!(s, state);
        v1[8..12].copy_from_slice(&2u32.to_le_bytes());
        assert!(
            decode(&v1, p).is_err(),
            "version 2 needs the exposure section"
        );
    }
}
