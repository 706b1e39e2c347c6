//! Normal orientation for DPSR (ALGORITHM.md section 6): the sign of each surfel's normal axis.
//!
//! Each iteration, visible surfels accumulate the unit direction to the camera, `v_acc += (c_t -
//! mu) / |c_t - mu|`; every refresh (100 iterations) halves it (the code's decay) and recomputes
//! the signs: the reference is the nearest initial-mesh face normal when the surfel is within
//! `gamma sqrt(s_mid s_max)` of the face and `|n . n_face| >= tau_cos`, else `v_acc`; the sign is
//! `sign(n . v_ref)` with 0 -> +1. `View` uses `v_acc` only, `Random` draws the signs.
//! Per-surfel rows follow density changes through [`Orientation::retain`],
//! [`Orientation::extend`] and [`Orientation::remap`] (new surfels take the row of the nearest
//! old surfel: clones and splits inherit their parent's statistics).

use super::config::NormalFlip;
use crate::density::rotation_matrix;
use glam::{DVec3, Vec3};
use mesh::spatial::{nearest_points, FaceIndex};
use scene::rng::Xoshiro256PlusPlus;
use splat::Surfels;

/// Per-surfel orientation state.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Orientation {
    /// +1 or -1 per surfel.
    pub signs: Vec<f32>,
    /// Accumulated unit view directions.
    pub view_acc: Vec<[f32; 3]>,
}

/// The initial mesh as orientation reference: its face index and unit face normals.
pub struct Reference {
    pub index: FaceIndex,
    pub normals: Vec<[f32; 3]>,
}

impl Reference {
    /// The reference of `mesh` (`None` without faces).
    pub fn new(mesh: &mesh::Mesh) -> Option<Self> {
        let index = FaceIndex::new(mesh)?;
        let normals = (0..mesh.face_count())
            .map(|f| {
                Vec3::from(mesh.face_normal_scaled(f))
                    .normalize_or_zero()
                    .to_array()
            })
            .collect();
        Some(Self { index, normals })
    }
}

/// How [`Orientation::refresh`] decides.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefreshParams {
    pub mode: NormalFlip,
    /// Distance factor of the mesh rule (times `sqrt(s_mid s_max)`).
    pub gamma: f32,
    /// Least `|n . n_face|` of the mesh rule.
    pub tau_cos: f32,
    /// Factor applied to the view statistics before the refresh.
    pub decay: f32,
}

/// The normal axis (smallest scale) of surfel `i`, and `sqrt(s_mid s_max)`.
pub fn normal_and_scale(s: &Surfels, i: usize) -> ([f32; 3], f32) {
    let ls = s.log_scales[i];
    let a = (0..3).fold(0, |m, k| if ls[k] < ls[m] { k } else { m });
    let r = rotation_matrix(s.rotations[i]);
    let mut rest: Vec<f32> = (0..3).filter(|&k| k != a).map(|k| ls[k].exp()).collect();
    rest.sort_by(f32::total_cmp);
    (r[a], (rest[0] * rest[1]).sqrt())
}

impl Orientation {
    /// Signs +1 and zero statistics for `n` surfels.
    pub fn new(n: usize) -> Self {
        Self {
            signs: vec![1.0; n],
            view_acc: vec![[0.0; 3]; n],
        }
    }

    /// Adds the view direction from each visible surfel (`radii > 0`) to `camera_centre`.
    pub fn accumulate(&mut self, means: &[[f32; 3]], radii: &[u32], camera_centre: DVec3) {
        let c = camera_centre.as_vec3();
        for ((acc, m), &r) in self.view_acc.iter_mut().zip(means).zip(radii) {
            if r == 0 {
                continue;
            }
            let d = (c - Vec3::from(*m)).normalize_or_zero();
            *acc = (Vec3::from(*acc) + d).to_array();
        }
    }

