//! Point sets from meshes for the mesh metrics: validation, uniform area-weighted surface samples
//! (Chamfer), the DTU script's per-triangle grid (DTUeval-python `sample_single_tri`), and
//! radius thinning (the script's shuffle + radius-neighbour suppression).
//!
//! Everything works in f64 on `[f64; 3]` buffers: DTU coordinates are millimetres in the hundreds
//! and distances are reported to 1e-5.

use crate::error::EvalError;
use mesh::grid_hash::GridMap;
use mesh::Mesh;
use rayon::prelude::*;
use scene::rng::SplitMix64;

/// Checks that `mesh` (named `what` in errors) has faces, finite vertices and valid indices.
pub fn validate_mesh(mesh: &Mesh, what: &str) -> Result<(), EvalError> {
    if mesh.triangles.is_empty() {
        return Err(EvalError::NoFaces {
            what: what.to_string(),
        });
    }
    validate_positions(&mesh.positions, what)?;
    let count = mesh.positions.len();
    for (face, t) in mesh.triangles.iter().enumerate() {
        if let Some(&index) = t.iter().find(|&&i| i as usize >= count) {
            return Err(EvalError::BadFaceIndex {
                what: what.to_string(),
                face,
                index,
                count,
            });
        }
    }
    Ok(())
}

/// Checks that a point set (named `what` in errors) is non-empty and finite.
pub fn validate_positions<T: Copy + Into<f64>>(
    positions: &[[T; 3]],
    what: &str,
) -> Result<(), EvalError> {
    if positions.is_empty() {
        return Err(EvalError::NoPoints {
            what: what.to_string(),
        });
    }
    if let Some((index, p)) = positions
        .iter()
        .enumerate()
        .find(|(_, p)| !p.iter().all(|&c| c.into().is_finite()))
    {
        return Err(EvalError::NonFiniteVertex {
            what: what.to_string(),
            index,
            x: p[0].into(),
            y: p[1].into(),
            z: p[2].into(),
        });
    }
    Ok(())
}

/// Mesh vertices as f64.
pub fn vertices_f64(mesh: &Mesh) -> Vec<[f64; 3]> {
    mesh.positions.iter().map(|p| p.map(f64::from)).collect()
}

