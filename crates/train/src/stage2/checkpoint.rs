//! `checkpoint_stage2.bin`: the state of a run inside stage 2, so that `train --resume` of a
//! run stopped there continues from the last stage-2 checkpoint instead of redoing the stage:
//! the stage trainer (as `checkpoint.bin` encodes it, with the stage's configuration), the
//! initial mesh (vertices and faces: the DPSR surface prior and the orientation reference), the
//! DPSR unit cube, the mesh-guided evolution's random generator, the orientation cache and the
//! summary so far. `checkpoint.bin` keeps the end of the warm-up beside it. Same seed and thread
//! count: the resumed run's surfels and meshes are the uninterrupted run's, byte for byte (the
//! log gets the lines between that checkpoint and the stop twice, and the timings differ).
//! Layout: magic `TSCKS2\0\0`, version u32, then length-prefixed sections.

use super::orientation::Orientation;
use super::Stage2Summary;
use crate::checkpoint::{decode, encode, Reader, Writer};
use crate::config::TrainConfig;
use crate::error::TrainError;
use crate::trainer::TrainerState;
use mesh::points::UnitCube;
use mesh::Mesh;
use scene::rng::Xoshiro256PlusPlus;
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"TSCKS2\0\0";
const VERSION: u32 = 1;
/// File name inside the run's output folder.
pub const FILE: &str = "checkpoint_stage2.bin";

/// Everything stage 2 needs to continue.
#[derive(Clone, Debug)]
pub struct Stage2Checkpoint {
    /// The stage trainer's configuration (derived from the run's) and state.
    pub config: TrainConfig,
    pub state: TrainerState,
    /// The initial mesh (positions and faces only), `None` with `--no-warmup`.
    pub initial: Option<Mesh>,
    pub cube: UnitCube,
    pub rng: Xoshiro256PlusPlus,
    pub orientation: Orientation,
    pub summary: Stage2Summary,
}

/// Path of the stage-2 checkpoint of the run in `out`.
pub fn path(out: &Path) -> PathBuf {
    out.join(FILE)
}

/// Serialises `c`.
pub fn encode_stage2(c: &Stage2Checkpoint) -> Vec<u8> {
    let mut w = Writer(Vec::new());
    w.0.extend_from_slice(MAGIC);
    w.0.extend_from_slice(&VERSION.to_le_bytes());
    w.bytes(&encode(&c.config, &c.state));
    match &c.initial {
        Some(m) => {
            w.u64(1);
            w.f32s(m.positions.as_flattened());
            w.u32s(m.triangles.as_flattened());
        }
        None => w.u64(0),
    }
    for x in c.cube.centre {
        w.u64(x.to_bits());
    }
    w.u64(c.cube.half.to_bits());
    for s in c.rng.state {
        w.u64(s);
    }
    w.f32s(&c.orientation.signs);
    w.f32s(c.orientation.view_acc.as_flattened());
    w.bytes(
        serde_json::to_string(&c.summary)
            .unwrap_or_default()
            .as_bytes(),
    );
    w.0
}

/// Parses a stage-2 checkpoint; every inconsistency is an error naming `path`.
pub fn decode_stage2(data: &[u8], path: &Path) -> Result<Stage2Checkpoint, TrainError> {
    let mut r = Reader { data, at: 0, path };
    if r.take(8, "magic")? != MAGIC {
        return Err(r.fail("wrong magic: not a toposurfel stage-2 checkpoint"));
    }
    let version = u32::from_le_bytes(r.take(4, "version")?.try_into().unwrap_or([0; 4]));
    if version != VERSION {
        return Err(r.fail(&format!("version {version}, this program reads {VERSION}")));
    }
    let inner = r.bytes("stage trainer")?;
    let (config, state) = decode(&inner, path)?;
    let initial = match r.u64("initial mesh flag")? {
        0 => None,
        1 => {
            let positions = r.f32s("initial mesh vertices")?;
            let faces = r.u32s("initial mesh faces")?;
            if positions.len() % 3 != 0
                || faces.len() % 3 != 0
                || faces.iter().any(|&i| i as usize >= positions.len() / 3)
            {
                return Err(r.fail("initial mesh: bad vertex or face buffer"));
            }
            Some(Mesh {
                positions: positions
                    .chunks_exact(3)
                    .map(|c| [c[0], c[1], c[2]])
                    .collect(),
                triangles: faces.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
                ..Mesh::default()
            })
        }
        f => return Err(r.fail(&format!("initial mesh flag {f}"))),
    };
    let mut centre = [0.0; 3];
    for c in &mut centre {
        *c = f64::from_bits(r.u64("unit cube")?);
    }
    let half = f64::from_bits(r.u64("unit cube")?);
    if !(half.is_finite() && half > 0.0) || centre.iter().any(|c| !c.is_finite()) {
        return Err(r.fail("unit cube is not finite"));
    }
    let mut rng = Xoshiro256PlusPlus::new(0);
    for s in &mut rng.state {
        *s = r.u64("random state")?;
    }
    let signs = r.f32s("orientation signs")?;
    let acc = r.f32s("orientation view statistics")?;
    let n = state.model.count();
    if signs.len() != n || acc.len() != 3 * n {
        return Err(r.fail(&format!(
            "orientation has {} rows for {n} surfels",
            signs.len()
        )));
    }
    let orientation = Orientation {
        signs,
        view_acc: acc.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
    };
    let json = r.bytes("summary")?;
    let summary: Stage2Summary =
        serde_json::from_slice(&json).map_err(|e| r.fail(&format!("summary: {e}")))?;
    if r.at != data.len() {
        return Err(r.fail("trailing bytes"));
    }
    Ok(Stage2Checkpoint {
        config,
        state,
        initial,
        cube: UnitCube { centre, half },
        rng,
        orientation,
        summary,
    })
}

