//! The xatlas unwrap: corners keep their vertices, UVs fill the square, charts do not overlap and
//! keep a gutter wide enough for bilinear taps, the result is deterministic, and bad meshes are
//! refused.

use texture::{unwrap, Atlas, AtlasOptions, TextureError};

fn icosphere(level: u32) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let m = eval::synth::shapes::icosphere(level);
    (m.positions, m.triangles)
}

/// Chart of each face: faces sharing a UV vertex are in one chart.
fn charts_of(atlas: &Atlas) -> Vec<usize> {
    let mut parent: Vec<usize> = (0..atlas.uv.len()).collect();
    fn find(p: &mut [usize], mut x: usize) -> usize {
        while p[x] != x {
            p[x] = p[p[x]];
            x = p[x];
        }
        x
    }
    for f in &atlas.face_uv {
        let a = find(&mut parent, f[0] as usize);
        for &k in &f[1..] {
            let b = find(&mut parent, k as usize);
            parent[b] = a;
        }
    }
    atlas
        .face_uv
        .iter()
        .map(|f| find(&mut parent, f[0] as usize))
        .collect()
}

/// Per texel: the face whose UV triangle contains the texel centre (strictly), `usize::MAX` for
/// none; also the number of texels claimed by two faces.
fn coverage(atlas: &Atlas) -> (Vec<usize>, usize) {
    let s = atlas.size as usize;
    let mut owner = vec![usize::MAX; s * s];
    let mut overlaps = 0;
    for f in 0..atlas.face_uv.len() {
        let t = atlas.face_uvs(f).map(|p| p.map(f64::from));
        let area =
            (t[1][0] - t[0][0]) * (t[2][1] - t[0][1]) - (t[1][1] - t[0][1]) * (t[2][0] - t[0][0]);
        if area.abs() < 1e-12 {
            continue;
        }
        let lo = [0, 1].map(|a| t.iter().map(|p| p[a]).fold(f64::INFINITY, f64::min));
        let hi = [0, 1].map(|a| t.iter().map(|p| p[a]).fold(f64::NEG_INFINITY, f64::max));
        for j in (lo[1].floor().max(0.0) as usize)..(hi[1].ceil() as usize).min(s) {
            for i in (lo[0].floor().max(0.0) as usize)..(hi[0].ceil() as usize).min(s) {
                let (x, y) = (i as f64 + 0.5, j as f64 + 0.5);
                let e = |a: [f64; 2], b: [f64; 2]| {
                    ((b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0])) * area.signum()
                };
                let tol = 1e-9 * area.abs();
                if e(t[0], t[1]) > tol && e(t[1], t[2]) > tol && e(t[2], t[0]) > tol {
                    if owner[j * s + i] != usize::MAX {
                        overlaps += 1;
                    }
                    owner[j * s + i] = f;
                }
            }
        }
    }
    (owner, overlaps)
}

#[test]
fn icosphere_atlas_is_valid_and_padded() {
    let (positions, triangles) = icosphere(3);
    let options = AtlasOptions {
        size: 256,
        padding: 4,
    };
    let atlas = unwrap(&positions, &triangles, &options).expect("unwrap");
    assert_eq!(atlas.face_uv.len(), triangles.len());
    for (f, tri) in triangles.iter().enumerate() {
        for c in 0..3 {
            assert_eq!(
                atlas.position_from_uv[atlas.face_uv[f][c] as usize], tri[c],
                "face {f}"
            );
        }
    }
    assert!(atlas
        .uv
        .iter()
        .flatten()
        .all(|&c| (0.0..=256.0).contains(&c)));
    let max = atlas.uv.iter().flatten().fold(0.0f32, |m, &c| m.max(c));
    assert!(max > 200.0, "the atlas uses only {max} of 256 texels");
    // Real charts, not one per face and not one for the whole sphere.
    let chart = charts_of(&atlas);
    let mut ids = chart.clone();
    ids.sort_unstable();
    ids.dedup();
    assert!(
        ids.len() > 1 && ids.len() < triangles.len() / 8,
        "{} charts",
        ids.len()
    );
    let (owner, overlaps) = coverage(&atlas);
    let used = owner.iter().filter(|&&o| o != usize::MAX).count();
    assert!(used > 256 * 256 / 5, "only {used} texels used");
    assert_eq!(overlaps, 0);
    // Gutter: no texel of one chart has a texel of another among its 8 neighbours, so a bilinear
    // tap from inside a chart never reads another chart's texel.
    let s = 256usize;
    for j in 0..s {
        for i in 0..s {
            let o = owner[j * s + i];
            if o == usize::MAX {
                continue;
            }
            for (di, dj) in [(1, 0), (0, 1), (1, 1), (-1, 1)] {
                let (x, y) = (i as i64 + di, j as i64 + dj);
                if x < 0 || y < 0 || x >= s as i64 || y >= s as i64 {
                    continue;
                }
                let p = owner[y as usize * s + x as usize];
                assert!(
                    p == usize::MAX || chart[p] == chart[o],
                    "charts touch at texel ({i}, {j})"
                );
            }
        }
    }
    // Deterministic.
    assert_eq!(
        unwrap(&positions, &triangles, &options).expect("unwrap"),
        atlas
    );
}

#[test]
fn bad_meshes_and_sizes_are_refused() {
    let (positions, triangles) = icosphere(1);
    let opts = |size| AtlasOptions { size, padding: 4 };
    assert!(matches!(
        unwrap(&positions, &[], &opts(256)),
        Err(TextureError::NoFaces)
    ));
    assert!(matches!(
        unwrap(&positions, &[[0, 1, 999]], &opts(256)),
        Err(TextureError::BadIndex { vertex: 999, .. })
    ));
    for size in [0, 8, 1000, 32768] {
        assert!(
            matches!(
                unwrap(&positions, &triangles, &opts(size)),
                Err(TextureError::BadSize(s)) if s == size
            ),
            "{size}"
        );
    }
    // Every face degenerate: no chart to pack.
    let flat = vec![[0.0, 0.0, 0.0]; 3];
    assert!(matches!(
        unwrap(&flat, &[[0, 1, 2]], &opts(64)),
        Err(TextureError::EmptyAtlas)
    ));
}
