//! A small scene with known geometry for tests and benchmarks, made without the evaluation
//! crate's synthesiser (which depends on this crate): a unit sphere of flat, opaque, coloured
//! surfels rendered by the splat renderer from cameras on a surrounding sphere, plus sparse
//! noisy points near the surface as the "SfM" cloud.

use glam::{DMat3, DVec3};
use scene::rng::Xoshiro256PlusPlus;
use scene::{Camera, ImageGray, ImageRgb, PointCloud, Scene, SceneFormat, View};
use splat::surfels::{inverse_sigmoid, SH_C0};
use splat::{RenderSettings, RenderState, Surfels, SH_COEFFS};

/// Radius of the ground-truth sphere (centred at the origin).
pub const SPHERE_RADIUS: f64 = 1.0;

/// Quaternion (w, x, y, z) rotating +z onto the unit vector `n`.
pub fn quaternion_from_z(n: [f64; 3]) -> [f32; 4] {
    if n[2] < -1.0 + 1e-9 {
        return [0.0, 1.0, 0.0, 0.0];
    }
    let q = [1.0 + n[2], -n[1], n[0], 0.0];
    let len = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    q.map(|v| (v / len) as f32)
}

/// The ground-truth surfels: a Fibonacci sphere of `count` surfels tangent to the sphere.
pub fn sphere_surfels(count: usize) -> Surfels {
    let mut s = Surfels::default();
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let spacing = (4.0 * std::f64::consts::PI / count.max(1) as f64).sqrt() * SPHERE_RADIUS;
    for i in 0..count {
        let y = 1.0 - 2.0 * (i as f64 + 0.5) / count as f64;
        let r = (1.0 - y * y).sqrt();
        let phi = golden * i as f64;
        let n = [r * phi.cos(), y, r * phi.sin()];
        let p = n.map(|v| (v * SPHERE_RADIUS) as f32);
        // Colour bands in latitude and longitude, so the photometric loss sees structure.
        let band = ((y * 4.0).floor() as i64).rem_euclid(2) as f64;
        let sector = ((phi.rem_euclid(std::f64::consts::TAU) * 3.0 / std::f64::consts::PI).floor()
            as i64)
            .rem_euclid(3) as f64;
        let c = [0.2 + 0.6 * band, 0.2 + 0.3 * sector, 0.8 - 0.5 * band];
        let mut sh = [[0.0f32; 3]; SH_COEFFS];
        sh[0] = c.map(|v| ((v - 0.5) / f64::from(SH_C0)) as f32);
        let tangent = (0.9 * spacing).ln() as f32;
        s.push(
            p,
            quaternion_from_z(n),
            [tangent, tangent, (1e-3f32).ln()],
            inverse_sigmoid(0.95),
            &sh,
        );
    }
    s
}

/// A square camera at `centre` looking at the origin.
pub fn look_at(name: &str, centre: DVec3, size: u32) -> Option<Camera> {
    look_at_sized(name, centre, size, size)
}

/// A `width x height` camera at `centre` looking at the origin (focal length 1.1 width).
pub fn look_at_sized(name: &str, centre: DVec3, width: u32, height: u32) -> Option<Camera> {
    let z = (-centre).normalize();
    let up = if z.y.abs() > 0.99 { DVec3::X } else { DVec3::Y };
    let x = z.cross(up).normalize();
    let y = z.cross(x);
    let rotation = DMat3::from_cols(x, y, z).transpose();
    let f = f64::from(width) * 1.1;
    let (cx, cy) = (f64::from(width) / 2.0, f64::from(height) / 2.0);
    Camera::new(
        name,
        width,
        height,
        f,
        f,
        cx,
        cy,
        rotation,
        -(rotation * centre),
    )
    .ok()
}

/// `views` training views (and `views / 4` test views) of the surfel sphere at `size` px,
/// rendered over a white background, with object masks (alpha) and `points` noisy surface
/// points. Returns the scene and the ground-truth surfels.
pub fn sphere_scene(views: usize, size: u32, points: usize, seed: u64) -> (Scene, Surfels) {
    sphere_scene_sized(views, [size, size], points, seed)
}

