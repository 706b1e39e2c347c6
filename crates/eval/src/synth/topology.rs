//! Built-in shapes with topology for the synthesiser: a chain of three linked tori (`rings`), a
//! chair with thin legs and a ring-shaped back (`chair`) and a 3x3x3 lattice of thin bars
//! (`lattice`). They test what a sphere cannot: holes, handles, thin parts a few pixels wide.
//!
//! Each shape is a union of components, and each component is a closed, watertight,
//! consistently outward-oriented (counter-clockwise seen from outside) triangle mesh with its
//! own vertices. Components may touch or overlap (the chair's legs touch the seat and its back
//! ring dips into it; the surface inside the seat is part of the mesh but never seen), but the
//! rings' tori keep a clear gap. The lattice is one component: the boundary of a union of boxes
//! on a non-uniform grid, which is closed and edge-manifold by construction (see
//! [`voxel_boundary`]), of genus 28.

use super::layout::merge;
use mesh::Mesh;
use std::collections::HashMap;

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The closed surface of the union of the cells `(i, j, k)` of the grid with cell boundaries
/// `planes[axis]` for which `occupied(i, j, k)`: one quad (two triangles) per cell face between
/// an occupied and an empty cell (or the outside), turned to face the empty side. Faces of
/// neighbouring cells share the grid's vertices, so there are no T-junctions and every edge is
/// used by two faces, unless two cells touch along an edge only (the caller's occupancy must
/// avoid that).
pub fn voxel_boundary(planes: [&[f64]; 3], occupied: impl Fn([usize; 3]) -> bool) -> Mesh {
    let dims = planes.map(|p| p.len().saturating_sub(1));
    // A cell index one step outside the grid wraps to usize::MAX and so reads as empty.
    let filled = |c: [usize; 3]| (0..3).all(|a| c[a] < dims[a]) && occupied(c);
    let mut vertex_of: HashMap<[usize; 3], u32> = HashMap::new();
    let mut mesh = Mesh::default();
    let cells = (0..dims[0] * dims[1] * dims[2])
        .map(|n| [n / (dims[1] * dims[2]), n / dims[2] % dims[1], n % dims[2]]);
    for cell in cells.filter(|&c| filled(c)) {
        for (axis, side) in (0..3).flat_map(|a| [(a, 0usize), (a, 1)]) {
            let mut next = cell;
            next[axis] = (next[axis] + side).wrapping_sub(1 - side);
            if filled(next) {
                continue;
            }
            let ids = face_corners(cell, axis, side).map(|g| {
                *vertex_of.entry(g).or_insert_with(|| {
                    mesh.positions
                        .push(std::array::from_fn(|a| planes[a][g[a]] as f32));
                    u32::try_from(mesh.positions.len() - 1).unwrap_or(u32::MAX)
                })
            });
            let outward: [f64; 3] = std::array::from_fn(|a| {
                if a == axis {
                    2.0 * side as f64 - 1.0
                } else {
                    0.0
                }
            });
            push_quad(&mut mesh, ids, outward);
        }
    }
    mesh
}

/// The four grid corners of the face of `cell` across `axis` on `side` (0 low, 1 high), in order
/// around the face.
fn face_corners(cell: [usize; 3], axis: usize, side: usize) -> [[usize; 3]; 4] {
    let (a1, a2) = ((axis + 1) % 3, (axis + 2) % 3);
    [(0, 0), (1, 0), (1, 1), (0, 1)].map(|(d1, d2)| {
        let mut g = cell;
        g[axis] += side;
        g[a1] += d1;
        g[a2] += d2;
        g
    })
}

/// Two triangles of the quad `ids` (in order around it), wound so the normal points along
/// `outward`.
fn push_quad(mesh: &mut Mesh, ids: [u32; 4], outward: [f64; 3]) {
    let p = ids.map(|i| mesh.positions[i as usize].map(f64::from));
    let n = cross(sub(p[1], p[0]), sub(p[2], p[0]));
    let [a, b, c, d] = if dot(n, outward) >= 0.0 {
        ids
    } else {
        [ids[0], ids[3], ids[2], ids[1]]
    };
    mesh.triangles.push([a, b, c]);
    mesh.triangles.push([a, c, d]);
}

/// An axis-aligned box from corner `lo` to corner `hi` (12 outward triangles).
pub fn cuboid(lo: [f64; 3], hi: [f64; 3]) -> Mesh {
    voxel_boundary([&[lo[0], hi[0]], &[lo[1], hi[1]], &[lo[2], hi[2]]], |_| {
        true
    })
}

