//! The scene synthesiser: renders a mesh with known geometry into posed images, so that
//! reconstruction can be scored against exact ground truth.
//!
//! The mesh is normalised into the unit sphere (bounding-box centre to the origin, farthest
//! vertex at radius 1); several meshes are laid side by side and normalised as a group (see
//! `layout`). Cameras follow a rig (see `rig`): by default a Fibonacci lattice of a sphere of
//! radius `radius` (even coverage, every elevation), or the upper hemisphere (NeRF-synthetic-like)
//! or a frontal cap (DTU-like); the test set sits on a second lattice of the same rig rotated by a
//! seed-dependent angle, all looking at the origin with world +z up. Each view is ray cast exactly
//! (see `render`) with view-independent appearance (see `appearance`). Scene mode puts the objects
//! on a textured ground slab inside a textured background sphere, so the images are opaque.
//!
//! Output folder `SCENE`:
//! - `transforms_train.json`, `transforms_test.json`, `train/r_N.png`, `test/r_N.png`: the
//!   Blender/NeRF-synthetic layout (RGBA, alpha = coverage; 1 everywhere in scene mode);
//! - `gt_mesh.ply`: the normalised ground-truth mesh (objects, plus the ground slab in scene
//!   mode); `gt_background.ply`: scene mode's background sphere, apart because it is not scored;
//!   `synth.json`: the normalisation, the rig and the options;
//! - `depth_test/r_N.npy`: float32 camera-space z of the test views (0 where nothing is hit);
//! - `colmap/sparse/0/{cameras,images,points3D}.txt` and `colmap/images/r_N.png`: the training
//!   cameras as a COLMAP text model, points sampled on the surface with small noise (in scene mode
//!   also on the ground's top and the visible background, as a real SfM model has them), images
//!   composited over white (COLMAP images have no alpha). It is a separate folder so that the
//!   format of `SCENE` itself is unambiguous.

pub mod appearance;
pub mod bvh;
pub mod layout;
pub mod render;
pub mod rig;
pub mod shapes;
pub mod topology;
pub mod write;

pub use layout::{Placement, Surroundings};
pub use rig::{fibonacci_sphere, look_at_origin, synth_cameras, Rig, RigParams, RIG_NAMES};

use crate::error::EvalError;
use crate::sampling::{sample_surface_uniform, validate_mesh};
use appearance::Material;
use layout::World;
use mesh::Mesh;
use scene::rng::SplitMix64;
use scene::Camera;
use std::path::Path;

/// What to render.
#[derive(Clone, Debug)]
pub struct SynthOptions {
    /// Where the cameras are; [`SynthOptions::for_rig`] sets the rig's view count and fov.
    pub rig: Rig,
    /// Scene mode: a ground slab under the objects and a background sphere around them.
    pub scene_mode: bool,
    pub train_views: usize,
    pub test_views: usize,
    /// Image width and height in pixels (square images).
    pub resolution: u32,
    /// Horizontal field of view, degrees.
    pub fov_deg: f64,
    /// Camera distance from the origin; `None`: the rig's default (the sphere rig: the unit
    /// sphere fills ~80% of the view).
    pub radius: Option<f64>,
    pub seed: u64,
    /// Sub-pixel rays per axis for colour and coverage (1 = centre only).
    pub antialias: u32,
    /// Points of the COLMAP model, and their noise (standard deviation, unit-sphere units).
    pub points: usize,
    pub point_noise: f64,
}

impl Default for SynthOptions {
    fn default() -> Self {
        Self {
            rig: Rig::Sphere,
            scene_mode: false,
            train_views: 100,
            test_views: 20,
            resolution: 256,
            fov_deg: 40.0,
            radius: None,
            seed: 0,
            antialias: 2,
            points: 10_000,
            point_noise: 0.005,
        }
    }
}

impl SynthOptions {
    /// The defaults with `rig` and its default view count and field of view.
    pub fn for_rig(rig: Rig) -> Self {
        Self {
            rig,
            train_views: rig.default_views(),
            fov_deg: rig.default_fov_deg(),
            ..Self::default()
        }
    }

