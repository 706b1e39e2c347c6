//! Camera rigs of the synthesiser: where the views sit around the normalised object (the unit
//! sphere), all looking at the origin with world +z up.
//!
//! - `sphere`: a Fibonacci lattice of the whole sphere (every elevation, the default);
//! - `hemisphere`: NeRF-synthetic-like, the lattice restricted to the upper hemisphere above a
//!   small elevation, so no view looks from below the ground, at radius 4;
//! - `dtu`: DTU-like, 49 views in a frontal spherical cap (half-angle 30 degrees) centred 30
//!   degrees above the horizon on the -y side, at 2.75 radii.
//!
//! The restricted lattices keep the Fibonacci construction (equal-area steps in the cosine of the
//! angle from the cap's axis, golden-angle turns about it) so coverage stays even. Test views use
//! the same rig on a lattice turned about the axis by a seed-dependent angle. The defaults give
//! every training view a neighbour under PGSR's rule (centres closer than 1.5, directions within
//! 30 degrees), which its multi-view loss needs; see the tests.

use super::SynthOptions;
use crate::error::EvalError;
use glam::{DMat3, DVec3};
use scene::rng::SplitMix64;
use scene::Camera;

/// Names accepted by [`Rig::from_name`].
pub const RIG_NAMES: [&str; 3] = ["sphere", "hemisphere", "dtu"];
/// Default lowest elevation of the hemisphere rig, degrees above the horizon.
pub const HEMISPHERE_MIN_ELEVATION_DEG: f64 = 10.0;
/// Default elevation of the dtu rig's cap centre, degrees above the horizon.
pub const DTU_CAP_ELEVATION_DEG: f64 = 30.0;
/// Default angular radius of the dtu rig's cap, degrees (60 degrees across).
pub const DTU_CAP_HALF_ANGLE_DEG: f64 = 30.0;

/// Where the cameras are.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Rig {
    /// All around the object.
    #[default]
    Sphere,
    /// Upper hemisphere, every camera at least `min_elevation_deg` above the horizon.
    Hemisphere { min_elevation_deg: f64 },
    /// A cap of angular radius `cap_half_angle_deg` around the direction `cap_elevation_deg`
    /// above the horizon towards -y.
    Dtu {
        cap_elevation_deg: f64,
        cap_half_angle_deg: f64,
    },
}

/// Optional rig parameters as a user gives them; each belongs to one rig.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RigParams {
    pub min_elevation_deg: Option<f64>,
    pub cap_elevation_deg: Option<f64>,
    pub cap_half_angle_deg: Option<f64>,
}

fn rig_error(reason: String) -> EvalError {
    EvalError::BadInput {
        what: "synth rig".to_string(),
        reason,
    }
}

impl Rig {
    /// The rig called `name` with `params` (defaults where absent). A parameter of another rig
    /// is an error rather than silently ignored: the user expected it to change something.
    pub fn from_name(name: &str, params: RigParams) -> Result<Self, EvalError> {
        let rig = match name {
            "sphere" => Self::Sphere,
            "hemisphere" => Self::Hemisphere {
                min_elevation_deg: params
                    .min_elevation_deg
                    .unwrap_or(HEMISPHERE_MIN_ELEVATION_DEG),
            },
            "dtu" => Self::Dtu {
                cap_elevation_deg: params.cap_elevation_deg.unwrap_or(DTU_CAP_ELEVATION_DEG),
                cap_half_angle_deg: params.cap_half_angle_deg.unwrap_or(DTU_CAP_HALF_ANGLE_DEG),
            },
            _ => {
                return Err(rig_error(format!(
                    "unknown rig '{name}' (known: {})",
                    RIG_NAMES.join(", ")
                )))
            }
        };
        let stray = [
            (
                params.min_elevation_deg,
                "a minimum elevation",
                "hemisphere",
            ),
            (params.cap_elevation_deg, "a cap elevation", "dtu"),
            (params.cap_half_angle_deg, "a cap half-angle", "dtu"),
        ]
        .into_iter()
        .find(|&(value, _, owner)| value.is_some() && owner != name);
        if let Some((_, what, owner)) = stray {
            return Err(rig_error(format!(
                "{what} applies to the {owner} rig only, not to the {name} rig"
            )));
        }
        rig.validate()?;
        Ok(rig)
    }

