//! The stage transition (ALGORITHM.md section 4): repair of the initial TSDF mesh and the
//! re-initialisation with one surfel per face, optionally keeping far warm-up surfels as
//! background (hybrid).
//!
//! Per face (degenerate faces dropped): centre = centroid, `n = normalize(e01 x e02)`,
//! `t1 = normalize(e01)`, `t2 = n x t1`, `R = [t1 t2 n]`; tangential scales
//! `clip(0.55 max_i |(v_i - c) . t|, 1e-4 E, 0.05 E)`, normal scale
//! `clip(0.12 min(su, sv), 0.5e-4 E, 0.05 E)`; colour DC from the mean vertex colour (0.5 grey
//! without colours), higher SH 0, opacity 0.1. The normal is the third axis, which is also the
//! smallest scale, so the surfel's normal is the (outward) face normal.
//!
//! Hybrid: warm-up surfels farther than `beta E` from the mesh (exact point-to-triangle distance)
//! with opacity at least 10x the cull threshold are background. `auto` keeps them when the mesh
//! covers (is within `beta E` of) less than `hybrid_coverage` of the opaque warm-up surfels: a
//! mesh that explains nearly every opaque surfel is an object scene, one that leaves many out is a
//! scene whose background the TSDF did not close.

use super::config::Hybrid;
use glam::{DVec3, Mat3, Quat, Vec3};
use mesh::holes::HoleReport;
use mesh::spatial::FaceIndex;
use mesh::Mesh;
use splat::surfels::{inverse_sigmoid, sigmoid, SH_C0};
use splat::{Surfels, SH_COEFFS};

/// Opacity of a re-initialised surfel.
pub const REINIT_OPACITY: f32 = 0.1;

/// Frame of one face: centroid, `[t1, t2, n]` and the half-extents along `t1`, `t2`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaceFrame {
    pub centroid: [f32; 3],
    pub axes: [[f32; 3]; 3],
    pub tangent_extent: [f32; 2],
}

/// The frame of triangle `(a, b, c)`, `None` when degenerate.
pub fn face_frame(a: [f32; 3], b: [f32; 3], c: [f32; 3]) -> Option<FaceFrame> {
    let (a, b, c) = (Vec3::from(a), Vec3::from(b), Vec3::from(c));
    let centroid = (a + b + c) / 3.0;
    let n = (b - a).cross(c - a).try_normalize()?;
    let t1 = (b - a).try_normalize()?;
    let t2 = n.cross(t1);
    let ext = |t: Vec3| {
        [a, b, c]
            .iter()
            .map(|v| (*v - centroid).dot(t).abs())
            .fold(0.0f32, f32::max)
    };
    Some(FaceFrame {
        centroid: centroid.to_array(),
        axes: [t1.to_array(), t2.to_array(), n.to_array()],
        tangent_extent: [ext(t1), ext(t2)],
    })
}

/// Quaternion (w, x, y, z) of the rotation with columns `axes`.
pub fn quaternion_of(axes: [[f32; 3]; 3]) -> [f32; 4] {
    let m = Mat3::from_cols(axes[0].into(), axes[1].into(), axes[2].into());
    let q = Quat::from_mat3(&m).normalize();
    [q.w, q.x, q.y, q.z]
}

/// Log-scales of a face surfel of frame `f` in a scene of extent `extent`.
pub fn face_log_scales(f: &FaceFrame, extent: f64) -> [f32; 3] {
    let e = extent as f32;
    let su = (0.55 * f.tangent_extent[0]).clamp(1e-4 * e, 0.05 * e);
    let sv = (0.55 * f.tangent_extent[1]).clamp(1e-4 * e, 0.05 * e);
    let sn = (0.12 * su.min(sv)).clamp(0.5e-4 * e, 0.05 * e);
    [su.ln(), sv.ln(), sn.ln()]
}

/// SH coefficients of a constant colour.
pub fn sh_of_colour(c: [f32; 3]) -> [[f32; 3]; SH_COEFFS] {
    let mut sh = [[0.0f32; 3]; SH_COEFFS];
    sh[0] = c.map(|v| (v - 0.5) / SH_C0);
    sh
}