    /// The camera distance actually used.
    pub fn camera_radius(&self) -> f64 {
        self.radius
            .unwrap_or_else(|| self.rig.default_radius(self.fov_deg))
    }
}

/// What `synthesize` did.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SynthSummary {
    /// World point of the (first) input mesh that became the origin.
    pub centre: [f64; 3],
    /// Scale applied after centring (the first mesh's).
    pub scale: f64,
    /// Each input mesh's map into the scene (one entry per object).
    pub objects: Vec<Placement>,
    pub train_views: usize,
    pub test_views: usize,
    pub resolution: u32,
    pub fov_deg: f64,
    pub radius: f64,
    pub seed: u64,
    pub textured: bool,
    /// The camera rig and its parameters.
    pub rig: Rig,
    /// Training views without a neighbour under PGSR's default rule (0 for the rigs' defaults).
    pub train_views_without_neighbours: usize,
    /// Scene mode's ground slab and background sphere.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scene: Option<Surroundings>,
}

/// Centres the mesh's bounding box on the origin and scales its farthest vertex to radius 1.
/// Returns (centre, scale) of the map `p -> (p - centre) * scale`.
pub fn normalize_to_unit_sphere(mesh: &mut Mesh) -> ([f64; 3], f64) {
    let Some((lo, hi)) = mesh.bounds() else {
        return ([0.0; 3], 1.0);
    };
    let centre: [f64; 3] = std::array::from_fn(|k| 0.5 * (f64::from(lo[k]) + f64::from(hi[k])));
    let r = mesh
        .positions
        .iter()
        .map(|p| {
            (0..3)
                .map(|k| (f64::from(p[k]) - centre[k]).powi(2))
                .sum::<f64>()
        })
        .fold(0.0, f64::max)
        .sqrt();
    let scale = if r > 0.0 { 1.0 / r } else { 1.0 };
    for p in &mut mesh.positions {
        *p = std::array::from_fn(|k| ((f64::from(p[k]) - centre[k]) * scale) as f32);
    }
    (centre, scale)
}

fn check_options(options: &SynthOptions) -> Result<(), EvalError> {
    let bad = |reason: String| EvalError::BadInput {
        what: "synth".to_string(),
        reason,
    };
    if options.train_views == 0 || options.resolution == 0 {
        return Err(bad(
            "needs at least one training view and a positive resolution".to_string(),
        ));
    }
    if !(options.fov_deg > 1.0 && options.fov_deg < 170.0) {
        return Err(bad(format!(
            "field of view {} deg must be in (1, 170)",
            options.fov_deg
        )));
    }
    if options.camera_radius() <= 1.0 || !options.camera_radius().is_finite() {
        return Err(bad(format!(
            "camera radius {} must exceed the unit sphere's",
            options.camera_radius()
        )));
    }
    options.rig.validate()?;
    if options.scene_mode && options.rig == Rig::Sphere {
        return Err(bad(
            "scene mode stands the objects on a ground, and the sphere rig puts half of the \
             cameras under it: use the hemisphere rig (the default in scene mode) or dtu"
                .to_string(),
        ));
    }
    // The sphere rig keeps its old behaviour (an explicit radius may crop the object); the
    // newer rigs promise the whole object in every view.
    if options.rig != Rig::Sphere {
        rig::check_fit(options.camera_radius(), options.fov_deg)?;
    }
    Ok(())
}

/// Renders `mesh` (any frame; it is normalised here) into the scene folder `out`.
pub fn synthesize(
    mesh: &Mesh,
    options: &SynthOptions,
    out: &Path,
) -> Result<SynthSummary, EvalError> {
    synthesize_objects(std::slice::from_ref(mesh), options, out)
}