/// A torus whose core circle (radius `major`) lies in the plane spanned by the orthonormal
/// `u` and `v` around `centre`, tube radius `minor`; `segments` rings of `sides` vertices,
/// oriented outward.
pub fn torus(
    centre: [f64; 3],
    (u, v): ([f64; 3], [f64; 3]),
    (major, minor): (f64, f64),
    (segments, sides): (u32, u32),
) -> Mesh {
    let w = cross(u, v);
    let mut positions = Vec::with_capacity((segments * sides) as usize);
    for i in 0..segments {
        let (st, ct) = (f64::from(i) / f64::from(segments) * std::f64::consts::TAU).sin_cos();
        let radial: [f64; 3] = std::array::from_fn(|k| ct * u[k] + st * v[k]);
        for j in 0..sides {
            let (sp, cp) = (f64::from(j) / f64::from(sides) * std::f64::consts::TAU).sin_cos();
            positions.push(std::array::from_fn(|k| {
                (centre[k] + (major + minor * cp) * radial[k] + minor * sp * w[k]) as f32
            }));
        }
    }
    let mut triangles = Vec::with_capacity((2 * segments * sides) as usize);
    let at = |a: u32, b: u32| (a % segments) * sides + (b % sides);
    for i in 0..segments {
        for j in 0..sides {
            let (a, b, c, d) = (at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1));
            triangles.push([a, b, c]);
            triangles.push([a, c, d]);
        }
    }
    let mut m = Mesh {
        positions,
        triangles,
        ..Mesh::default()
    };
    if super::shapes::signed_volume(&m) < 0.0 {
        for t in &mut m.triangles {
            t.swap(1, 2);
        }
    }
    m
}

/// Three linked tori in a chain (genus 3 in all). Core radius 1, tube 0.2; the middle torus
/// stands in the xz plane, the outer two lie in the xy plane with centres 4/3 from it. That
/// spacing balances the two gaps: a ring's core circle passes within 2 - 4/3 of its neighbour's,
/// and the outer rings' cores within 2 * 4/3 - 2 of each other, so both are 2/3, and the tube
/// surfaces stay 2/3 - 2 * 0.2 apart.
pub fn rings() -> Mesh {
    let (x, y, z) = ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
    let d = 4.0 / 3.0;
    let size = (1.0, 0.2);
    let res = (96, 24);
    merge(&[
        &torus([-d, 0.0, 0.0], (x, y), size, res),
        &torus([0.0, 0.0, 0.0], (x, z), size, res),
        &torus([d, 0.0, 0.0], (x, y), size, res),
    ])
}

/// Leg width of [`chair`] before normalisation; after it (scale ~0.87) about 0.07.
pub const CHAIR_LEG: f64 = 0.08;