/// One surfel per non-degenerate face of `mesh`.
pub fn surfels_from_mesh(mesh: &Mesh, extent: f64) -> Surfels {
    let mut s = Surfels::default();
    let logit = inverse_sigmoid(REINIT_OPACITY);
    for t in &mesh.triangles {
        let v = t.map(|i| mesh.positions[i as usize]);
        let Some(f) = face_frame(v[0], v[1], v[2]) else {
            continue;
        };
        let colour = mesh.colors.as_ref().map_or([0.5; 3], |c| {
            let sum = t.iter().fold([0.0f32; 3], |acc, &i| {
                let ci = c[i as usize];
                [acc[0] + ci[0], acc[1] + ci[1], acc[2] + ci[2]]
            });
            sum.map(|x| x / 3.0)
        });
        s.push(
            f.centroid,
            quaternion_of(f.axes),
            face_log_scales(&f, extent),
            logit,
            &sh_of_colour(colour),
        );
    }
    s
}

/// The optional repair of the initial mesh: merge vertices closer than `1e-5 E`, drop
/// degenerate faces and unused vertices, close holes of at most `max_hole_edges` edges.
pub fn repair(mesh: &Mesh, extent: f64, max_hole_edges: usize) -> (Mesh, HoleReport) {
    let merged = mesh::cleanup::merge_close_vertices(mesh, (1e-5 * extent) as f32);
    let m = mesh::cleanup::remove_degenerate_faces(&merged, 0.0);
    let m = mesh::cleanup::remove_unreferenced_vertices(&m);
    if max_hole_edges < 3 {
        return (m, HoleReport::default());
    }
    mesh::holes::close_small_holes(&m, max_hole_edges)
}

/// The hybrid decision and the background surfels it keeps.
#[derive(Clone, Debug, PartialEq)]
pub struct HybridChoice {
    /// Whether the background is kept.
    pub hybrid: bool,
    /// Opacity-weighted share of the opaque warm-up surfels within `beta E` of the mesh.
    pub coverage: f64,
    /// Per warm-up surfel: kept as background.
    pub background: Vec<bool>,
}

/// Which warm-up surfels are background (far from the mesh and opaque), and the decision.
pub fn choose_background(
    warm: &Surfels,
    index: &FaceIndex,
    mode: Hybrid,
    beta_extent: f64,
    min_opacity: f32,
    coverage_threshold: f64,
) -> HybridChoice {
    let far: Vec<bool> = index
        .nearest_faces(&warm.means, true)
        .iter()
        .map(|nf| nf.distance > beta_extent)
        .collect();
    let opaque: Vec<bool> = warm
        .opacity_logits
        .iter()
        .map(|&x| sigmoid(x) >= min_opacity)
        .collect();
    // Opacity-weighted, so faint floaters of a short warm-up do not decide.
    let (mut total, mut covered) = (0.0f64, 0.0f64);
    for ((&o, &f), &x) in opaque.iter().zip(&far).zip(&warm.opacity_logits) {
        if o {
            let a = f64::from(sigmoid(x));
            total += a;
            if !f {
                covered += a;
            }
        }
    }
    let coverage = if total > 0.0 { covered / total } else { 1.0 };
    let hybrid = match mode {
        Hybrid::On => true,
        Hybrid::Off => false,
        Hybrid::Auto => coverage < coverage_threshold,
    };
    let background = far
        .iter()
        .zip(&opaque)
        .map(|(&f, &o)| hybrid && f && o)
        .collect();
    HybridChoice {
        hybrid,
        coverage,
        background,
    }
}

/// At most `max` of `count` rows, drawn without replacement by `rng` (all when `count <= max`),
/// as a keep mask.
pub fn subsample(count: usize, max: usize, rng: &mut scene::rng::Xoshiro256PlusPlus) -> Vec<bool> {
    if count <= max {
        return vec![true; count];
    }
    let mut order: Vec<usize> = (0..count).collect();
    rng.shuffle(&mut order);
    let mut keep = vec![false; count];
    for &i in &order[..max] {
        keep[i] = true;
    }
    keep
}

