//! The mesh losses of stage 2 (ALGORITHM.md section 2) between the surfel render and the proxy
//! mesh rendered in the same view, with gradients for both sides, as plain kernels over per-pixel
//! buffers, generic over the float type (f32 in training, f64 in the finite-difference tests).
//! Here, below the trainer and the wgpu kernels, so that the CPU step and the device's twin
//! (`gpu::mesh_loss`) share the form ([`MeshDepthLoss`]) and the value type they report.
//!
//! On pixels where both depths are positive (the mesh covers the pixel and the surfels have a
//! depth there):
//! - depth, code form: `L_MD = sum log(1 + |D_m - D_s| / E) / max(count, 1)`;
//!   paper form: `L_MD = sum |log D_s - log D_m| / max(count, 1)`;
//! - normal: `L_MN = sum (1 - |<n_m, n_s / |n_s|>|) / max(count, 1)` in camera space. The blended
//!   surfel normal is normalised first (its length is the accumulated alpha, which the normal
//!   term should not push), the mesh normal is the unit face normal of the rasteriser.
//!
//! `|x|` has derivative `sign(x)` with `sign(0) = 0`.

use num_traits::Float;
use serde::{Deserialize, Serialize};

/// The mesh depth loss form (ALGORITHM.md section 2). Written and read by its kebab-case name
/// (`code`, `paper`: [`MeshDepthLoss::NAMES`]), in configurations and on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MeshDepthLoss {
    /// The authors' code: `log(1 + |D_mesh - D_surfel| / E)`.
    Code,
    /// The paper: `|log D_surfel - log D_mesh|`.
    Paper,
}

impl MeshDepthLoss {
    /// Every form with its name and a one-line description, in declaration order.
    pub const NAMES: [(MeshDepthLoss, &'static str, &'static str); 2] = [
        (
            MeshDepthLoss::Code,
            "code",
            "the authors' code: log(1 + |D_mesh - D_surfel| / E)",
        ),
        (
            MeshDepthLoss::Paper,
            "paper",
            "the paper: |log D_surfel - log D_mesh|",
        ),
    ];

    /// The form's name.
    pub fn name(self) -> &'static str {
        Self::NAMES
            .iter()
            .find(|(f, _, _)| *f == self)
            .map_or("", |(_, n, _)| n)
    }
}

impl std::fmt::Display for MeshDepthLoss {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is no [`MeshDepthLoss`].
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("unknown mesh depth loss {0:?} (expected code or paper)")]
pub struct UnknownMeshDepthLoss(pub String);

impl std::str::FromStr for MeshDepthLoss {
    type Err = UnknownMeshDepthLoss;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::NAMES
            .iter()
            .find(|(_, n, _)| *n == s)
            .map(|(f, _, _)| *f)
            .ok_or_else(|| UnknownMeshDepthLoss(s.to_string()))
    }
}

/// Per-pixel inputs of the mesh losses (row-major, one entry per pixel).
#[derive(Clone, Copy, Debug)]
pub struct MeshLossInputs<'a, T> {
    pub surfel_depth: &'a [T],
    /// Blended camera-space surfel normal, 3 per pixel.
    pub surfel_normal: &'a [T],
    pub mesh_depth: &'a [T],
    pub mesh_normal: &'a [[T; 3]],
    /// Scene extent E (code form).
    pub extent: T,
    pub form: MeshDepthLoss,
}

/// Values of the two losses and the number of pixels they are averaged over.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MeshLossValues {
    pub depth: f64,
    pub normal: f64,
    pub count: usize,
}

/// Gradient buffers of [`mesh_losses`]; each is overwritten (resized to the pixel count).
#[derive(Clone, Debug, Default)]
pub struct MeshLossGrads<T> {
    pub surfel_depth: Vec<T>,
    pub surfel_normal: Vec<T>,
    pub mesh_depth: Vec<T>,
    pub mesh_normal: Vec<[T; 3]>,
}

