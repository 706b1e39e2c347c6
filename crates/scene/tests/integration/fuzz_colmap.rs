//! Bounded random-mutation fuzzing of the COLMAP binary readers: thousands of mutated copies of a
//! small valid model (bit flips, overwritten words, cuts, insertions, huge counts) must each give
//! a value or an error, never a panic. A smaller share goes through the whole loader.

use crate::common;

use scene::colmap::binary::{
    encode_cameras, encode_images, encode_points3d, parse_cameras, parse_images, parse_points3d,
};
use scene::rng::SplitMix64;
use scene::{load_cameras, LoadOptions};
use std::path::Path;

fn mutate(rng: &mut SplitMix64, src: &[u8]) -> Vec<u8> {
    let mut b = src.to_vec();
    for _ in 0..1 + rng.below(4) {
        match rng.below(6) {
            0 if !b.is_empty() => {
                let i = rng.below(b.len());
                b[i] ^= 1 << rng.below(8);
            }
            1 if !b.is_empty() => {
                let i = rng.below(b.len());
                b[i] = rng.next_u64() as u8;
            }
            2 => b.truncate(rng.below(b.len() + 1)),
            3 => {
                let i = rng.below(b.len() + 1);
                b.insert(i, rng.next_u64() as u8);
            }
            4 if b.len() >= 8 => {
                // A 64-bit word (often a count or a size) set to an extreme value.
                let i = rng.below(b.len() - 7);
                let v = [u64::MAX, 1 << 40, 0, rng.next_u64()][rng.below(4)];
                b[i..i + 8].copy_from_slice(&v.to_le_bytes());
            }
            _ if b.len() >= 8 => {
                // A NaN or infinity in place of a double.
                let i = rng.below(b.len() - 7);
                let v = [f64::NAN, f64::INFINITY, -0.0, 1e308][rng.below(4)];
                b[i..i + 8].copy_from_slice(&v.to_le_bytes());
            }
            _ => {}
        }
    }
    b
}

#[test]
fn mutated_binaries_never_panic() {
    let m = common::model();
    let p = Path::new("fuzz");
    let files = [
        encode_cameras(p, &m.cameras).expect("valid"),
        encode_images(&m.images),
        encode_points3d(&m.points),
    ];
    let mut rng = SplitMix64::new(1);
    let mut errors = 0;
    for round in 0..3000 {
        let which = round % 3;
        let bytes = mutate(&mut rng, &files[which]);
        let ok = match which {
            0 => parse_cameras(p, &bytes).is_ok(),
            1 => parse_images(p, &bytes).is_ok(),
            _ => parse_points3d(p, &bytes).is_ok(),
        };
        errors += usize::from(!ok);
    }
    // Most mutations must be caught (a few, e.g. a flipped colour bit, are still valid files).
    assert!(errors > 1500, "{errors}");
}

#[test]
fn mutated_scenes_never_panic_in_the_loader() {
    let dir = tempfile::tempdir().expect("tempdir");
    let m = common::model();
    common::write_colmap_scene(dir.path(), &m);
    let sparse = dir.path().join("sparse").join("0");
    let originals: Vec<(std::path::PathBuf, Vec<u8>)> =
        ["cameras.bin", "images.bin", "points3D.bin"]
            .iter()
            .map(|n| {
                let path = sparse.join(n);
                let bytes = std::fs::read(&path).expect("read");
                (path, bytes)
            })
            .collect();
    let mut rng = SplitMix64::new(42);
    for round in 0..300 {
        let (path, bytes) = &originals[round % 3];
        std::fs::write(path, mutate(&mut rng, bytes)).expect("write");
        if let Ok(cams) = load_cameras(dir.path(), &LoadOptions::default()) {
            assert!(cams.extent.is_finite());
            assert!(cams
                .points
                .positions
                .iter()
                .flatten()
                .all(|v| v.is_finite()));
        }
        std::fs::write(path, bytes).expect("restore");
    }
}