    /// The rig's name as in [`RIG_NAMES`].
    pub fn name(&self) -> &'static str {
        match self {
            Self::Sphere => "sphere",
            Self::Hemisphere { .. } => "hemisphere",
            Self::Dtu { .. } => "dtu",
        }
    }

    /// Training views when the user gives no count: DTU scans have 49 positions.
    pub fn default_views(&self) -> usize {
        match self {
            Self::Sphere | Self::Hemisphere { .. } => 100,
            Self::Dtu { .. } => 49,
        }
    }

    /// Field of view (degrees) that fits the unit sphere at the default radius: 40 degrees at
    /// radius 4 leaves a margin; at DTU's 2.75 the sphere needs 42.6, so 50.
    pub fn default_fov_deg(&self) -> f64 {
        match self {
            Self::Sphere | Self::Hemisphere { .. } => 40.0,
            Self::Dtu { .. } => 50.0,
        }
    }

    /// Camera distance when the user gives none; the sphere rig fills ~80% of the view.
    pub fn default_radius(&self, fov_deg: f64) -> f64 {
        match self {
            Self::Sphere => 1.25 / (0.5 * fov_deg.to_radians()).sin(),
            Self::Hemisphere { .. } => 4.0,
            Self::Dtu { .. } => 2.75,
        }
    }

    /// Checks the angles: the hemisphere's floor in [0, 80) degrees (above that the views bunch
    /// at the pole), the dtu cap centre in [0, 90] and its half-angle in (0, 90].
    pub fn validate(&self) -> Result<(), EvalError> {
        match *self {
            Self::Sphere => Ok(()),
            Self::Hemisphere { min_elevation_deg } => {
                if (0.0..80.0).contains(&min_elevation_deg) {
                    Ok(())
                } else {
                    Err(rig_error(format!(
                        "the hemisphere's minimum elevation {min_elevation_deg} deg must be in \
                         [0, 80)"
                    )))
                }
            }
            Self::Dtu {
                cap_elevation_deg,
                cap_half_angle_deg,
            } => {
                if !(0.0..=90.0).contains(&cap_elevation_deg) {
                    Err(rig_error(format!(
                        "the dtu cap elevation {cap_elevation_deg} deg must be in [0, 90]"
                    )))
                } else if !(cap_half_angle_deg > 0.0 && cap_half_angle_deg <= 90.0) {
                    Err(rig_error(format!(
                        "the dtu cap half-angle {cap_half_angle_deg} deg must be in (0, 90]"
                    )))
                } else {
                    Ok(())
                }
            }
        }
    }

    /// `n` unit directions from the origin towards the cameras, on the rig's lattice turned by
    /// `phase` radians about its axis.
    pub fn directions(&self, n: usize, phase: f64) -> Vec<DVec3> {
        match *self {
            Self::Sphere => fibonacci_sphere(n, phase),
            Self::Hemisphere { min_elevation_deg } => {
                fibonacci_cap(n, phase, DVec3::Z, (90.0 - min_elevation_deg).to_radians())
            }
            Self::Dtu {
                cap_elevation_deg,
                cap_half_angle_deg,
            } => fibonacci_cap(
                n,
                phase,
                dtu_axis(cap_elevation_deg),
                cap_half_angle_deg.to_radians(),
            ),
        }
    }
}

/// The dtu cap's centre direction: `elevation_deg` above the horizon, towards -y.
pub fn dtu_axis(elevation_deg: f64) -> DVec3 {
    let e = elevation_deg.to_radians();
    DVec3::new(0.0, -e.cos(), e.sin())
}

/// `n` directions on a Fibonacci lattice of the sphere, rotated about z by `phase` radians.
pub fn fibonacci_sphere(n: usize, phase: f64) -> Vec<DVec3> {
    let golden = std::f64::consts::PI * (3.0 - 5.0f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - (2.0 * i as f64 + 1.0) / n as f64;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let a = golden * i as f64 + phase;
            DVec3::new(r * a.cos(), r * a.sin(), z)
        })
        .collect()
}