/// Writes `c` to `out/checkpoint_stage2.bin` (temporary file, then rename).
pub fn save(out: &Path, c: &Stage2Checkpoint) -> Result<(), TrainError> {
    let p = path(out);
    let tmp = p.with_extension("bin.tmp");
    std::fs::write(&tmp, encode_stage2(c)).map_err(|e| TrainError::io(&tmp, e))?;
    std::fs::rename(&tmp, &p).map_err(|e| TrainError::io(&p, e))
}

/// Reads `out/checkpoint_stage2.bin`; `Ok(None)` when there is none.
pub fn load(out: &Path) -> Result<Option<Stage2Checkpoint>, TrainError> {
    let p = path(out);
    match std::fs::read(&p) {
        Ok(data) => decode_stage2(&data, &p).map(Some),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(TrainError::io(&p, e)),
    }
}

/// Removes a stale stage-2 checkpoint (a new run in an old folder).
pub fn remove(out: &Path) -> Result<(), TrainError> {
    let p = path(out);
    match std::fs::remove_file(&p) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(TrainError::io(&p, e)),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Model;

    fn sample() -> Stage2Checkpoint {
        let mut surfels = splat::Surfels::default();
        for i in 0..3 {
            surfels.means.push([i as f32, 0.5, -1.0]);
            surfels.rotations.push([1.0, 0.0, 0.0, 0.0]);
            surfels.log_scales.push([-2.0, -2.5, -6.0]);
            surfels.opacity_logits.push(0.3 * i as f32);
            surfels
                .sh
                .extend(std::iter::repeat_n([0.1, 0.2, 0.3], splat::SH_COEFFS));
        }
        Stage2Checkpoint {
            config: TrainConfig::default(),
            state: TrainerState {
                model: Model::new(surfels),
                rng: Xoshiro256PlusPlus::new(3),
                iteration: 42,
                order: vec![2, 0],
                exposure: Default::default(),
            },
            initial: Some(Mesh {
                positions: vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
                triangles: vec![[0, 1, 2]],
                ..Mesh::default()
            }),
            cube: UnitCube {
                centre: [0.1, 0.2, 0.3],
                half: 1.5,
            },
            rng: Xoshiro256PlusPlus::new(9),
            orientation: Orientation {
                signs: vec![1.0, -1.0, 1.0],
                view_acc: vec![[0.5, 0.0, 0.0]; 3],
            },
            summary: Stage2Summary {
                geo_pruned: 4,
                reinit_surfels: 3,
                ..Stage2Summary::default()
            },
        }
    }

    #[test]
    fn round_trip_is_exact_and_corruption_names_the_file() {
        let c = sample();
        let bytes = encode_stage2(&c);
        let p = Path::new("run/checkpoint_stage2.bin");
        let d = decode_stage2(&bytes, p).expect("decodes");
        assert_eq!(encode_stage2(&d), bytes);
        assert_eq!(d.state, c.state);
        assert_eq!(d.orientation, c.orientation);
        assert_eq!(d.summary.geo_pruned, 4);
        for cut in [0, 9, bytes.len() / 2, bytes.len() - 1] {
            let e = decode_stage2(&bytes[..cut], p).expect_err("truncated");
            assert!(e.to_string().contains("checkpoint_stage2.bin"), "{e}");
        }
        let mut bad = bytes.clone();
        bad[0] ^= 1;
        assert!(decode_stage2(&bad, p).is_err());
    }
}
