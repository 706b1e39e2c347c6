//! Which connected components of an extracted mesh the training views support. TSDF fusion
//! leaves, beside the object, small specks from stray surfels and shells hidden inside thick
//! parts; "keep the largest component" removes those but also every other real part of a scene
//! of several objects. Here a component is kept when the cameras see enough of it: its screen
//! coverage (pixels it owns, summed over the views, with occlusion) is at least a fraction of the
//! best-covered component's, in at least a few views. Hidden shells own no pixel; specks own few.

use crate::cleanup::{connected_components, filter_faces, remove_unreferenced_vertices};
use crate::raster::{rasterize, RasterError, NO_FACE};
use crate::Mesh;
use scene::Camera;

/// When a component counts as supported by the views.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SupportRule {
    /// Screen coverage at least this fraction of the best-covered component's.
    pub min_share: f64,
    /// ... owning at least `min_pixels` pixels in at least this many views.
    pub min_views: usize,
    pub min_pixels: usize,
    /// At most this many views (evenly spaced in the given order) are rasterised.
    pub max_views: usize,
    /// Near plane (camera z) of the rasteriser.
    pub near: f64,
}

impl Default for SupportRule {
    fn default() -> Self {
        Self {
            min_share: 0.01,
            min_views: 2,
            min_pixels: 4,
            max_views: 64,
            near: 1e-3,
        }
    }
}

/// How much of each connected component the views see.
#[derive(Clone, Debug, PartialEq)]
pub struct ComponentCoverage {
    /// Per face, its component (numbered as [`connected_components`]).
    pub component_of_face: Vec<u32>,
    /// Per component, the pixels it owns over the views.
    pub pixels: Vec<u64>,
    /// Per component, the views in which it owns at least `rule.min_pixels`.
    pub views: Vec<usize>,
}

/// Per component (numbered as [`connected_components`]): pixels owned over the views, and the
/// number of views in which it owns at least `rule.min_pixels`.
pub fn component_coverage(
    mesh: &Mesh,
    cameras: &[&Camera],
    rule: &SupportRule,
) -> Result<ComponentCoverage, RasterError> {
    let (component_of_face, count) = connected_components(mesh);
    let mut pixels = vec![0u64; count];
    let mut views = vec![0usize; count];
    let step = cameras.len().div_ceil(rule.max_views.max(1)).max(1);
    let mut in_view = vec![0usize; count];
    for camera in cameras.iter().step_by(step) {
        let out = rasterize(&mesh.positions, &mesh.triangles, camera, rule.near)?;
        in_view.fill(0);
        for &f in &out.face_id {
            if f != NO_FACE {
                in_view[component_of_face[f as usize] as usize] += 1;
            }
        }
        for c in 0..count {
            pixels[c] += in_view[c] as u64;
            views[c] += usize::from(in_view[c] >= rule.min_pixels);
        }
    }
    Ok(ComponentCoverage {
        component_of_face,
        pixels,
        views,
    })
}

/// What [`supported_components`] kept and dropped, so a caller can say when the rule dropped
/// something large (a real part the views saw too little of, rather than a speck or a shell).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SupportSummary {
    pub kept: usize,
    pub kept_faces: usize,
    pub dropped: usize,
    pub dropped_faces: usize,
    /// The dropped component with the most faces: its faces, its coverage as a share of the
    /// best-covered component's, and the views in which it owns `rule.min_pixels`.
    pub largest_dropped_faces: usize,
    pub largest_dropped_share: f64,
    pub largest_dropped_views: usize,
}

/// Keeps the components that `rule` finds supported by `cameras`, then drops unreferenced
/// vertices. A mesh that no view sees at all is returned whole: there is nothing to judge by.
pub fn keep_supported_components(
    mesh: &Mesh,
    cameras: &[&Camera],
    rule: &SupportRule,
) -> Result<Mesh, RasterError> {
    supported_components(mesh, cameras, rule).map(|(m, _)| m)
}