/// `n` directions on a Fibonacci lattice of the spherical cap of angular radius `half_angle`
/// (radians) around the unit `axis`, turned about it by `phase` radians. Every direction lies
/// strictly inside the cap: the lattice's rings sit at the centres of equal-area bands.
pub fn fibonacci_cap(n: usize, phase: f64, axis: DVec3, half_angle: f64) -> Vec<DVec3> {
    let golden = std::f64::consts::PI * (3.0 - 5.0f64.sqrt());
    let band = 1.0 - half_angle.cos();
    let across = DVec3::Z.cross(axis);
    let e1 = if across.length() > 1e-9 {
        across.normalize()
    } else {
        DVec3::X
    };
    let e2 = axis.cross(e1);
    (0..n)
        .map(|i| {
            let z = 1.0 - band * (2.0 * i as f64 + 1.0) / (2.0 * n as f64);
            let r = (1.0 - z * z).max(0.0).sqrt();
            let a = golden * i as f64 + phase;
            e1 * (r * a.cos()) + e2 * (r * a.sin()) + axis * z
        })
        .collect()
}

/// A pinhole camera at `centre` looking at the origin, world +z up (x right, y down, z forward).
pub fn look_at_origin(
    name: String,
    centre: DVec3,
    resolution: u32,
    fov_deg: f64,
) -> Result<Camera, EvalError> {
    let forward = (-centre).normalize();
    let up = if forward.cross(DVec3::Z).length() > 1e-6 {
        DVec3::Z
    } else {
        DVec3::Y
    };
    let right = forward.cross(up).normalize();
    let down = forward.cross(right);
    let rotation = DMat3::from_cols(right, down, forward).transpose();
    let f = 0.5 * f64::from(resolution) / (0.5 * fov_deg.to_radians()).tan();
    let c = 0.5 * f64::from(resolution);
    Camera::new(
        name,
        resolution,
        resolution,
        f,
        f,
        c,
        c,
        rotation,
        -(rotation * centre),
    )
    .map_err(|e| EvalError::BadInput {
        what: "synth cameras".to_string(),
        reason: e.to_string(),
    })
}

/// The training and test cameras of `options`, named `r_N` per split.
pub fn synth_cameras(options: &SynthOptions) -> Result<(Vec<Camera>, Vec<Camera>), EvalError> {
    let radius = options.camera_radius();
    let phase = SplitMix64::new(options.seed).next_f64() * std::f64::consts::TAU;
    let make = |n: usize, phase: f64| -> Result<Vec<Camera>, EvalError> {
        options
            .rig
            .directions(n, phase)
            .into_iter()
            .enumerate()
            .map(|(i, d)| {
                look_at_origin(
                    format!("r_{i}"),
                    d * radius,
                    options.resolution,
                    options.fov_deg,
                )
            })
            .collect()
    };
    Ok((
        make(options.train_views, 0.0)?,
        make(options.test_views, phase)?,
    ))
}

/// How many of `cameras` have no neighbour under PGSR's default rule (its multi-view loss skips
/// those views).
pub fn views_without_neighbours(cameras: &[Camera]) -> usize {
    scene::neighbours(cameras, &scene::NeighbourParams::default())
        .iter()
        .filter(|n| n.is_empty())
        .count()
}