/// Renders `objects` (any frames; several are laid side by side, see `layout`) into the scene
/// folder `out`.
pub fn synthesize_objects(
    objects: &[Mesh],
    options: &SynthOptions,
    out: &Path,
) -> Result<SynthSummary, EvalError> {
    check_options(options)?;
    for (i, object) in objects.iter().enumerate() {
        let what = if objects.len() == 1 {
            "synth mesh".to_string()
        } else {
            format!("synth mesh {} of {}", i + 1, objects.len())
        };
        validate_mesh(object, &what)?;
    }
    let world = tracing::info_span!("synth_world")
        .in_scope(|| layout::build_world(objects, options.scene_mode, options.camera_radius()))?;
    let bvh = tracing::info_span!("synth_bvh").in_scope(|| bvh::Bvh::build(&world.render_mesh));
    let (train, test) = synth_cameras(options)?;
    if let Some(s) = &world.surroundings {
        layout::check_cameras(s, &train)?;
        layout::check_cameras(s, &test)?;
    }
    tracing::info_span!("synth_render", views = train.len() + test.len())
        .in_scope(|| render_splits(&bvh, &world, &train, &test, options, out))?;
    write_colmap(&world, &train, options, out)?;
    write_ground_truth(&world, out)?;
    let first = world.placements.first().copied().unwrap_or(Placement {
        centre: [0.0; 3],
        scale: 1.0,
    });
    let summary = SynthSummary {
        centre: first.centre,
        scale: first.scale,
        objects: world.placements.clone(),
        train_views: train.len(),
        test_views: test.len(),
        resolution: options.resolution,
        fov_deg: options.fov_deg,
        radius: options.camera_radius(),
        seed: options.seed,
        textured: world.appearance.textured(),
        rig: options.rig,
        train_views_without_neighbours: rig::views_without_neighbours(&train),
        scene: world.surroundings,
    };
    let json = serde_json::to_string_pretty(&summary).unwrap_or_default();
    write::write_file(&out.join("synth.json"), json.as_bytes())?;
    Ok(summary)
}

/// Renders and writes both splits: RGBA PNGs and transforms JSON, the training images again for
/// COLMAP, depth maps of the test views.
fn render_splits(
    bvh: &bvh::Bvh,
    world: &World,
    train: &[Camera],
    test: &[Camera],
    options: &SynthOptions,
    out: &Path,
) -> Result<(), EvalError> {
    let fov_x = options.fov_deg.to_radians();
    let res = options.resolution;
    for (split, cameras) in [("train", train), ("test", test)] {
        for cam in cameras {
            let view = render::render_view(
                bvh,
                &world.render_mesh,
                &world.appearance,
                cam,
                options.antialias,
            );
            let name = format!("{}.png", cam.name);
            write::write_rgba_png(&out.join(split).join(&name), res, res, &view.rgba)?;
            if split == "train" {
                let path = out.join("colmap/images").join(&name);
                if let Some(dir) = path.parent() {
                    std::fs::create_dir_all(dir).map_err(|e| EvalError::File {
                        path: dir.to_path_buf(),
                        reason: format!("cannot create: {e}"),
                    })?;
                }
                write::write_rgb_over_white_png(&path, res, res, &view.rgba)?;
            } else {
                let depth = write::npy_f32(res as usize, res as usize, &view.depth);
                write::write_file(
                    &out.join("depth_test").join(format!("{}.npy", cam.name)),
                    &depth,
                )?;
            }
        }
        write::write_file(
            &out.join(format!("transforms_{split}.json")),
            write::transforms_json(split, cameras, fov_x).as_bytes(),
        )?;
    }
    Ok(())
}

