//! Built-in procedural shapes for the synthesiser, generated in code so that a fresh clone can
//! make a scene without any file: an icosphere, a sphere with smooth bumps and a (2, 3) torus
//! knot tube. All are closed, watertight, consistently oriented (outward, counter-clockwise) and
//! free of self-intersections. The shapes with holes and thin parts (`rings`, `chair`,
//! `lattice`) are unions of such closed components; see `topology`.

use super::topology;
use crate::error::EvalError;
use mesh::Mesh;
use std::collections::HashMap;

/// Names accepted by [`builtin_shape`].
pub const SHAPE_NAMES: [&str; 6] = [
    "torus-knot",
    "bumpy-sphere",
    "sphere",
    "rings",
    "chair",
    "lattice",
];

/// The built-in shape `name`, or `None` for an unknown name (see [`SHAPE_NAMES`]).
pub fn builtin_shape(name: &str) -> Option<Mesh> {
    match name {
        "torus-knot" => Some(torus_knot(2, 3, 384, 32)),
        "bumpy-sphere" => Some(bumpy_sphere(5)),
        "sphere" => Some(icosphere(5)),
        "rings" => Some(topology::rings()),
        "chair" => Some(topology::chair()),
        "lattice" => Some(topology::lattice()),
        _ => None,
    }
}

/// The built-in shapes of a comma-separated list such as `torus-knot,chair` (a name may repeat),
/// or an error naming the first unknown or empty entry and listing the known names.
pub fn builtin_shapes(list: &str) -> Result<Vec<Mesh>, EvalError> {
    list.split(',')
        .map(str::trim)
        .map(|name| {
            builtin_shape(name).ok_or_else(|| {
                let which = if name.is_empty() {
                    "an empty shape name".to_string()
                } else {
                    format!("unknown shape '{name}'")
                };
                EvalError::BadInput {
                    what: "synth shape".to_string(),
                    reason: format!("{which} in '{list}' (known: {})", SHAPE_NAMES.join(", ")),
                }
            })
        })
        .collect()
}