fn corners(mesh: &Mesh, f: usize) -> [[f64; 3]; 3] {
    mesh.triangles[f].map(|i| mesh.positions[i as usize].map(f64::from))
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn norm(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Samples per chunk of the parallel samplers; each chunk has its own stream from the seed, so
/// results do not depend on the thread count.
const CHUNK: usize = 4096;

/// `count` points uniformly distributed over the surface of a validated mesh (triangles picked
/// with probability proportional to area, uniform barycentric coordinates), reproducible from
/// `seed`. A mesh of zero area gives its vertices' positions.
pub fn sample_surface_uniform(mesh: &Mesh, count: usize, seed: u64) -> Vec<[f64; 3]> {
    let mut cdf = Vec::with_capacity(mesh.triangles.len());
    let mut total = 0.0;
    for f in 0..mesh.triangles.len() {
        let [a, b, c] = corners(mesh, f);
        total += 0.5 * norm(cross(sub(b, a), sub(c, a)));
        cdf.push(total);
    }
    let mut out = vec![[0.0; 3]; count];
    out.par_chunks_mut(CHUNK)
        .enumerate()
        .for_each(|(chunk, points)| {
            let mut rng =
                SplitMix64::new(seed ^ (chunk as u64).wrapping_mul(0xA24B_AED4_963E_E407));
            for p in points {
                let target = rng.next_f64() * total;
                let f = cdf.partition_point(|&c| c <= target).min(cdf.len() - 1);
                let [a, b, c] = corners(mesh, f);
                let (r1, r2) = (rng.next_f64().sqrt(), rng.next_f64());
                let (wa, wb, wc) = (1.0 - r1, r1 * (1.0 - r2), r1 * r2);
                *p = std::array::from_fn(|k| wa * a[k] + wb * b[k] + wc * c[k]);
            }
        });
    out
}

/// A triangle's grid: corner v0, edges e1 and e2, and the steps n1, n2 along them.
type TriangleGrid = ([f64; 3], [f64; 3], [f64; 3], f64, f64);

/// The DTU script's mesh sampling: every vertex, plus for each triangle with non-zero area
/// (corners v0, v1, v2; edges e1 = v1 - v0, e2 = v2 - v0 of lengths l1, l2; |e1 x e2| = 2A) the
/// grid `v0 + e1 (i + 1/2)/n1 + e2 (j + 1/2)/n2` for `0 <= i <= n1`, `0 <= j <= n2` with
/// `(i + 1/2)/n1 + (j + 1/2)/n2 < 1`, where `n = floor(l / thr)` and
/// `thr = density sqrt(l1 l2 / 2A)` (about one point per `density^2` of area).
/// Fails when the grid would exceed `max_points` (a mesh in the wrong units).
pub fn sample_dtu_grid(
    mesh: &Mesh,
    density: f64,
    max_points: usize,
) -> Result<Vec<[f64; 3]>, EvalError> {
    let grid = |f: usize| -> Option<TriangleGrid> {
        let [a, b, c] = corners(mesh, f);
        let (e1, e2) = (sub(b, a), sub(c, a));
        let (l1, l2) = (norm(e1), norm(e2));
        let area2 = norm(cross(e1, e2));
        if area2.is_nan() || area2 <= 0.0 {
            return None;
        }
        let thr = density * (l1 * l2 / area2).sqrt();
        Some((a, e1, e2, (l1 / thr).floor(), (l2 / thr).floor()))
    };
    let estimate: f64 = (0..mesh.triangles.len())
        .into_par_iter()
        .filter_map(grid)
        .map(|(_, _, _, n1, n2)| 0.5 * (n1 + 1.0) * (n2 + 1.0))
        .sum();
    let vertices = vertices_f64(mesh);
    if estimate + vertices.len() as f64 > max_points as f64 {
        return Err(EvalError::BadInput {
            what: "mesh".to_string(),
            reason: format!(
                "sampling at {density} would make about {estimate:.3e} points (limit {max_points}); \
                 is the mesh in the protocol's units (DTU: millimetres)?"
            ),
        });
    }
    let samples: Vec<[f64; 3]> = (0..mesh.triangles.len())
        .into_par_iter()
        .filter_map(grid)
        .flat_map_iter(|(a, e1, e2, n1, n2)| {
            let (d1, d2) = (n1.max(1e-7), n2.max(1e-7));
            let (m1, m2) = (n1 as u64, n2 as u64);
            (0..=m1).flat_map(move |i| {
                let c0 = (i as f64 + 0.5) / d1;
                (0..=m2).map_while(move |j| {
                    let c1 = (j as f64 + 0.5) / d2;
                    (c0 + c1 < 1.0).then(|| std::array::from_fn(|k| e1[k] * c0 + e2[k] * c1 + a[k]))
                })
            })
        })
        .collect();
    let mut points = vertices;
    points.extend_from_slice(&samples);
    Ok(points)
}

/// Integer cell of `p` in a grid of cell size `cell`.
fn cell_of(p: &[f64; 3], cell: f64) -> [i64; 3] {
    p.map(|c| (c / cell).floor() as i64)
}

/// Radius thinning as in the DTU script: shuffle the points (seeded here; the script is
/// unseeded), then visit them in that order and keep each point not yet removed, removing every
/// other point within `radius` (inclusive) of it. Returns the kept points in grid order (sorted
/// by cell, which makes later nearest-neighbour queries cache-friendly).
///
/// The visit is inherently sequential and, in random order, memory-bound; so the neighbour lists
/// are first found in parallel in grid order (points sorted by (x, y) column of cell size
/// `radius` and then z; a query reads 9 columns and in each the cells z - 1 ..= z + 1), and the
/// sequential pass only follows those lists.
pub fn thin_by_radius(points: &[[f64; 3]], radius: f64, seed: u64) -> Vec<[f64; 3]> {
    let cells: Vec<[i64; 3]> = points.par_iter().map(|p| cell_of(p, radius)).collect();
    let mut point_from_sorted: Vec<u32> = (0..points.len() as u32).collect();
    point_from_sorted.par_sort_unstable_by_key(|&i| cells[i as usize]);
    let sorted: Vec<[f64; 3]> = point_from_sorted
        .iter()
        .map(|&i| points[i as usize])
        .collect();
    let sorted_cells: Vec<[i64; 3]> = point_from_sorted
        .iter()
        .map(|&i| cells[i as usize])
        .collect();
    drop(cells);
    let mut columns: GridMap<[i64; 2], (u32, u32)> = GridMap::default();
    let mut start = 0usize;
    while start < sorted.len() {
        let c = sorted_cells[start];
        let mut end = start + 1;
        while end < sorted.len() && sorted_cells[end][..2] == c[..2] {
            end += 1;
        }
        columns.insert([c[0], c[1]], (start as u32, end as u32));
        start = end;
    }

    // Neighbour lists (sorted positions within `radius`, self excluded), in CSR form.
    let r2 = radius * radius;
    let neighbours_of = |s: usize, out: &mut Vec<u32>| {
        let (p, c) = (sorted[s], sorted_cells[s]);
        for dx in -1..=1 {
            for dy in -1..=1 {
                let Some(&(a, b)) = columns.get(&[c[0] + dx, c[1] + dy]) else {
                    continue;
                };
                let (a, b) = (a as usize, b as usize);
                let first = a + sorted_cells[a..b].partition_point(|q| q[2] < c[2] - 1);
                for j in first..b {
                    if sorted_cells[j][2] > c[2] + 1 {
                        break;
                    }
                    let d = sub(p, sorted[j]);
                    if j != s && d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= r2 {
                        out.push(j as u32);
                    }
                }
            }
        }
    };
    let chunks: Vec<(Vec<u32>, Vec<u32>)> = (0..sorted.len().div_ceil(CHUNK))
        .into_par_iter()
        .map(|chunk| {
            let range = chunk * CHUNK..((chunk + 1) * CHUNK).min(sorted.len());
            let mut ends = Vec::with_capacity(range.len());
            let mut list = Vec::with_capacity(range.len() * 8);
            for s in range {
                neighbours_of(s, &mut list);
                ends.push(list.len() as u32);
            }
            (ends, list)
        })
        .collect();
    let mut offsets = Vec::with_capacity(sorted.len() + 1);
    offsets.push(0usize);
    let mut neighbours = Vec::with_capacity(chunks.iter().map(|c| c.1.len()).sum());
    for (ends, list) in chunks {
        let base = neighbours.len();
        offsets.extend(ends.iter().map(|&e| base + e as usize));
        neighbours.extend_from_slice(&list);
    }

    let mut sorted_from_point = vec![0u32; points.len()];
    for (s, &i) in point_from_sorted.iter().enumerate() {
        sorted_from_point[i as usize] = s as u32;
    }
    let mut order: Vec<u32> = (0..points.len() as u32).collect();
    SplitMix64::new(seed).shuffle(&mut order);
    // 0 = undecided, 1 = kept, 2 = removed.
    let mut state = vec![0u8; points.len()];
    for &i in &order {
        let s = sorted_from_point[i as usize] as usize;
        if state[s] != 0 {
            continue;
        }
        state[s] = 1;
        for &j in &neighbours[offsets[s]..offsets[s + 1]] {
            state[j as usize] = 2;
        }
    }
    sorted
        .iter()
        .zip(&state)
        .filter(|(_, &k)| k == 1)
        .map(|(p, _)| *p)
        .collect()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn unit_square() -> Mesh {
        Mesh {
            positions: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.0, 0.0],
                [0.0, 1.0, 0.0],
            ],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            ..Mesh::default()
        }
    }

    #[test]
    fn validation_names_the_problem() {
        let mut m = unit_square();
        assert!(validate_mesh(&m, "m").is_ok());
        m.positions[2][1] = f32::NAN;
        let e = validate_mesh(&m, "pred.ply").expect_err("nan");
        assert!(e.to_string().contains("pred.ply: vertex 2 is not finite"));
        m.triangles.clear();
        assert!(matches!(
            validate_mesh(&m, "m"),
            Err(EvalError::NoFaces { .. })
        ));
        let mut m = unit_square();
        m.triangles[1][2] = 9;
        assert!(matches!(
            validate_mesh(&m, "m"),
            Err(EvalError::BadFaceIndex { .. })
        ));
    }

    #[test]
    fn uniform_samples_cover_the_square_evenly() {
        let pts = sample_surface_uniform(&unit_square(), 40_000, 1);
        assert!(pts
            .iter()
            .all(|p| (0.0..=1.0).contains(&p[0]) && p[2] == 0.0));
        // Both triangles get half the samples; the mean is the centre.
        let lower = pts.iter().filter(|p| p[1] < p[0]).count() as f64 / pts.len() as f64;
        let mean_x = pts.iter().map(|p| p[0]).sum::<f64>() / pts.len() as f64;
        assert!((lower - 0.5).abs() < 0.01 && (mean_x - 0.5).abs() < 0.01);
        assert_eq!(pts, sample_surface_uniform(&unit_square(), 40_000, 1));
    }

    #[test]
    fn dtu_grid_has_one_point_per_density_squared_of_area() {
        // One right isosceles triangle with legs 1 along the axes: thr = d, n = 1/d, and the grid
        // keeps the (i, j) with i + j + 1 < n: n (n - 1) / 2 points, plus the 3 vertices.
        let tri = Mesh {
            positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            triangles: vec![[0, 1, 2]],
            ..Mesh::default()
        };
        let pts = sample_dtu_grid(&tri, 0.125, 1 << 20).expect("small");
        assert_eq!(pts.len(), 3 + 8 * 7 / 2);
        assert!(pts[3..]
            .iter()
            .all(|p| p[0] > 0.0 && p[1] > 0.0 && p[0] + p[1] < 1.0));
        // Any triangle: about area / d^2 points.
        let pts = sample_dtu_grid(&unit_square(), 0.01, 1 << 24).expect("small");
        assert!((pts.len() as f64 / 1e4 - 1.0).abs() < 0.03, "{}", pts.len());
        assert!(sample_dtu_grid(&unit_square(), 1e-5, 1 << 20).is_err());
    }

    #[test]
    fn thinning_leaves_no_two_points_within_the_radius_and_covers_the_rest() {
        let pts = sample_surface_uniform(&unit_square(), 20_000, 2);
        let r = 0.02;
        let kept = thin_by_radius(&pts, r, 3);
        assert!(kept.len() < pts.len() / 4 && kept.len() > 100);
        for (a, p) in kept.iter().enumerate().step_by(7) {
            for q in &kept[a + 1..] {
                assert!(norm(sub(*p, *q)) > r);
            }
        }
        // Every removed point lies within r of a kept one.
        for p in pts.iter().step_by(13) {
            assert!(kept.iter().any(|q| norm(sub(*p, *q)) <= r));
        }
    }
}