/// A chair: a 1 x 1 x 0.1 seat at height 0.9, four square legs of width [`CHAIR_LEG`] under its
/// corners touching its underside, and a ring (core radius 0.38, tube 0.045) standing on its back
/// edge, dipping half a tube radius into the seat so the two visibly join.
pub fn chair() -> Mesh {
    let (h, t) = (0.5, CHAIR_LEG);
    let mut parts = vec![cuboid([-h, -h, 0.9], [h, h, 1.0])];
    for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
        let (x0, x1) = if sx < 0.0 { (-h, -h + t) } else { (h - t, h) };
        let (y0, y1) = if sy < 0.0 { (-h, -h + t) } else { (h - t, h) };
        parts.push(cuboid([x0, y0, 0.0], [x1, y1, 0.9]));
    }
    let (major, minor) = (0.38, 0.045);
    parts.push(torus(
        [0.0, h - 0.06, 1.0 + major + 0.5 * minor],
        ([1.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
        (major, minor),
        (64, 16),
    ));
    merge(&parts.iter().collect::<Vec<_>>())
}

/// Bar width of [`lattice`] relative to its node spacing; normalised (half-diagonal ~1.84)
/// about 0.065.
pub const LATTICE_BAR: f64 = 0.12;

/// A 3x3x3 lattice of square bars joining 27 nodes with spacing 1: the union of the cells of a
/// 5 x 5 x 5 grid (bar, gap, bar, gap, bar along each axis) with at most one index in a gap,
/// i.e. nodes (no gap index) and bars (one). 54 bars on 27 nodes make a surface of genus
/// 54 - 27 + 1 = 28. Cells that touch along an edge always share a third occupied cell there
/// (a node, or a bar in the plane of two crossing bars), so the surface is edge-manifold.
pub fn lattice() -> Mesh {
    let w = LATTICE_BAR;
    let planes = [0.0, w, 1.0, 1.0 + w, 2.0, 2.0 + w];
    voxel_boundary([&planes, &planes, &planes], |c| {
        c.iter().filter(|&&i| i % 2 == 1).count() <= 1
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::normalize_to_unit_sphere;
    use crate::synth::shapes::{builtin_shape, signed_volume, SHAPE_NAMES};

    /// The components (faces sharing vertices) of `m` as separate meshes.
    fn components(m: &Mesh) -> Vec<Mesh> {
        let (component_of_face, count) = mesh::cleanup::connected_components(m);
        (0..count)
            .map(|c| {
                let part = Mesh {
                    triangles: m
                        .triangles
                        .iter()
                        .zip(&component_of_face)
                        .filter(|&(_, &k)| k as usize == c)
                        .map(|(t, _)| *t)
                        .collect(),
                    ..m.clone()
                };
                mesh::cleanup::remove_unreferenced_vertices(&part)
            })
            .collect()
    }

    /// Genus from the Euler characteristic V - E + F = 2 - 2g of a closed orientable surface.
    fn genus(m: &Mesh) -> i64 {
        let report = mesh::cleanup::edge_manifold_report(m);
        let chi = m.vertex_count() as i64 - report.edges as i64 + m.face_count() as i64;
        assert_eq!(chi % 2, 0, "odd Euler characteristic {chi}");
        (2 - chi) / 2
    }

    /// Checks that every component is closed, consistently oriented and outward, and returns
    /// their genera sorted.
    fn component_genera(name: &str, m: &Mesh) -> Vec<i64> {
        let mut genera: Vec<i64> = components(m)
            .iter()
            .enumerate()
            .map(|(c, part)| {
                let report = mesh::cleanup::edge_manifold_report(part);
                assert!(report.is_watertight(), "{name} component {c}: {report:?}");
                assert!(
                    report.is_consistently_oriented(),
                    "{name} component {c}: {report:?}"
                );
                assert!(
                    signed_volume(part) > 0.0,
                    "{name} component {c} faces inward"
                );
                genus(part)
            })
            .collect();
        genera.sort_unstable();
        genera
    }

    #[test]
    fn every_builtin_component_is_closed_outward_and_of_the_expected_genus() {
        let expected: [(&str, &[i64]); 6] = [
            ("torus-knot", &[1]),
            ("bumpy-sphere", &[0]),
            ("sphere", &[0]),
            ("rings", &[1, 1, 1]),
            ("chair", &[0, 0, 0, 0, 0, 1]),
            ("lattice", &[28]),
        ];
        assert_eq!(expected.len(), SHAPE_NAMES.len());
        for (name, genera) in expected {
            let m = builtin_shape(name).expect("known");
            assert_eq!(component_genera(name, &m), genera, "{name}");
        }
    }

    #[test]
    fn rings_do_not_touch_and_thin_parts_are_a_few_pixels_wide() {
        let mut rings = rings();
        normalize_to_unit_sphere(&mut rings);
        let parts = components(&rings);
        for a in 0..parts.len() {
            for b in a + 1..parts.len() {
                let gap = parts[a]
                    .positions
                    .iter()
                    .flat_map(|p| {
                        parts[b]
                            .positions
                            .iter()
                            .map(move |q| (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f32>().sqrt())
                    })
                    .fold(f32::INFINITY, f32::min);
                // The tube surfaces are (2/3 - 0.4) / 2.53 ~ 0.105 apart after normalisation.
                assert!(gap > 0.09, "rings {a} and {b} are {gap} apart");
            }
        }
        // Legs of the normalised chair: the thin components with the smallest footprint.
        let mut chair = chair();
        normalize_to_unit_sphere(&mut chair);
        let mut widths: Vec<f32> = components(&chair)
            .iter()
            .filter_map(|p| p.bounds())
            .map(|(lo, hi)| (hi[0] - lo[0]).min(hi[1] - lo[1]))
            .collect();
        widths.sort_by(f32::total_cmp);
        for w in &widths[..4] {
            assert!((0.06..=0.08).contains(w), "leg width {w}");
        }
        let mut lattice = lattice();
        let (_, scale) = normalize_to_unit_sphere(&mut lattice);
        let bar = LATTICE_BAR * scale;
        assert!((0.06..=0.08).contains(&bar), "bar width {bar}");
    }

    #[test]
    fn a_single_cell_box_has_the_expected_volume() {
        let b = cuboid([0.0, 0.0, 0.0], [1.0, 2.0, 3.0]);
        assert_eq!((b.vertex_count(), b.face_count()), (8, 12));
        assert!((signed_volume(&b) - 6.0).abs() < 1e-9);
    }
}
