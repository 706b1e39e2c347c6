//! What the synthesiser's rays can hit: the object(s), and in scene mode their surroundings.
//!
//! One object is normalised into the unit sphere as it is. Several objects are each normalised
//! into the unit sphere, stood on z = 0 in the cells of a square grid (pitch 2.3, so the unit
//! spheres' footprints cannot overlap) and the group normalised again, so the cameras frame them
//! all like one object.
//!
//! Scene mode adds what real captures (Tanks and Temples, Mip-NeRF 360) have around the object: a
//! thin ground slab whose top touches the objects' lowest point, three times as wide as the unit
//! sphere, and a far background, an inverted sphere (faces wound to face its centre) of three
//! camera radii, so that every ray hits something and the images are opaque. The slab is scored
//! with the objects (`gt_mesh.ply`); the background is written apart (`gt_background.ply`).

use super::appearance::{Appearance, Material};
use super::normalize_to_unit_sphere;
use super::shapes::icosphere;
use super::topology::cuboid;
use crate::error::EvalError;
use mesh::Mesh;
use scene::Camera;

/// Half the width of the ground slab (unit-sphere units): the slab is 3x the object's width.
pub const GROUND_HALF_WIDTH: f64 = 3.0;
/// Thickness of the ground slab.
pub const GROUND_THICKNESS: f64 = 0.05;
/// Background radius in camera radii.
pub const BACKGROUND_RADII: f64 = 3.0;
/// Grid pitch of several objects, before the group is normalised: each is at most 2 wide.
const OBJECT_PITCH: f64 = 2.3;
/// Least height of a camera above the ground's top in scene mode.
const CAMERA_CLEARANCE: f64 = 0.05;

/// The map from an input mesh's coordinates to the scene's: `p -> (p - centre) * scale`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Placement {
    pub centre: [f64; 3],
    pub scale: f64,
}

/// The ground slab (`z` from `ground_top_z - ground_thickness` to `ground_top_z`, `x` and `y`
/// within `ground_half_width` of 0) and the background sphere (centre 0) of scene mode.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Surroundings {
    pub ground_top_z: f64,
    pub ground_half_width: f64,
    pub ground_thickness: f64,
    pub background_radius: f64,
}

/// The scene's parts, and everything merged for ray casting.
pub struct World {
    /// The normalised foreground objects, in input order.
    pub objects: Mesh,
    /// One per input object.
    pub placements: Vec<Placement>,
    /// Scene mode: the ground slab and the background sphere.
    pub ground: Option<Mesh>,
    pub background: Option<Mesh>,
    pub surroundings: Option<Surroundings>,
    /// Objects, ground, background, in that order (so the objects keep their face numbers).
    pub render_mesh: Mesh,
    /// The material of each face of `render_mesh`.
    pub appearance: Appearance,
}

/// Concatenates meshes: positions and faces; colours when every part has them; corner UVs when
/// any has them (zeros for the others, whose materials do not read them). Normals are dropped
/// (the renderer uses face normals) and so is the texture path (materials hold the images).
pub fn merge(parts: &[&Mesh]) -> Mesh {
    let mut out = Mesh::default();
    let all_colours = parts.iter().all(|p| p.colors.is_some());
    let any_uvs = parts.iter().any(|p| p.corner_uvs.is_some());
    let mut colors = Vec::new();
    let mut uvs = Vec::new();
    for part in parts {
        let base = u32::try_from(out.positions.len()).unwrap_or(u32::MAX);
        out.positions.extend_from_slice(&part.positions);
        out.triangles
            .extend(part.triangles.iter().map(|t| t.map(|i| i + base)));
        if let (true, Some(c)) = (all_colours, &part.colors) {
            colors.extend_from_slice(c);
        }
        if any_uvs {
            match &part.corner_uvs {
                Some(u) => uvs.extend_from_slice(u),
                None => uvs.extend(std::iter::repeat_n([[0.0; 2]; 3], part.face_count())),
            }
        }
    }
    out.colors = all_colours.then_some(colors);
    out.corner_uvs = any_uvs.then_some(uvs);
    out
}