/// The COLMAP model's points and colours: on the objects; in scene mode half of them there, a
/// quarter on the ground's top and a quarter on the background above the ground (roughly what
/// the cameras see: the slab hides the rest), each with noise. The objects' points come first
/// and use the same seeds as without a scene.
fn colmap_points(world: &World, options: &SynthOptions) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let mut rng = SplitMix64::new(options.seed ^ 0x0C01_A0AB);
    let mut noisy = |p: [f64; 3]| p.map(|c| c + options.point_noise * rng.normal());
    let on_objects = if world.surroundings.is_some() {
        options.points / 2
    } else {
        options.points
    };
    let mut points: Vec<[f64; 3]> =
        sample_surface_uniform(&world.objects, on_objects, options.seed)
            .into_iter()
            .map(&mut noisy)
            .collect();
    let mut colors: Vec<[f64; 3]> = points
        .iter()
        .map(|&p| appearance::procedural_albedo(p))
        .collect();
    let (Some(s), Some(ground), Some(background)) =
        (&world.surroundings, &world.ground, &world.background)
    else {
        return (points, colors);
    };
    let on_ground = options.points / 4;
    let parts = [
        (
            layout::faces_above(ground, s.ground_top_z - 0.5 * s.ground_thickness),
            on_ground,
            Material::ground(),
        ),
        (
            layout::faces_above(background, s.ground_top_z),
            options.points - on_objects - on_ground,
            Material::background(),
        ),
    ];
    for (k, (part, count, material)) in parts.into_iter().enumerate() {
        if part.triangles.is_empty() {
            continue;
        }
        let seed = options.seed ^ (0x5CE0_0001 + k as u64);
        for p in sample_surface_uniform(&part, count, seed) {
            let p = noisy(p);
            points.push(p);
            colors.push(material.albedo.at_point(p));
        }
    }
    (points, colors)
}

fn write_colmap(
    world: &World,
    train: &[Camera],
    options: &SynthOptions,
    out: &Path,
) -> Result<(), EvalError> {
    let (points, colors) = colmap_points(world, options);
    let sparse = out.join("colmap/sparse/0");
    write::write_file(
        &sparse.join("cameras.txt"),
        write::colmap_cameras_txt(&train[0]).as_bytes(),
    )?;
    write::write_file(
        &sparse.join("images.txt"),
        write::colmap_images_txt(train).as_bytes(),
    )?;
    write::write_file(
        &sparse.join("points3D.txt"),
        write::colmap_points_txt(&points, &colors).as_bytes(),
    )
}

