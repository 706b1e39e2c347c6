//! Density control (ALGORITHM.md section 3, 3DGS + AbsGS as PGSR runs it): clone small surfels
//! and split large ones where the accumulated screen-space gradient is high, prune transparent
//! ones, reset opacities, trim surfels seen by too few views, and cap the count.

use crate::config::TrainConfig;
use crate::model::Model;
use scene::rng::Xoshiro256PlusPlus;
use splat::surfels::{inverse_sigmoid, sigmoid};
use splat::{Surfels, SH_COEFFS};

/// What one densification did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DensifyStats {
    pub cloned: usize,
    pub split: usize,
    pub pruned: usize,
}

fn max_scale(s: &[f32; 3]) -> f32 {
    s[0].max(s[1]).max(s[2]).exp()
}

/// Rotation matrix (columns are the local axes) of a quaternion (w, x, y, z), normalised.
pub fn rotation_matrix(q: [f32; 4]) -> [[f32; 3]; 3] {
    let n = (q.iter().map(|v| v * v).sum::<f32>()).sqrt().max(1e-12);
    let [w, x, y, z] = q.map(|v| v / n);
    // Columns.
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y + w * z),
            2.0 * (x * z - w * y),
        ],
        [
            2.0 * (x * y - w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z + w * x),
        ],
        [
            2.0 * (x * z + w * y),
            2.0 * (y * z - w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

fn copy_row(src: &Surfels, i: usize, dst: &mut Surfels) {
    let sh: &[[f32; 3]; SH_COEFFS] = src.sh[i * SH_COEFFS..(i + 1) * SH_COEFFS]
        .try_into()
        .unwrap_or(&[[0.0; 3]; SH_COEFFS]);
    dst.push(
        src.means[i],
        src.rotations[i],
        src.log_scales[i],
        src.opacity_logits[i],
        sh,
    );
}

/// Clone, split (gradient and AbsGS), prune by opacity, then reset the accumulators.
/// `extent` is the scene extent E.
pub fn densify_and_prune(
    model: &mut Model,
    config: &TrainConfig,
    extent: f64,
    rng: &mut Xoshiro256PlusPlus,
) -> DensifyStats {
    let n = model.count();
    let big = (config.percent_dense * extent) as f32;
    let thr = config.densify_grad_threshold as f32;
    let abs_thr = config.abs_grad_threshold as f32;
    let mean = |acc: &[f32], i: usize| {
        if model.denom[i] == 0 {
            0.0
        } else {
            acc[i] / model.denom[i] as f32
        }
    };
    let mut clone = Vec::new();
    let mut split = Vec::new();
    let mut abs_split: Vec<(f32, usize)> = Vec::new();
    for i in 0..n {
        let g = mean(&model.grad_accum, i);
        let large = max_scale(&model.surfels.log_scales[i]) > big;
        if g >= thr && !large {
            clone.push(i);
        } else if g >= thr && large {
            split.push(i);
        } else if abs_thr > 0.0 && large {
            let a = mean(&model.abs_grad_accum, i);
            if a >= abs_thr && f64::from(model.max_radii[i]) > config.abs_split_min_radius {
                abs_split.push((a, i));
            }
        }
    }
    // Strongest AbsGS candidates first, at most max_abs_splits.
    abs_split.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    abs_split.truncate(config.max_abs_splits);
    split.extend(abs_split.iter().map(|(_, i)| *i));
    split.sort_unstable();
    // The cap: every clone adds one surfel, every split one net (two replace one).
    let room = config.max_surfels.saturating_sub(n);
    if clone.len() + split.len() > room {
        let take_clone = clone.len().min(room);
        clone.truncate(take_clone);
        split.truncate(room - take_clone);
    }
    let mut new = Surfels::default();
    for &i in &clone {
        copy_row(&model.surfels, i, &mut new);
    }
    for &i in &split {
        let s = &model.surfels;
        let scale = s.log_scales[i].map(f32::exp);
        let r = rotation_matrix(s.rotations[i]);
        for _ in 0..2 {
            let local = [0, 1, 2].map(|k| rng.normal() as f32 * scale[k]);
            let mut mean = s.means[i];
            for (k, l) in local.iter().enumerate() {
                for (c, m) in mean.iter_mut().enumerate() {
                    *m += r[k][c] * l;
                }
            }
            copy_row(s, i, &mut new);
            let last = new.count() - 1;
            new.means[last] = mean;
            new.log_scales[last] = scale.map(|v| (v / 1.6).ln());
        }
    }
    model.append(&new);
    let mut keep = vec![true; model.count()];
    for &i in &split {
        keep[i] = false;
    }
    let min_opacity = config.opacity_cull as f32;
    let mut pruned = 0;
    for (i, k) in keep.iter_mut().enumerate() {
        if *k && sigmoid(model.surfels.opacity_logits[i]) < min_opacity {
            *k = false;
            pruned += 1;
        }
    }
    model.retain(&keep);
    model.reset_accumulators();
    DensifyStats {
        cloned: clone.len(),
        split: split.len(),
        pruned,
    }
}

/// 3DGS opacity reset: every opacity becomes at most 0.01, with fresh Adam moments.
pub fn reset_opacity(model: &mut Model) {
    let cap = inverse_sigmoid(0.01);
    for o in &mut model.surfels.opacity_logits {
        *o = o.min(cap);
    }
    model.opacity_moments.m.fill(0.0);
    model.opacity_moments.v.fill(0.0);
}

/// Multi-view trim: removes surfels observed (T > 0.5) in fewer than `min_views` of the views
/// whose per-surfel observe counts are given. Returns how many were removed.
pub fn trim_by_views(model: &mut Model, observe_per_view: &[Vec<u32>], min_views: u32) -> usize {
    let n = model.count();
    let mut views = vec![0u32; n];
    for obs in observe_per_view {
        for (v, o) in views.iter_mut().zip(obs) {
            *v += u32::from(*o > 0);
        }
    }
    let keep: Vec<bool> = views.iter().map(|v| *v >= min_views).collect();
    let removed = keep.iter().filter(|k| !**k).count();
    model.retain(&keep);
    removed
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model_with(scales: &[f32], opacities: &[f32]) -> Model {
        let mut s = Surfels::default();
        for (i, (&sc, &o)) in scales.iter().zip(opacities).enumerate() {
            s.push(
                [i as f32, 0.0, 0.0],
                [1.0, 0.0, 0.0, 0.0],
                [sc.ln(); 3],
                inverse_sigmoid(o),
                &[[0.1; 3]; SH_COEFFS],
            );
        }
        Model::new(s)
    }

    #[test]
    fn clone_split_prune_and_cap() {
        // E = 10, percent_dense 0.001 -> surfels larger than 0.01 split.
        let mut m = model_with(&[0.005, 0.5, 0.5, 0.5], &[0.5, 0.5, 0.5, 0.001]);
        m.grad_accum = vec![3e-4, 3e-4, 0.0, 0.0];
        m.abs_grad_accum = vec![0.0, 0.0, 1e-3, 0.0];
        m.denom = vec![1; 4];
        m.max_radii = vec![30.0; 4];
        let config = TrainConfig::default();
        let mut rng = Xoshiro256PlusPlus::new(3);
        let st = densify_and_prune(&mut m, &config, 10.0, &mut rng);
        // Surfel 0 cloned, 1 split (gradient), 2 split (AbsGS), 3 pruned (opacity).
        assert_eq!(
            st,
            DensifyStats {
                cloned: 1,
                split: 2,
                pruned: 1
            }
        );
        assert!(m.is_consistent());
        assert_eq!(m.count(), 1 + 1 + 4);
        // Split children have scales / 1.6 and stay near their parent.
        let children: Vec<usize> = (0..m.count())
            .filter(|&i| (m.surfels.log_scales[i][0].exp() - 0.5 / 1.6).abs() < 1e-6)
            .collect();
        assert_eq!(children.len(), 4);
        for &c in &children {
            let x = m.surfels.means[c][0];
            assert!((x - 1.0).abs() < 2.5 || (x - 2.0).abs() < 2.5);
        }
        assert!(m.grad_accum.iter().all(|g| *g == 0.0));
        // With a cap of 4 nothing can grow beyond it.
        let mut m = model_with(&[0.005; 4], &[0.5; 4]);
        m.grad_accum = vec![3e-4; 4];
        m.denom = vec![1; 4];
        let capped = TrainConfig {
            max_surfels: 6,
            ..TrainConfig::default()
        };
        densify_and_prune(&mut m, &capped, 10.0, &mut rng);
        assert_eq!(m.count(), 6);
    }

    #[test]
    fn opacity_reset_and_trim() {
        let mut m = model_with(&[0.1; 3], &[0.9, 0.005, 0.5]);
        m.opacity_moments.m.fill(1.0);
        reset_opacity(&mut m);
        assert!((sigmoid(m.surfels.opacity_logits[0]) - 0.01).abs() < 1e-6);
        assert!((sigmoid(m.surfels.opacity_logits[1]) - 0.005).abs() < 1e-6);
        assert!(m.opacity_moments.m.iter().all(|v| *v == 0.0));
        let removed = trim_by_views(&mut m, &[vec![1, 0, 3], vec![2, 0, 0], vec![0, 5, 0]], 2);
        assert_eq!(removed, 2);
        assert_eq!(m.count(), 1);
        assert_eq!(m.surfels.means[0][0], 0.0);
    }

    #[test]
    fn rotation_matrix_is_orthonormal() {
        let r = rotation_matrix([0.9, 0.1, -0.3, 0.2]);
        for a in 0..3 {
            for b in 0..3 {
                let d: f32 = (0..3).map(|k| r[a][k] * r[b][k]).sum();
                assert!((d - if a == b { 1.0 } else { 0.0 }).abs() < 1e-5);
            }
        }
    }
}