/// Normalises one object, or lays several out on a grid and normalises the group (see the
/// module doc). Returns the merged objects and each input's placement.
pub fn place_objects(objects: &[Mesh]) -> Result<(Mesh, Vec<Placement>), EvalError> {
    if let [single] = objects {
        let mut m = single.clone();
        let (centre, scale) = normalize_to_unit_sphere(&mut m);
        m.normals = None;
        return Ok((m, vec![Placement { centre, scale }]));
    }
    if objects.is_empty() {
        return Err(EvalError::BadInput {
            what: "synth".to_string(),
            reason: "no objects to render".to_string(),
        });
    }
    let cols = (objects.len() as f64).sqrt().ceil() as usize;
    let mut placed = Vec::with_capacity(objects.len());
    let mut steps = Vec::with_capacity(objects.len());
    for (i, object) in objects.iter().enumerate() {
        let mut m = object.clone();
        let (c1, s1) = normalize_to_unit_sphere(&mut m);
        let (lo, hi) = m.bounds().unwrap_or(([0.0; 3], [0.0; 3]));
        let cell = [
            (i % cols) as f64 * OBJECT_PITCH,
            -((i / cols) as f64) * OBJECT_PITCH,
        ];
        // Centre the footprint in the cell and stand the object on z = 0.
        let t = [
            cell[0] - 0.5 * f64::from(lo[0] + hi[0]),
            cell[1] - 0.5 * f64::from(lo[1] + hi[1]),
            -f64::from(lo[2]),
        ];
        for p in &mut m.positions {
            *p = std::array::from_fn(|k| (f64::from(p[k]) + t[k]) as f32);
        }
        placed.push(m);
        steps.push((c1, s1, t));
    }
    let refs: Vec<&Mesh> = placed.iter().collect();
    let mut merged = merge(&refs);
    let (c2, s2) = normalize_to_unit_sphere(&mut merged);
    // ((p - c1) s1 + t - c2) s2 = (p - (c1 - (t - c2) / s1)) s1 s2.
    let placements = steps
        .into_iter()
        .map(|(c1, s1, t)| Placement {
            centre: std::array::from_fn(|k| c1[k] - (t[k] - c2[k]) / s1),
            scale: s1 * s2,
        })
        .collect();
    Ok((merged, placements))
}

/// An inverted sphere of `radius` around the origin: faces wound to face the centre.
pub fn background_sphere(radius: f64) -> Mesh {
    let mut m = icosphere(4);
    for p in &mut m.positions {
        *p = p.map(|c| (f64::from(c) * radius) as f32);
    }
    for t in &mut m.triangles {
        t.swap(1, 2);
    }
    m
}

/// The surroundings of normalised `objects` seen from cameras at `camera_radius`.
pub fn surroundings_for(objects: &Mesh, camera_radius: f64) -> Surroundings {
    let lowest = objects.bounds().map_or(-1.0, |(lo, _)| f64::from(lo[2]));
    let bottom = lowest - GROUND_THICKNESS;
    let corner = (2.0 * GROUND_HALF_WIDTH * GROUND_HALF_WIDTH + bottom * bottom).sqrt();
    Surroundings {
        ground_top_z: lowest,
        ground_half_width: GROUND_HALF_WIDTH,
        ground_thickness: GROUND_THICKNESS,
        // Keep the wall well beyond the slab even for cameras close to the object.
        background_radius: (BACKGROUND_RADII * camera_radius).max(1.5 * corner),
    }
}

/// Builds the world of `objects` (validated, in any frame); in scene mode with surroundings for
/// cameras at `camera_radius`.
pub fn build_world(
    objects: &[Mesh],
    scene_mode: bool,
    camera_radius: f64,
) -> Result<World, EvalError> {
    let (placed, placements) = place_objects(objects)?;
    let mut materials = Vec::with_capacity(objects.len() + 2);
    for object in objects {
        materials.push((Material::object(object)?, object.face_count()));
    }
    if !scene_mode {
        return Ok(World {
            render_mesh: merge(&[&placed]),
            objects: placed,
            placements,
            ground: None,
            background: None,
            surroundings: None,
            appearance: Appearance::new(materials),
        });
    }
    let s = surroundings_for(&placed, camera_radius);
    let w = s.ground_half_width;
    let ground = cuboid(
        [-w, -w, s.ground_top_z - s.ground_thickness],
        [w, w, s.ground_top_z],
    );
    let background = background_sphere(s.background_radius);
    materials.push((Material::ground(), ground.face_count()));
    materials.push((Material::background(), background.face_count()));
    Ok(World {
        render_mesh: merge(&[&placed, &ground, &background]),
        objects: placed,
        placements,
        ground: Some(ground),
        background: Some(background),
        surroundings: Some(s),
        appearance: Appearance::new(materials),
    })
}