/// `gt_mesh.ply` (objects and ground) and, in scene mode, `gt_background.ply`; a stale
/// background file from an earlier scene-mode run is removed so it cannot be mistaken for this
/// scene's.
fn write_ground_truth(world: &World, out: &Path) -> Result<(), EvalError> {
    let mut gt = match &world.ground {
        Some(ground) => layout::merge(&[&world.objects, ground]),
        None => world.objects.clone(),
    };
    gt.corner_uvs = None;
    gt.texture = None;
    mesh::io::write_mesh_ply(&out.join("gt_mesh.ply"), &gt)?;
    let background = out.join("gt_background.ply");
    match &world.background {
        Some(bg) => mesh::io::write_mesh_ply(&background, bg)?,
        None if background.exists() => {
            std::fs::remove_file(&background).map_err(|e| EvalError::File {
                path: background.clone(),
                reason: format!("cannot remove the stale background: {e}"),
            })?;
        }
        None => {}
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DMat3;

    fn small(views: usize, test_views: usize, res: u32) -> SynthOptions {
        SynthOptions {
            train_views: views,
            test_views,
            resolution: res,
            points: 500,
            ..SynthOptions::default()
        }
    }

    fn read_npy(path: &Path) -> Vec<f32> {
        let bytes = std::fs::read(path).expect("npy");
        let hlen = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        bytes[10 + hlen..]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    }

    #[test]
    fn sphere_depth_matches_the_analytic_ray_sphere_depth() {
        let dir = tempfile::tempdir().expect("tempdir");
        let options = small(2, 3, 64);
        synthesize(&shapes::icosphere(5), &options, dir.path()).expect("renders");
        let (_, test) = synth_cameras(&options).expect("cameras");
        // Level-5 icosphere: flat triangles lie at most ~2e-4 inside the unit sphere.
        let (mut checked, mut coverage_mismatch) = (0, 0);
        for cam in &test {
            let depth = read_npy(&dir.path().join(format!("depth_test/{}.npy", cam.name)));
            assert_eq!(depth.len(), 64 * 64);
            let o = cam.centre();
            for j in 0..64u32 {
                for i in 0..64u32 {
                    let [u, v] = Camera::pixel_centre(i, j);
                    let d = cam.rotation.transpose() * cam.ray_camera(u, v);
                    // |o + t d| = 1; t is the camera z because d has camera z = 1.
                    let (a, b, c) = (d.dot(d), 2.0 * o.dot(d), o.dot(o) - 1.0);
                    let disc = b * b - 4.0 * a * c;
                    let got = f64::from(depth[(j * 64 + i) as usize]);
                    if disc <= 0.0 {
                        coverage_mismatch += usize::from(got != 0.0);
                        continue;
                    }
                    let t = (-b - disc.sqrt()) / (2.0 * a);
                    // Cosine of the incidence angle: the half chord over the radius (1).
                    let cos_incidence = disc.sqrt() / (2.0 * a.sqrt());
                    if cos_incidence < 0.3 {
                        continue;
                    }
                    assert!(got > 0.0, "missed the sphere at ({i}, {j})");
                    assert!((got - t).abs() < 2e-3, "({i}, {j}): {got} vs {t}");
                    checked += 1;
                }
            }
        }
        assert!(checked > 3 * 1000, "{checked}");
        assert_eq!(coverage_mismatch, 0);
    }

    #[test]
    fn blender_and_colmap_layouts_load_to_the_same_cameras() {
        let dir = tempfile::tempdir().expect("tempdir");
        let options = small(10, 2, 48);
        let shape = shapes::builtin_shape("torus-knot").expect("shape");
        synthesize(&shape, &options, dir.path()).expect("renders");
        let load =
            |root: &Path| scene::load_cameras(root, &scene::LoadOptions::default()).expect("loads");
        let blender = load(dir.path());
        let colmap = load(&dir.path().join("colmap"));
        assert_eq!(blender.format, scene::SceneFormat::Blender);
        assert_eq!(colmap.format, scene::SceneFormat::Colmap);
        assert_eq!(blender.train.len(), 10);
        assert_eq!(colmap.train.len() + colmap.test.len(), 10);
        let (train, _) = synth_cameras(&options).expect("cameras");
        for cam in &train {
            let b = blender
                .train
                .iter()
                .find(|v| v.camera.name == cam.name)
                .expect("blender view");
            let c = colmap
                .train
                .iter()
                .chain(&colmap.test)
                .find(|v| v.camera.name.trim_end_matches(".png") == cam.name)
                .expect("colmap view");
            for other in [&b.camera, &c.camera] {
                assert_eq!((other.width, other.height), (48, 48));
                assert!((other.fx - cam.fx).abs() < 1e-6 && (other.cx - cam.cx).abs() < 1e-9);
                assert!((other.rotation - cam.rotation).abs_diff_eq(DMat3::ZERO, 1e-6));
                assert!((other.centre() - cam.centre()).length() < 1e-6);
            }
        }
        assert!(colmap.points.positions.len() == 500);
        let gt = mesh::io::read_mesh(&dir.path().join("gt_mesh.ply")).expect("gt mesh");
        assert_eq!(gt.face_count(), shape.face_count());
    }

    #[test]
    fn bad_options_are_rejected() {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut options = small(2, 1, 16);
        options.radius = Some(0.5);
        let e = synthesize(&shapes::icosphere(1), &options, dir.path()).expect_err("inside");
        assert!(e.to_string().contains("radius"));
        let mut empty = shapes::icosphere(1);
        empty.triangles.clear();
        assert!(synthesize(&empty, &small(2, 1, 16), dir.path()).is_err());
    }

    fn rig(name: &str) -> Rig {
        Rig::from_name(name, RigParams::default()).expect("known rig")
    }

    /// A small scene-mode run on the hemisphere rig.
    fn scene_options(views: usize, test_views: usize, res: u32) -> SynthOptions {
        SynthOptions {
            scene_mode: true,
            train_views: views,
            test_views,
            resolution: res,
            points: 400,
            ..SynthOptions::for_rig(rig("hemisphere"))
        }
    }

    fn alphas(path: &Path) -> Vec<u8> {
        image::open(path)
            .expect("png")
            .to_rgba8()
            .pixels()
            .map(|p| p.0[3])
            .collect()
    }

    #[test]
    fn scene_mode_is_opaque_and_its_depth_hits_ground_or_background_off_the_object() {
        let (with, without) = (
            tempfile::tempdir().expect("tempdir"),
            tempfile::tempdir().expect("tempdir"),
        );
        let chair = shapes::builtin_shape("chair").expect("shape");
        let options = scene_options(3, 3, 32);
        let summary = synthesize(&chair, &options, with.path()).expect("renders");
        let bare = SynthOptions {
            scene_mode: false,
            ..options.clone()
        };
        synthesize(&chair, &bare, without.path()).expect("renders");
        let (train, test) = synth_cameras(&options).expect("cameras");
        for (split, cams) in [("train", &train), ("test", &test)] {
            for cam in cams.iter() {
                let path = with.path().join(format!("{split}/{}.png", cam.name));
                assert!(
                    alphas(&path).iter().all(|&a| a == 255),
                    "{split} {}",
                    cam.name
                );
            }
        }
        let (mut off_object, mut on_object) = (0, 0);
        for cam in &test {
            let npy = format!("depth_test/{}.npy", cam.name);
            let scene_depth = read_npy(&with.path().join(&npy));
            let object_depth = read_npy(&without.path().join(&npy));
            for (&d, &o) in scene_depth.iter().zip(&object_depth) {
                assert!(d > 0.0, "a ray of {} escaped the background", cam.name);
                if o == 0.0 {
                    off_object += 1;
                } else {
                    // Nothing stands between the cameras and the object.
                    assert!((d - o).abs() < 1e-5, "{d} vs {o}");
                    on_object += 1;
                }
            }
        }
        assert!(off_object > 0 && on_object > 0, "{off_object} {on_object}");
        let s = summary.scene.expect("scene mode");
        assert!((s.background_radius - 12.0).abs() < 1e-9);
        assert_eq!(summary.rig, rig("hemisphere"));
        // Three views are too sparse for PGSR's neighbours; the summary says so.
        assert_eq!(
            summary.train_views_without_neighbours,
            rig::views_without_neighbours(&train)
        );
        assert!(summary.train_views_without_neighbours > 0);
        let json = std::fs::read_to_string(with.path().join("synth.json")).expect("json");
        assert!(json.contains("\"kind\": \"hemisphere\"") && json.contains("min_elevation_deg"));
    }

    #[test]
    fn scene_mode_ground_truth_is_objects_and_slab_and_the_background_is_apart() {
        let dir = tempfile::tempdir().expect("tempdir");
        let knot = shapes::builtin_shape("torus-knot").expect("shape");
        let summary = synthesize(&knot, &scene_options(2, 1, 16), dir.path()).expect("renders");
        let s = summary.scene.expect("scene mode");
        let gt = mesh::io::read_mesh(&dir.path().join("gt_mesh.ply")).expect("gt mesh");
        let bg = mesh::io::read_mesh(&dir.path().join("gt_background.ply")).expect("background");
        assert_eq!(gt.face_count(), knot.face_count() + 12);
        let radius = |p: &[f32; 3]| p.iter().map(|c| c * c).sum::<f32>().sqrt();
        let bg_r = s.background_radius as f32;
        assert!(bg
            .positions
            .iter()
            .all(|p| (radius(p) / bg_r - 1.0).abs() < 1e-5));
        assert!(gt.positions.iter().all(|p| radius(p) < 0.5 * bg_r));
        // The slab (the last 8 vertices) lies under the object, touching it, and is wider.
        let (object, slab) = gt.positions.split_at(knot.vertex_count());
        let lowest = object.iter().map(|p| p[2]).fold(f32::INFINITY, f32::min);
        let slab_top = slab.iter().map(|p| p[2]).fold(f32::NEG_INFINITY, f32::max);
        assert!((slab_top - lowest).abs() < 1e-6, "{slab_top} vs {lowest}");
        assert!(slab.iter().all(|p| p[2] <= lowest + 1e-6));
        let reach = |pts: &[[f32; 3]]| {
            pts.iter()
                .map(|p| p[0].abs().max(p[1].abs()))
                .fold(0.0, f32::max)
        };
        assert!(reach(slab) > 2.5 * reach(object));
        // The COLMAP points lie on the objects, the ground and the background.
        let colmap =
            scene::load_cameras(&dir.path().join("colmap"), &scene::LoadOptions::default())
                .expect("loads");
        let pts = &colmap.points.positions;
        assert_eq!(pts.len(), 400);
        let far = pts.iter().filter(|p| radius(p) > 0.9 * bg_r).count();
        let near = pts.iter().filter(|p| radius(p) < 1.05).count();
        assert!(far >= 90 && near >= 150, "{far} far, {near} near");
    }

    #[test]
    fn the_ground_and_background_are_textured_at_128_pixels() {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut options = scene_options(1, 1, 128);
        options.antialias = 1;
        options.seed = 3;
        let sphere = shapes::icosphere(2);
        synthesize(&sphere, &options, dir.path()).expect("renders");
        let (_, test) = synth_cameras(&options).expect("cameras");
        let img = image::open(dir.path().join("test/r_0.png"))
            .expect("png")
            .to_rgb8();
        let depth = read_npy(&dir.path().join("depth_test/r_0.npy"));
        let c = test[0].centre().length() as f32;
        // Luminance spread and mean neighbour step of ground pixels (in front of the far wall)
        // and of background pixels: texture, not flat colour, and smooth rather than noise.
        for (name, keep) in [
            (
                "ground",
                Box::new(|d: f32| d > c + 1.0 && d < 2.0 * c) as Box<dyn Fn(f32) -> bool>,
            ),
            ("background", Box::new(|d: f32| d > 2.0 * c)),
        ] {
            let mut lum = Vec::new();
            let mut steps = Vec::new();
            for j in 0..128usize {
                for i in 0..127usize {
                    let (a, b) = (j * 128 + i, j * 128 + i + 1);
                    if !(keep(depth[a]) && keep(depth[b])) {
                        continue;
                    }
                    let l = |k: usize| {
                        let p = img.as_raw();
                        (0..3).map(|ch| f64::from(p[3 * k + ch])).sum::<f64>() / 765.0
                    };
                    lum.push(l(a));
                    steps.push((l(a) - l(b)).abs());
                }
            }
            assert!(lum.len() > 500, "{name}: {} pixels", lum.len());
            let mean = lum.iter().sum::<f64>() / lum.len() as f64;
            let sd =
                (lum.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / lum.len() as f64).sqrt();
            let step = steps.iter().sum::<f64>() / steps.len() as f64;
            assert!(sd > 0.03, "{name}: flat, sd {sd}");
            assert!(step < sd, "{name}: aliased, step {step} vs sd {sd}");
        }
    }

    #[test]
    fn several_objects_without_a_scene_are_masked_objects_side_by_side() {
        let dir = tempfile::tempdir().expect("tempdir");
        let shapes = shapes::builtin_shapes("torus-knot,chair").expect("shapes");
        let summary = synthesize_objects(&shapes, &small(2, 1, 32), dir.path()).expect("renders");
        assert_eq!(summary.objects.len(), 2);
        assert!(summary.scene.is_none());
        assert!(!dir.path().join("gt_background.ply").exists());
        let a = alphas(&dir.path().join("train/r_0.png"));
        assert!(a.contains(&0) && a.contains(&255));
        let gt = mesh::io::read_mesh(&dir.path().join("gt_mesh.ply")).expect("gt mesh");
        assert_eq!(
            gt.face_count(),
            shapes[0].face_count() + shapes[1].face_count()
        );
    }

    #[test]
    fn inconsistent_scene_and_rig_options_are_rejected() {
        let dir = tempfile::tempdir().expect("tempdir");
        let sphere = shapes::icosphere(1);
        let mut options = small(2, 1, 16);
        options.scene_mode = true;
        let e = synthesize(&sphere, &options, dir.path()).expect_err("sphere rig in scene mode");
        assert!(e.to_string().contains("hemisphere"), "{e}");
        let mut close = SynthOptions::for_rig(rig("dtu"));
        close.radius = Some(1.5);
        let e = synthesize(&sphere, &close, dir.path()).expect_err("object does not fit");
        assert!(e.to_string().contains("field of view of at least"), "{e}");
        let e = synthesize_objects(&[], &small(2, 1, 16), dir.path()).expect_err("nothing");
        assert!(e.to_string().contains("no objects"), "{e}");
    }
}