/// [`keep_supported_components`] with the summary of its decision.
pub fn supported_components(
    mesh: &Mesh,
    cameras: &[&Camera],
    rule: &SupportRule,
) -> Result<(Mesh, SupportSummary), RasterError> {
    let ComponentCoverage {
        component_of_face,
        pixels,
        views,
    } = component_coverage(mesh, cameras, rule)?;
    let best = pixels.iter().copied().max().unwrap_or(0);
    let mut faces = vec![0usize; pixels.len()];
    for &c in &component_of_face {
        faces[c as usize] += 1;
    }
    if best == 0 {
        let summary = SupportSummary {
            kept: pixels.len(),
            kept_faces: mesh.face_count(),
            ..SupportSummary::default()
        };
        return Ok((remove_unreferenced_vertices(mesh), summary));
    }
    let keep: Vec<bool> = pixels
        .iter()
        .zip(&views)
        .map(|(&p, &v)| p as f64 >= rule.min_share * best as f64 && v >= rule.min_views)
        .collect();
    let mut summary = SupportSummary::default();
    for (c, &k) in keep.iter().enumerate() {
        if k {
            summary.kept += 1;
            summary.kept_faces += faces[c];
        } else {
            summary.dropped += 1;
            summary.dropped_faces += faces[c];
            if faces[c] > summary.largest_dropped_faces {
                summary.largest_dropped_faces = faces[c];
                summary.largest_dropped_share = pixels[c] as f64 / best as f64;
                summary.largest_dropped_views = views[c];
            }
        }
    }
    let kept =
        remove_unreferenced_vertices(&filter_faces(mesh, |f| keep[component_of_face[f] as usize]));
    Ok((kept, summary))
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{DMat3, DVec3};

    /// An axis-aligned closed box.
    fn cube(centre: [f32; 3], half: f32, mesh: &mut Mesh) {
        let b = Mesh::cuboid(centre.map(|c| c - half), centre.map(|c| c + half));
        let base = mesh.positions.len() as u32;
        mesh.positions.extend(&b.positions);
        mesh.triangles
            .extend(b.triangles.iter().map(|t| t.map(|v| v + base)));
    }

    fn camera_at(centre: DVec3) -> Camera {
        camera_looking(centre, -centre)
    }

    fn camera_looking(centre: DVec3, forward: DVec3) -> Camera {
        let forward = forward.normalize();
        let right = forward.cross(DVec3::Z).normalize();
        let down = forward.cross(right);
        let r = DMat3::from_cols(right, down, forward).transpose();
        Camera::new("c", 64, 64, 60.0, 60.0, 32.0, 32.0, r, -(r * centre)).expect("camera")
    }

    #[test]
    fn keeps_every_visible_part_and_drops_hidden_shells_and_specks() {
        let mut mesh = Mesh::default();
        cube([-0.5, 0.0, 0.0], 0.3, &mut mesh); // part A
        cube([0.5, 0.0, 0.0], 0.2, &mut mesh); // part B, smaller but well seen
        cube([-0.5, 0.0, 0.0], 0.1, &mut mesh); // a shell hidden inside A
        cube([0.0, 0.0, 0.9], 0.004, &mut mesh); // a speck
        let cams: Vec<Camera> = (0..8)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / 8.0;
                camera_at(DVec3::new(3.0 * a.cos(), 3.0 * a.sin(), 0.8))
            })
            .collect();
        let refs: Vec<&Camera> = cams.iter().collect();
        let rule = SupportRule::default();
        let ComponentCoverage { pixels, views, .. } =
            component_coverage(&mesh, &refs, &rule).expect("raster");
        assert_eq!(pixels.len(), 4);
        assert_eq!(pixels[2], 0, "the inner shell is hidden");
        assert!(pixels[1] > 0 && views[1] >= 2);
        let (kept, summary) = supported_components(&mesh, &refs, &rule).expect("raster");
        assert_eq!(kept.face_count(), 24, "A and B, 12 faces each");
        assert_eq!((summary.kept, summary.kept_faces), (2, 24));
        assert_eq!((summary.dropped, summary.dropped_faces), (2, 24));
        // The shell and the speck have 12 faces each; the first of them (the shell) is named.
        assert_eq!(summary.largest_dropped_faces, 12);
        assert_eq!(summary.largest_dropped_share, 0.0);
        let (lo, hi) = kept.bounds().expect("bounds");
        assert!((lo[0] + 0.8).abs() < 1e-6 && (hi[0] - 0.7).abs() < 1e-6);
        assert!(hi[2] < 0.31, "the speck is gone");
        // The largest-component rule would have lost B.
        let largest = crate::cleanup::keep_largest_components(&mesh, 1);
        assert_eq!(largest.face_count(), 12);
    }

    #[test]
    fn a_mesh_no_view_sees_is_kept_whole() {
        let mut mesh = Mesh::default();
        cube([0.0, 0.0, 0.0], 0.3, &mut mesh);
        cube([5.0, 0.0, 0.0], 0.3, &mut mesh);
        // Looking away from both.
        let away = camera_looking(DVec3::new(-3.0, 0.0, 0.0), DVec3::new(-1.0, 0.0, 0.0));
        let kept =
            keep_supported_components(&mesh, &[&away], &SupportRule::default()).expect("raster");
        assert_eq!(kept.face_count(), 24);
    }
}