/// Scene mode: every camera must be above the ground (a camera under it sees only the slab's
/// underside) and inside the background.
pub fn check_cameras(s: &Surroundings, cameras: &[Camera]) -> Result<(), EvalError> {
    for cam in cameras {
        let c = cam.centre();
        let reason = if c.z < s.ground_top_z + CAMERA_CLEARANCE {
            format!(
                "camera {} at height {:.3} is not above the ground (top at {:.3}); use a rig \
                 with cameras above the horizon (hemisphere or dtu)",
                cam.name, c.z, s.ground_top_z
            )
        } else if c.length() >= s.background_radius {
            format!(
                "camera {} is outside the background sphere (radius {:.3})",
                cam.name, s.background_radius
            )
        } else {
            continue;
        };
        return Err(EvalError::BadInput {
            what: "synth scene".to_string(),
            reason,
        });
    }
    Ok(())
}

/// The faces of `mesh` whose centroid lies above height `z` (for sampling the visible part of
/// the ground and the background); vertices are kept as they are.
pub fn faces_above(mesh: &Mesh, z: f64) -> Mesh {
    let triangles = mesh
        .triangles
        .iter()
        .filter(|t| {
            t.iter()
                .map(|&i| f64::from(mesh.positions[i as usize][2]))
                .sum::<f64>()
                / 3.0
                > z
        })
        .copied()
        .collect();
    Mesh {
        positions: mesh.positions.clone(),
        triangles,
        ..Mesh::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::shapes::builtin_shape;

    #[test]
    fn several_objects_stand_side_by_side_without_overlap_and_placements_map_inputs() {
        let inputs: Vec<Mesh> = ["torus-knot", "chair", "rings"]
            .map(|n| builtin_shape(n).expect("known"))
            .to_vec();
        let (merged, placements) = place_objects(&inputs).expect("placed");
        let (lo, hi) = merged.bounds().expect("bounds");
        let r = merged
            .positions
            .iter()
            .map(|p| p.iter().map(|c| c * c).sum::<f32>().sqrt())
            .fold(0.0, f32::max);
        assert!((r - 1.0).abs() < 1e-5, "{r}");
        let mut boxes = Vec::new();
        let mut start = 0;
        for (input, place) in inputs.iter().zip(&placements) {
            let n = input.vertex_count();
            let part = &merged.positions[start..start + n];
            // The placement maps the input onto its copy in the scene.
            for (p, q) in input.positions.iter().zip(part) {
                for k in 0..3 {
                    let mapped = (f64::from(p[k]) - place.centre[k]) * place.scale;
                    assert!((mapped - f64::from(q[k])).abs() < 1e-4);
                }
            }
            let lowest = part.iter().map(|p| p[2]).fold(f32::INFINITY, f32::min);
            assert!((lowest - lo[2]).abs() < 1e-5, "all stand on one floor");
            let bx = part
                .iter()
                .fold(([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]), |b, p| {
                    (
                        [b.0[0].min(p[0]), b.0[1].min(p[1])],
                        [b.1[0].max(p[0]), b.1[1].max(p[1])],
                    )
                });
            boxes.push(bx);
            start += n;
        }
        for a in 0..boxes.len() {
            for b in a + 1..boxes.len() {
                let apart =
                    (0..2).any(|k| boxes[a].1[k] < boxes[b].0[k] || boxes[b].1[k] < boxes[a].0[k]);
                assert!(apart, "objects {a} and {b} overlap");
            }
        }
        assert!(hi[2] > lo[2]);
    }

    #[test]
    fn the_background_faces_inward_and_cameras_below_the_ground_are_rejected() {
        let bg = background_sphere(12.0);
        assert!(crate::synth::shapes::signed_volume(&bg) < 0.0);
        let s = surroundings_for(&builtin_shape("sphere").expect("known"), 4.0);
        assert!((s.ground_top_z + 1.0).abs() < 1e-6 && (s.background_radius - 12.0).abs() < 1e-9);
        let below = crate::synth::look_at_origin(
            "r_0".to_string(),
            glam::DVec3::new(0.0, -4.0, -2.0),
            8,
            40.0,
        )
        .expect("camera");
        let e = check_cameras(&s, &[below]).expect_err("below the ground");
        assert!(
            e.to_string().contains("r_0") && e.to_string().contains("above"),
            "{e}"
        );
    }
}