fn sign<T: Float>(x: T) -> T {
    if x > T::zero() {
        T::one()
    } else if x < T::zero() {
        -T::one()
    } else {
        T::zero()
    }
}

/// Both mesh losses with weights `w_depth`, `w_normal`; fills `grads` with the gradients of
/// `w_depth L_MD + w_normal L_MN` and returns the unweighted values.
pub fn mesh_losses<T: Float>(
    inputs: &MeshLossInputs<'_, T>,
    w_depth: T,
    w_normal: T,
    grads: &mut MeshLossGrads<T>,
) -> MeshLossValues {
    let n = inputs.surfel_depth.len();
    let reset = |v: &mut Vec<T>, len: usize| {
        v.clear();
        v.resize(len, T::zero());
    };
    reset(&mut grads.surfel_depth, n);
    reset(&mut grads.surfel_normal, 3 * n);
    reset(&mut grads.mesh_depth, n);
    grads.mesh_normal.clear();
    grads.mesh_normal.resize(n, [T::zero(); 3]);
    let valid = |k: usize| inputs.surfel_depth[k] > T::zero() && inputs.mesh_depth[k] > T::zero();
    let count = (0..n).filter(|&k| valid(k)).count();
    if count == 0 {
        return MeshLossValues::default();
    }
    let inv = T::one() / T::from(count).unwrap_or_else(T::one);
    let (mut ld, mut ln) = (T::zero(), T::zero());
    for k in (0..n).filter(|&k| valid(k)) {
        let (ds, dm) = (inputs.surfel_depth[k], inputs.mesh_depth[k]);
        match inputs.form {
            MeshDepthLoss::Code => {
                let d = dm - ds;
                ld = ld + (d.abs() / inputs.extent).ln_1p();
                let g = w_depth * inv * sign(d) / (inputs.extent + d.abs());
                grads.mesh_depth[k] = g;
                grads.surfel_depth[k] = -g;
            }
            MeshDepthLoss::Paper => {
                let d = ds.ln() - dm.ln();
                ld = ld + d.abs();
                let g = w_depth * inv * sign(d);
                grads.surfel_depth[k] = g / ds;
                grads.mesh_depth[k] = -g / dm;
            }
        }
        let ns = [0, 1, 2].map(|a| inputs.surfel_normal[3 * k + a]);
        let len = (ns[0] * ns[0] + ns[1] * ns[1] + ns[2] * ns[2]).sqrt();
        if len <= T::zero() || !len.is_finite() {
            continue;
        }
        let u = ns.map(|x| x / len);
        let m = inputs.mesh_normal[k];
        let dot = m[0] * u[0] + m[1] * u[1] + m[2] * u[2];
        ln = ln + T::one() - dot.abs();
        // d(1 - s m.u)/dm = -s u; d/dn_s = -s (m - (m.u) u) / |n_s|.
        let s = w_normal * inv * sign(dot);
        for a in 0..3 {
            grads.mesh_normal[k][a] = -s * u[a];
            grads.surfel_normal[3 * k + a] = -s * (m[a] - dot * u[a]) / len;
        }
    }
    let f = |x: T| (x * inv).to_f64().unwrap_or(f64::NAN);
    MeshLossValues {
        depth: f(ld),
        normal: f(ln),
        count,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use scene::rng::Xoshiro256PlusPlus;

    #[test]
    fn depth_forms_parse_their_names_and_reject_others() {
        for (form, name, _) in MeshDepthLoss::NAMES {
            assert_eq!(form.to_string(), name);
            assert_eq!(name.parse::<MeshDepthLoss>(), Ok(form));
        }
        assert_eq!(
            "Paper".parse::<MeshDepthLoss>(),
            Err(UnknownMeshDepthLoss("Paper".into()))
        );
    }

    fn total(i: &MeshLossInputs<'_, f64>, wd: f64, wn: f64) -> f64 {
        let v = mesh_losses(i, wd, wn, &mut MeshLossGrads::default());
        wd * v.depth + wn * v.normal
    }

    #[test]
    fn gradients_match_finite_differences_for_both_forms() {
        let mut rng = Xoshiro256PlusPlus::new(3);
        let n = 40;
        let mut u = || rng.uniform();
        let mut ds: Vec<f64> = (0..n).map(|_| 1.0 + u()).collect();
        ds[3] = 0.0; // not covered by surfels
        let ns: Vec<f64> = (0..3 * n).map(|_| u() - 0.5).collect();
        let mut dm: Vec<f64> = (0..n).map(|_| 1.0 + u()).collect();
        dm[5] = 0.0; // off the mesh
        let nm: Vec<[f64; 3]> = (0..n)
            .map(|_| {
                let v = [u() - 0.5, u() - 0.5, u() - 0.5];
                let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                v.map(|x| x / l)
            })
            .collect();
        for form in [MeshDepthLoss::Code, MeshDepthLoss::Paper] {
            let inputs = MeshLossInputs {
                surfel_depth: &ds,
                surfel_normal: &ns,
                mesh_depth: &dm,
                mesh_normal: &nm,
                extent: 2.5,
                form,
            };
            let mut g = MeshLossGrads::default();
            let v = mesh_losses(&inputs, 0.7, 0.3, &mut g);
            assert_eq!(v.count, n - 2);
            let h = 1e-6;
            let close = |fd: f64, an: f64, what: &str| {
                assert!((fd - an).abs() < 1e-6, "{form:?} {what}: fd {fd} vs {an}");
            };
            for k in [0, 3, 5, 11, 27] {
                let (mut p, mut m) = (ds.clone(), ds.clone());
                p[k] += h;
                m[k] -= h;
                let fd = (total(
                    &MeshLossInputs {
                        surfel_depth: &p,
                        ..inputs
                    },
                    0.7,
                    0.3,
                ) - total(
                    &MeshLossInputs {
                        surfel_depth: &m,
                        ..inputs
                    },
                    0.7,
                    0.3,
                )) / (2.0 * h);
                if k != 3 {
                    close(fd, g.surfel_depth[k], "surfel depth");
                }
                let (mut p, mut m) = (dm.clone(), dm.clone());
                p[k] += h;
                m[k] -= h;
                let fd = (total(
                    &MeshLossInputs {
                        mesh_depth: &p,
                        ..inputs
                    },
                    0.7,
                    0.3,
                ) - total(
                    &MeshLossInputs {
                        mesh_depth: &m,
                        ..inputs
                    },
                    0.7,
                    0.3,
                )) / (2.0 * h);
                if k != 5 {
                    close(fd, g.mesh_depth[k], "mesh depth");
                }
                for a in 0..3 {
                    let (mut p, mut m) = (ns.clone(), ns.clone());
                    p[3 * k + a] += h;
                    m[3 * k + a] -= h;
                    let fd = (total(
                        &MeshLossInputs {
                            surfel_normal: &p,
                            ..inputs
                        },
                        0.7,
                        0.3,
                    ) - total(
                        &MeshLossInputs {
                            surfel_normal: &m,
                            ..inputs
                        },
                        0.7,
                        0.3,
                    )) / (2.0 * h);
                    close(fd, g.surfel_normal[3 * k + a], "surfel normal");
                    let (mut p, mut m) = (nm.clone(), nm.clone());
                    p[k][a] += h;
                    m[k][a] -= h;
                    let fd = (total(
                        &MeshLossInputs {
                            mesh_normal: &p,
                            ..inputs
                        },
                        0.7,
                        0.3,
                    ) - total(
                        &MeshLossInputs {
                            mesh_normal: &m,
                            ..inputs
                        },
                        0.7,
                        0.3,
                    )) / (2.0 * h);
                    close(fd, g.mesh_normal[k][a], "mesh normal");
                }
            }
        }
    }
}