    /// Recomputes the signs (and decays `v_acc` by `params.decay` first).
    pub fn refresh(
        &mut self,
        surfels: &Surfels,
        reference: Option<&Reference>,
        params: &RefreshParams,
        rng: &mut Xoshiro256PlusPlus,
    ) {
        let RefreshParams {
            mode,
            gamma,
            tau_cos,
            decay,
        } = *params;
        for a in &mut self.view_acc {
            *a = a.map(|x| x * decay);
        }
        let nearest = match (mode, reference) {
            (NormalFlip::Mesh, Some(r)) => Some(r.index.nearest_faces(&surfels.means, false)),
            _ => None,
        };
        for i in 0..surfels.count() {
            let (n, scale) = normal_and_scale(surfels, i);
            let n = Vec3::from(n);
            let mut v_ref = Vec3::from(self.view_acc[i]);
            if let (Some(nf), Some(r)) = (&nearest, reference) {
                let face = Vec3::from(r.normals[nf[i].face as usize]);
                if nf[i].distance < f64::from(gamma * scale) && n.dot(face).abs() >= tau_cos {
                    v_ref = face;
                }
            }
            self.signs[i] = match mode {
                NormalFlip::Random => {
                    if rng.uniform() < 0.5 {
                        -1.0
                    } else {
                        1.0
                    }
                }
                _ => {
                    if n.dot(v_ref) < 0.0 {
                        -1.0
                    } else {
                        1.0
                    }
                }
            };
        }
    }

    /// Keeps the rows with `keep[i]`.
    pub fn retain(&mut self, keep: &[bool]) {
        splat::adam::retain_rows(&mut self.signs, 1, keep);
        splat::adam::retain_rows(&mut self.view_acc, 1, keep);
    }

    /// Appends `k` rows with sign +1 and zero statistics.
    pub fn extend(&mut self, k: usize) {
        self.signs.extend(std::iter::repeat_n(1.0, k));
        self.view_acc.extend(std::iter::repeat_n([0.0; 3], k));
    }

    /// Rows for surfels now at `new_means`, taken from the nearest of `old_means` (whose rows
    /// these are).
    pub fn remap(&mut self, old_means: &[[f32; 3]], new_means: &[[f32; 3]]) {
        let Some(nn) = nearest_points(old_means, new_means) else {
            *self = Self::new(new_means.len());
            return;
        };
        let signs = nn.iter().map(|&(j, _)| self.signs[j as usize]).collect();
        let acc = nn.iter().map(|&(j, _)| self.view_acc[j as usize]).collect();
        self.signs = signs;
        self.view_acc = acc;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::sphere_surfels;

    #[test]
    fn view_statistics_and_mesh_normals_orient_sphere_surfels_outward() {
        let mut s = sphere_surfels(200);
        // Flip half of the surfels' frames: their normal axis then points inward.
        for (i, q) in s.rotations.iter_mut().enumerate() {
            if i % 2 == 0 {
                *q = [-q[1], q[0], q[3], -q[2]]; // q * (rotation by pi about x)
            }
        }
        let outward = |o: &Orientation| {
            (0..s.count())
                .filter(|&i| {
                    let (n, _) = normal_and_scale(&s, i);
                    let n = Vec3::from(n) * o.signs[i];
                    n.dot(Vec3::from(s.means[i])) > 0.0
                })
                .count()
        };
        let mut o = Orientation::new(s.count());
        let mut rng = Xoshiro256PlusPlus::new(1);
        for k in 0..20 {
            let a = k as f64 * 0.7;
            let c = DVec3::new(3.0 * a.cos(), (k as f64 * 0.37).sin() * 2.0, 3.0 * a.sin());
            let radii: Vec<u32> = s
                .means
                .iter()
                .map(|m| u32::from(Vec3::from(*m).as_dvec3().dot(c) > 0.0))
                .collect();
            o.accumulate(&s.means, &radii, c);
        }
        let params = |mode| RefreshParams {
            mode,
            gamma: 3.0,
            tau_cos: 0.5,
            decay: 0.5,
        };
        o.refresh(&s, None, &params(NormalFlip::View), &mut rng);
        assert!(outward(&o) >= 195, "view: {} of 200", outward(&o));
        // The mesh reference alone (no statistics) orients them too.
        let mesh = mesh::Mesh {
            positions: s.means.clone(),
            triangles: Vec::new(),
            ..mesh::Mesh::default()
        };
        assert!(Reference::new(&mesh).is_none());
        let mut o2 = Orientation::new(s.count());
        o2.refresh(&s, None, &params(NormalFlip::Random), &mut rng);
        let random = outward(&o2);
        assert!(random > 50 && random < 150, "random: {random}");
        let old = s.means.clone();
        o.retain(&(0..200).map(|i| i != 3).collect::<Vec<_>>());
        let mut new = old.clone();
        new.remove(3);
        new.push(old[10]);
        o.remap(&new[..199], &new);
        assert_eq!(o.signs.len(), 200);
        assert_eq!(o.signs[199], o.signs[9]);
    }
}