/// Unit icosphere: the icosahedron with every triangle split in four `level` times, vertices
/// projected onto the sphere. `20 * 4^level` triangles.
pub fn icosphere(level: u32) -> Mesh {
    let t = (1.0 + 5.0f64.sqrt()) / 2.0;
    let mut positions: Vec<[f64; 3]> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .map(normalized)
    .to_vec();
    let mut triangles: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..level {
        let mut midpoint: HashMap<(u32, u32), u32> = HashMap::new();
        let mut mid = |a: u32, b: u32, positions: &mut Vec<[f64; 3]>| -> u32 {
            *midpoint.entry((a.min(b), a.max(b))).or_insert_with(|| {
                let (p, q) = (positions[a as usize], positions[b as usize]);
                positions.push(normalized(std::array::from_fn(|k| p[k] + q[k])));
                (positions.len() - 1) as u32
            })
        };
        let mut next = Vec::with_capacity(triangles.len() * 4);
        for [a, b, c] in triangles {
            let ab = mid(a, b, &mut positions);
            let bc = mid(b, c, &mut positions);
            let ca = mid(c, a, &mut positions);
            next.extend_from_slice(&[[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        triangles = next;
    }
    Mesh {
        positions: positions.iter().map(|p| p.map(|c| c as f32)).collect(),
        triangles,
        ..Mesh::default()
    }
}

fn normalized(p: [f64; 3]) -> [f64; 3] {
    let n = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    p.map(|c| c / n)
}

/// The bump field of [`bumpy_sphere`] at a unit direction: a few smooth lobes, amplitude < 0.15.
fn bump(d: [f64; 3]) -> f64 {
    0.08 * (4.0 * d[0] + 1.0).sin() * (5.0 * d[1] + 2.0).sin() * (3.0 * d[2] + 0.5).sin()
        + 0.05 * (7.0 * d[1] - 0.3).sin() * (6.0 * d[2] + 1.1).cos()
}

/// A unit icosphere displaced radially by smooth bumps (radius between about 0.87 and 1.13).
pub fn bumpy_sphere(level: u32) -> Mesh {
    let mut m = icosphere(level);
    for p in &mut m.positions {
        let d = p.map(f64::from);
        let r = 1.0 + bump(d);
        *p = d.map(|c| (c * r) as f32);
    }
    m
}

/// A (p, q) torus-knot tube: the curve of three.js `TorusKnotGeometry` (radius 1) with a tube of
/// radius 0.3, `segments` rings of `sides` vertices along it, Frenet frames from the analytic
/// curve (they close up because the curve is periodic).
pub fn torus_knot(p: u32, q: u32, segments: u32, sides: u32) -> Mesh {
    let (pf, qf) = (f64::from(p), f64::from(q));
    let curve = |u: f64| -> [f64; 3] {
        let cs = (qf / pf * u).cos();
        [
            (2.0 + cs) * 0.5 * u.cos(),
            (2.0 + cs) * 0.5 * u.sin(),
            (qf / pf * u).sin() * 0.5,
        ]
    };
    let tube = 0.3;
    let mut positions = Vec::with_capacity((segments * sides) as usize);
    for i in 0..segments {
        let u = f64::from(i) / f64::from(segments) * pf * std::f64::consts::TAU;
        let h = 1e-4;
        let (a, c, b) = (curve(u - h), curve(u), curve(u + h));
        let t = normalized(std::array::from_fn(|k| b[k] - a[k]));
        let acc: [f64; 3] = std::array::from_fn(|k| b[k] - 2.0 * c[k] + a[k]);
        let along = acc[0] * t[0] + acc[1] * t[1] + acc[2] * t[2];
        let n = normalized(std::array::from_fn(|k| acc[k] - along * t[k]));
        let bn = [
            t[1] * n[2] - t[2] * n[1],
            t[2] * n[0] - t[0] * n[2],
            t[0] * n[1] - t[1] * n[0],
        ];
        for j in 0..sides {
            let th = f64::from(j) / f64::from(sides) * std::f64::consts::TAU;
            let (s, co) = th.sin_cos();
            positions.push(std::array::from_fn(|k| {
                (c[k] + tube * (co * n[k] + s * bn[k])) as f32
            }));
        }
    }
    let mut triangles = Vec::with_capacity((2 * segments * sides) as usize);
    for i in 0..segments {
        for j in 0..sides {
            let v = |a: u32, b: u32| (a % segments) * sides + (b % sides);
            let (a, b, c, d) = (v(i, j), v(i + 1, j), v(i + 1, j + 1), v(i, j + 1));
            triangles.push([a, b, c]);
            triangles.push([a, c, d]);
        }
    }
    let mut m = Mesh {
        positions,
        triangles,
        ..Mesh::default()
    };
    orient_outward(&mut m);
    m
}

/// Signed volume of a closed mesh (positive when faces wind counter-clockwise seen from outside).
pub fn signed_volume(mesh: &Mesh) -> f64 {
    mesh.triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| mesh.positions[i as usize].map(f64::from));
            (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                + a[2] * (b[0] * c[1] - b[1] * c[0]))
                / 6.0
        })
        .sum()
}

/// Flips every face of a closed mesh whose winding gives a negative volume.
fn orient_outward(mesh: &mut Mesh) {
    if signed_volume(mesh) < 0.0 {
        for t in &mut mesh.triangles {
            t.swap(1, 2);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every undirected edge is used by exactly two faces, once in each direction.
    fn assert_watertight(m: &Mesh) {
        let mut directed: HashMap<(u32, u32), u32> = HashMap::new();
        for t in &m.triangles {
            for k in 0..3 {
                *directed.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
            }
        }
        for (&(a, b), &n) in &directed {
            assert_eq!(n, 1, "edge {a}-{b} used {n} times in one direction");
            assert_eq!(directed.get(&(b, a)), Some(&1), "edge {a}-{b} is a border");
        }
    }

    #[test]
    fn icosphere_is_a_closed_unit_sphere() {
        let m = icosphere(3);
        assert_eq!(m.face_count(), 20 * 64);
        assert_watertight(&m);
        let v = signed_volume(&m);
        assert!(
            v > 0.0 && (v - 4.0 / 3.0 * std::f64::consts::PI).abs() < 0.05,
            "{v}"
        );
        assert!(m.positions.iter().all(|p| {
            let r = p.iter().map(|c| c * c).sum::<f32>().sqrt();
            (r - 1.0).abs() < 1e-6
        }));
    }

    #[test]
    fn builtin_shapes_are_watertight_and_outward() {
        for name in SHAPE_NAMES {
            let m = builtin_shape(name).expect("known");
            assert_watertight(&m);
            assert!(signed_volume(&m) > 0.0, "{name}");
        }
        // The knot's tube volume: pi r^2 times the curve length (about 15.9).
        let knot = builtin_shape("torus-knot").expect("known");
        let v = signed_volume(&knot);
        assert!(
            (v / (std::f64::consts::PI * 0.09 * 15.9) - 1.0).abs() < 0.05,
            "{v}"
        );
        assert!(builtin_shape("cube").is_none());
    }

    #[test]
    fn shape_lists_parse_and_unknown_names_list_the_known_ones() {
        let both = builtin_shapes("torus-knot, chair").expect("known");
        assert_eq!(both.len(), 2);
        assert_eq!(both[1], topology::chair());
        for bad in ["torus-knot,cube", "chair,", ""] {
            let e = builtin_shapes(bad).expect_err("unknown");
            assert!(
                e.to_string().contains("known: torus-knot, bumpy-sphere"),
                "{e}"
            );
        }
    }
}