/// [`sphere_scene`] with `width x height` views.
pub fn sphere_scene_sized(
    views: usize,
    [width, height]: [u32; 2],
    points: usize,
    seed: u64,
) -> (Scene, Surfels) {
    let truth = sphere_surfels(3000);
    let mut rng = Xoshiro256PlusPlus::new(seed);
    let settings = RenderSettings {
        background: [1.0; 3],
        sh_degree: 0,
        // The scene the coevolution test was tuned on (trained at the same dilation).
        dilation: splat::DILATION_3DGS,
        ..RenderSettings::default()
    };
    let mut state = RenderState::default();
    let total = views + views / 4;
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let mut make = |k: usize| -> Option<View> {
        let y = 0.8 - 1.6 * (k as f64 + 0.5) / total as f64;
        let r = (1.0 - y * y).sqrt();
        let phi = golden * k as f64;
        let centre = DVec3::new(r * phi.cos(), y, r * phi.sin()) * 3.5;
        let camera = look_at_sized(&format!("view_{k:03}"), centre, width, height)?;
        let out = splat::render(&truth, &camera, &settings, &mut state).ok()?;
        let image = ImageRgb {
            width,
            height,
            data: out.rgb.iter().map(|v| v.clamp(0.0, 1.0)).collect(),
        };
        let mask = ImageGray {
            width,
            height,
            data: out.alpha.clone(),
        };
        Some(View {
            camera,
            image,
            mask: Some(mask),
        })
    };
    let all: Vec<View> = (0..total).filter_map(&mut make).collect();
    let (mut train, mut test) = (Vec::new(), Vec::new());
    for (i, view) in all.into_iter().enumerate() {
        if i % 5 != 4 || views < 4 {
            train.push(view);
        } else {
            test.push(view);
        }
    }
    let mut cloud = PointCloud::default();
    for _ in 0..points {
        let d = DVec3::new(rng.normal(), rng.normal(), rng.normal()).normalize_or(DVec3::Z);
        let p = d * (SPHERE_RADIUS + 0.03 * rng.normal());
        cloud.positions.push(p.as_vec3().to_array());
        cloud.colors.push([0.5; 3]);
    }
    let cams: Vec<&Camera> = train.iter().map(|v| &v.camera).collect();
    let (centre, extent) = scene::camera_extent(&cams);
    let scene = Scene {
        format: SceneFormat::Blender,
        train,
        test,
        points: cloud,
        extent,
        centre,
    };
    (scene, truth)
}

/// Symmetric Chamfer distance of `m` to the unit sphere: mean of the accuracy (exact distance of
/// each vertex to the sphere of radius 1, [`SPHERE_RADIUS`]) and the completeness (exact distance of 2000 Fibonacci sphere
/// points to the mesh surface).
pub fn sphere_chamfer(m: &mesh::Mesh) -> (f64, f64) {
    let acc = m
        .positions
        .iter()
        .map(|p| (f64::from(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - 1.0).abs())
        .sum::<f64>()
        / m.vertex_count().max(1) as f64;
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let gt: Vec<[f32; 3]> = (0..2000)
        .map(|i| {
            let y = 1.0 - 2.0 * (f64::from(i) + 0.5) / 2000.0;
            let r = (1.0 - y * y).sqrt();
            let a = golden * f64::from(i);
            [(r * a.cos()) as f32, y as f32, (r * a.sin()) as f32]
        })
        .collect();
    // An empty mesh covers nothing.
    let Some(faces) = mesh::spatial::FaceIndex::new(m) else {
        return (acc, f64::INFINITY);
    };
    let comp = faces
        .nearest_faces(&gt, true)
        .iter()
        .map(|f| f.distance)
        .sum::<f64>()
        / gt.len() as f64;
    (acc, comp)
}