/// Checks that the unit sphere fits in a square view of `fov_deg` from `radius`: its tangent
/// cone's half-angle asin(1 / radius) is at most half the field of view.
pub fn check_fit(radius: f64, fov_deg: f64) -> Result<(), EvalError> {
    let needed = 2.0 * (1.0 / radius).asin().to_degrees();
    if needed <= fov_deg {
        return Ok(());
    }
    Err(EvalError::BadInput {
        what: "synth".to_string(),
        reason: format!(
            "at camera radius {radius} the unit sphere needs a field of view of at least \
             {needed:.1} deg, got {fov_deg} (raise --fov or --radius)"
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig(name: &str) -> Rig {
        Rig::from_name(name, RigParams::default()).expect("known rig")
    }

    fn options_for(rig: Rig) -> SynthOptions {
        SynthOptions {
            rig,
            train_views: rig.default_views(),
            test_views: 20,
            fov_deg: rig.default_fov_deg(),
            resolution: 32,
            ..SynthOptions::default()
        }
    }

    #[test]
    fn every_rig_gives_every_training_view_a_pgsr_neighbour_at_its_default_count() {
        for name in RIG_NAMES {
            let (train, _) = synth_cameras(&options_for(rig(name))).expect("cameras");
            assert_eq!(train.len(), rig(name).default_views());
            let n = scene::neighbours(&train, &scene::NeighbourParams::default());
            let lonely: Vec<usize> = (0..n.len()).filter(|&i| n[i].is_empty()).collect();
            assert!(
                lonely.is_empty(),
                "{name}: views without neighbours {lonely:?}"
            );
            assert_eq!(views_without_neighbours(&train), 0);
        }
    }

    #[test]
    fn hemisphere_cameras_are_above_the_horizon_and_at_radius_4() {
        let options = options_for(rig("hemisphere"));
        let (train, test) = synth_cameras(&options).expect("cameras");
        let floor = HEMISPHERE_MIN_ELEVATION_DEG.to_radians().sin() * 4.0;
        let mut highest = 0.0f64;
        for cam in train.iter().chain(&test) {
            let c = cam.centre();
            assert!(c.z >= floor - 1e-9, "{}: {c}", cam.name);
            assert!((c.length() - 4.0).abs() < 1e-9);
            highest = highest.max(c.z);
        }
        // Even coverage reaches up to the pole and down to the floor.
        assert!(highest > 3.9);
        assert!(train.iter().any(|c| c.centre().z < floor + 0.2));
        // The test lattice is a different one.
        assert!((test[0].centre() - train[0].centre()).length() > 1e-3);
    }

    #[test]
    fn dtu_cameras_are_inside_the_frontal_cap() {
        let options = options_for(rig("dtu"));
        let (train, test) = synth_cameras(&options).expect("cameras");
        assert_eq!(train.len(), 49);
        let axis = dtu_axis(DTU_CAP_ELEVATION_DEG);
        let mut widest = 0.0f64;
        for cam in train.iter().chain(&test) {
            let c = cam.centre();
            assert!((c.length() - 2.75).abs() < 1e-9);
            let angle = c.normalize().dot(axis).clamp(-1.0, 1.0).acos().to_degrees();
            assert!(angle < DTU_CAP_HALF_ANGLE_DEG, "{}: {angle}", cam.name);
            assert!(c.y < 0.0 && c.z > -1e-9, "{}: {c}", cam.name);
            widest = widest.max(angle);
            // Looking at the origin.
            assert!((cam.forward() + c.normalize()).length() < 1e-9);
        }
        assert!(widest > 25.0, "{widest}");
    }

    #[test]
    fn the_unit_sphere_projects_inside_every_view_of_every_rig() {
        let sphere = super::super::shapes::icosphere(2);
        for name in RIG_NAMES {
            let options = options_for(rig(name));
            check_fit(options.camera_radius(), options.fov_deg).expect("fits");
            let (train, test) = synth_cameras(&options).expect("cameras");
            for cam in train.iter().chain(&test) {
                for p in &sphere.positions {
                    let [u, v] = cam
                        .project(DVec3::from(p.map(f64::from)))
                        .expect("in front");
                    assert!((0.0..=32.0).contains(&u) && (0.0..=32.0).contains(&v));
                }
            }
        }
    }

    #[test]
    fn bad_rigs_and_stray_parameters_are_rejected_with_reasons() {
        let e = Rig::from_name("ring", RigParams::default()).expect_err("unknown");
        assert!(
            e.to_string().contains("known: sphere, hemisphere, dtu"),
            "{e}"
        );
        let stray = RigParams {
            min_elevation_deg: Some(5.0),
            ..RigParams::default()
        };
        let e = Rig::from_name("dtu", stray).expect_err("stray");
        assert!(e.to_string().contains("hemisphere rig only"), "{e}");
        let low = RigParams {
            min_elevation_deg: Some(-5.0),
            ..RigParams::default()
        };
        assert!(Rig::from_name("hemisphere", low).is_err());
        let wide = RigParams {
            cap_half_angle_deg: Some(120.0),
            ..RigParams::default()
        };
        assert!(Rig::from_name("dtu", wide).is_err());
        let e = check_fit(2.0, 40.0).expect_err("too close");
        assert!(e.to_string().contains("at least 60.0 deg"), "{e}");
    }
}
