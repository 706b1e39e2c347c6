//! Mesh-guided surfel evolution (ALGORITHM.md section 6), run every `geo_interval` iterations of
//! stage 2 against the current proxy mesh:
//! - correspondences: each surfel's nearest face (1-NN over face centroids as in the code, or the
//!   exact nearest face) and its distance `d_i`;
//! - densify: faces that are nobody's nearest face, visible in the current view, and whose
//!   nearest surfel is farther than `E / 500` get a surfel at the centroid with the face frame,
//!   and the colour, opacity and scales of that nearest surfel (the code's variant), within the
//!   surfel budget;
//! - prune (the paper's rule): surfels with `d_i > beta_p E` and opacity below `tau_prune`.

use super::reinit::{face_frame, quaternion_of};
use crate::model::Model;
use mesh::spatial::{nearest_points, FaceIndex, NearestFace};
use mesh::Mesh;
use splat::surfels::sigmoid;
use splat::{Surfels, SH_COEFFS};

/// Nearest face of every surfel (`None` for a mesh without faces).
pub fn correspondences(model: &Model, proxy: &Mesh, exact: bool) -> Option<Vec<NearestFace>> {
    let index = FaceIndex::new(proxy)?;
    Some(index.nearest_faces(&model.surfels.means, exact))
}

/// Surfels for the uncovered visible faces of `proxy` (see the module docs), at most `budget`.
pub fn densify_surfels(
    model: &Model,
    proxy: &Mesh,
    nearest: &[NearestFace],
    face_visible: &[bool],
    min_distance: f64,
    budget: usize,
) -> Surfels {
    let mut covered = vec![false; proxy.face_count()];
    for nf in nearest {
        if let Some(c) = covered.get_mut(nf.face as usize) {
            *c = true;
        }
    }
    let frames: Vec<(usize, super::reinit::FaceFrame)> = (0..proxy.face_count())
        .filter(|&f| !covered[f] && face_visible.get(f).copied().unwrap_or(false))
        .filter_map(|f| {
            let v = proxy.triangles[f].map(|i| proxy.positions[i as usize]);
            face_frame(v[0], v[1], v[2]).map(|fr| (f, fr))
        })
        .collect();
    let mut out = Surfels::default();
    let centroids: Vec<[f32; 3]> = frames.iter().map(|(_, fr)| fr.centroid).collect();
    let Some(nn) = nearest_points(&model.surfels.means, &centroids) else {
        return out;
    };
    let s = &model.surfels;
    for ((_, fr), &(j, d)) in frames.iter().zip(&nn) {
        if out.count() >= budget {
            break;
        }
        if d <= min_distance {
            continue;
        }
        let j = j as usize;
        let mut sh = [[0.0f32; 3]; SH_COEFFS];
        sh.copy_from_slice(&s.sh[j * SH_COEFFS..(j + 1) * SH_COEFFS]);
        // The face normal is the third axis: give it the smallest of the donor's scales.
        let mut ls = s.log_scales[j];
        ls.sort_by(|a, b| b.total_cmp(a));
        out.push(
            fr.centroid,
            quaternion_of(fr.axes),
            ls,
            s.opacity_logits[j],
            &sh,
        );
    }
    out
}

/// The paper's mesh-guided prune: `keep[i]` unless `d_i > max_distance` and opacity below
/// `max_opacity`.
pub fn prune_mask(
    model: &Model,
    nearest: &[NearestFace],
    max_distance: f64,
    max_opacity: f32,
) -> Vec<bool> {
    nearest
        .iter()
        .zip(&model.surfels.opacity_logits)
        .map(|(nf, &x)| !(nf.distance > max_distance && sigmoid(x) < max_opacity))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uncovered_visible_faces_get_surfels_and_far_faint_surfels_are_pruned() {
        // Two faces far apart; one surfel on face 0, one faint surfel far away.
        let proxy = Mesh {
            positions: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [10.0, 0.0, 0.0],
                [11.0, 0.0, 0.0],
                [10.0, 1.0, 0.0],
            ],
            triangles: vec![[0, 1, 2], [3, 4, 5]],
            ..Mesh::default()
        };
        let mut s = Surfels::default();
        let sh = [[0.1f32; 3]; SH_COEFFS];
        s.push(
            [0.3, 0.3, 0.0],
            [1.0, 0.0, 0.0, 0.0],
            [-1.0, -2.0, -5.0],
            2.0,
            &sh,
        );
        s.push(
            [5.0, 5.0, 5.0],
            [1.0, 0.0, 0.0, 0.0],
            [-1.0, -1.0, -5.0],
            -4.0,
            &sh,
        );
        let model = Model::new(s);
        let nearest = correspondences(&model, &proxy, true).expect("faces");
        assert_eq!(nearest[0].face, 0);
        let keep = prune_mask(&model, &nearest, 1.0, 0.1);
        assert_eq!(keep, vec![true, false]);
        // With only surfel 0's correspondence, face 1 is uncovered.
        let new = densify_surfels(&model, &proxy, &nearest[..1], &[true, true], 0.01, 10);
        assert_eq!(new.count(), 1);
        assert!((new.means[0][0] - 31.0 / 3.0).abs() < 1e-5);
        // The donor is the nearest surfel to the face (surfel 1): its scales, normal axis last.
        assert_eq!(new.log_scales[0], [-1.0, -1.0, -5.0]);
        assert_eq!(new.opacity_logits[0], -4.0);
        let none = densify_surfels(&model, &proxy, &nearest[..1], &[true, false], 0.01, 10);
        assert_eq!(none.count(), 0);
    }
}