/// Rows of `src` with `keep[i]`, as new surfels.
pub fn select(src: &Surfels, keep: &[bool]) -> Surfels {
    let mut s = Surfels::default();
    for (i, _) in keep.iter().enumerate().filter(|(_, &k)| k) {
        let mut sh = [[0.0f32; 3]; SH_COEFFS];
        sh.copy_from_slice(&src.sh[i * SH_COEFFS..(i + 1) * SH_COEFFS]);
        s.push(
            src.means[i],
            src.rotations[i],
            src.log_scales[i],
            src.opacity_logits[i],
            &sh,
        );
    }
    s
}

/// Outward-ness check of a closed mesh: mean of `n_face . (centroid - mesh centroid)`, positive
/// for outward faces of a star-shaped mesh (used in tests and logs).
pub fn mean_outwardness(mesh: &Mesh) -> f64 {
    let n = mesh.positions.len().max(1) as f64;
    let centre = mesh
        .positions
        .iter()
        .fold(DVec3::ZERO, |a, p| a + Vec3::from(*p).as_dvec3())
        / n;
    let mut sum = 0.0;
    for t in &mesh.triangles {
        let v = t.map(|i| Vec3::from(mesh.positions[i as usize]).as_dvec3());
        let nf = (v[1] - v[0]).cross(v[2] - v[0]);
        sum += nf
            .normalize_or_zero()
            .dot(((v[0] + v[1] + v[2]) / 3.0 - centre).normalize_or_zero());
    }
    sum / mesh.triangles.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn face_surfel_has_the_face_frame_and_clipped_scales() {
        let a = [0.0, 0.0, 0.0];
        let b = [0.1, 0.0, 0.0];
        let c = [0.0, 0.1, 0.0];
        let f = face_frame(a, b, c).expect("frame");
        assert_eq!(f.axes[2], [0.0, 0.0, 1.0]);
        let q = quaternion_of(f.axes);
        let r = crate::density::rotation_matrix(q);
        for (k, axis) in f.axes.iter().enumerate() {
            for d in 0..3 {
                assert!((r[k][d] - axis[d]).abs() < 1e-5, "axis {k}: {r:?}");
            }
        }
        let ls = face_log_scales(&f, 1.0);
        let s = ls.map(f32::exp);
        assert!((s[0] - 0.55 * 2.0 * 0.1 / 3.0).abs() < 1e-5, "{s:?}");
        assert!(s[2] < s[0].min(s[1]), "normal axis is the smallest");
        // Tiny faces are clipped to 1e-4 E.
        let tiny = face_frame(a, [1e-7, 0.0, 0.0], [0.0, 1e-7, 0.0]).expect("frame");
        let st = face_log_scales(&tiny, 2.0).map(f32::exp);
        assert!(
            (st[0] - 2e-4).abs() < 1e-8 && (st[2] - 1e-4).abs() < 1e-8,
            "{st:?}"
        );
        assert!(face_frame(a, b, [0.2, 0.0, 0.0]).is_none(), "degenerate");
        let m = Mesh {
            positions: vec![a, b, c, [0.2, 0.0, 0.0]],
            triangles: vec![[0, 1, 2], [0, 1, 3]],
            colors: Some(vec![[1.0, 0.0, 0.0]; 4]),
            ..Mesh::default()
        };
        let s = surfels_from_mesh(&m, 1.0);
        assert_eq!(s.count(), 1);
        assert!((s.sh[0][0] - 0.5 / SH_C0).abs() < 1e-5);
        assert!((sigmoid(s.opacity_logits[0]) - REINIT_OPACITY).abs() < 1e-6);
        let mut rng = scene::rng::Xoshiro256PlusPlus::new(1);
        let keep = subsample(10, 4, &mut rng);
        assert_eq!(keep.iter().filter(|&&k| k).count(), 4);
        assert_eq!(subsample(3, 4, &mut rng), vec![true; 3]);
    }
}
