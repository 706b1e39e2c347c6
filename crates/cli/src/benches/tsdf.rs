//! TSDF benchmarks: integration of 20 exact depth maps (256x256, with colour) of a unit sphere
//! seen from a Fibonacci sphere of cameras at distance 3, voxel 1/256 of the object size (2/256),
//! truncation 4 voxels; and mesh extraction from the fused volume.

use eval::bench::Benchmark;
use glam::{DMat3, DVec3};
use mesh::tsdf::{DepthFrame, TsdfParams, TsdfVolume};
use scene::Camera;

const VIEWS: usize = 20;
const SIZE: u32 = 256;
const VOXEL: f32 = 2.0 / 256.0;

/// Camera at `centre` looking at the origin, horizontal FOV 50 degrees.
fn look_at(centre: DVec3) -> Option<Camera> {
    let z = (-centre).normalize();
    let up = if z.z.abs() > 0.9 { DVec3::X } else { DVec3::Z };
    let x = z.cross(up).normalize();
    let rotation = DMat3::from_cols(x, z.cross(x), z).transpose();
    let f = f64::from(SIZE) / (2.0 * 25f64.to_radians().tan());
    let half = f64::from(SIZE) / 2.0;
    Camera::new(
        "bench",
        SIZE,
        SIZE,
        f,
        f,
        half,
        half,
        rotation,
        -(rotation * centre),
    )
    .ok()
}

/// Exact camera-space depth and colour `(p + 1) / 2` of the unit sphere.
fn render(cam: &Camera) -> (Vec<f32>, Vec<f32>) {
    let o = cam.centre();
    let mut depth = Vec::with_capacity((SIZE * SIZE) as usize);
    let mut color = Vec::with_capacity(3 * (SIZE * SIZE) as usize);
    for j in 0..SIZE {
        for i in 0..SIZE {
            let [u, v] = Camera::pixel_centre(i, j);
            let d = cam.rotation.transpose() * cam.ray_camera(u, v);
            let (a, b, c) = (d.dot(d), 2.0 * o.dot(d), o.dot(o) - 1.0);
            let disc = b * b - 4.0 * a * c;
            let s = if disc >= 0.0 {
                (-b - disc.sqrt()) / (2.0 * a)
            } else {
                0.0
            };
            depth.push(s as f32);
            let p = o + d * s;
            color.extend([p.x, p.y, p.z].map(|x| {
                if s > 0.0 {
                    ((x + 1.0) / 2.0) as f32
                } else {
                    0.0
                }
            }));
        }
    }
    (depth, color)
}

type Frames = Vec<(Camera, Vec<f32>, Vec<f32>)>;

fn frames() -> Frames {
    (0..VIEWS)
        .filter_map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / VIEWS as f64;
            let phi = i as f64 * std::f64::consts::PI * (3.0 - 5f64.sqrt());
            let s = (1.0 - z * z).sqrt();
            let cam = look_at(DVec3::new(s * phi.cos(), s * phi.sin(), z) * 3.0)?;
            let (depth, color) = render(&cam);
            Some((cam, depth, color))
        })
        .collect()
}

fn fuse(frames: &Frames) -> Option<TsdfVolume> {
    let mut vol = TsdfVolume::new(TsdfParams::new(VOXEL)).ok()?;
    for (camera, depth, color) in frames {
        let frame = DepthFrame {
            camera,
            depth,
            color: Some(color),
            mask: None,
        };
        vol.integrate(&frame).ok()?;
    }
    Some(vol)
}

pub fn register(list: &mut Vec<Benchmark>) {
    list.push(Benchmark {
        name: "tsdf_integrate_20x256",
        size: "20 views 256x256 with colour, unit sphere, voxel 2/256, trunc 4 voxels",
        repeats: 5,
        setup: Box::new(|| {
            let frames = frames();
            Box::new(move || {
                let vol = fuse(&frames);
                std::hint::black_box(vol.map(|v| v.block_count()));
            })
        }),
    });
    list.push(Benchmark {
        name: "tsdf_extract_20x256",
        size: "marching cubes + weld of the tsdf_integrate_20x256 volume",
        repeats: 5,
        setup: Box::new(|| {
            let vol = fuse(&frames());
            if let Some(v) = &vol {
                let m = v.extract_mesh();
                eprintln!(
                    "tsdf_extract_20x256: {} blocks, {} observed voxels, mesh {} vertices / {} faces",
                    v.block_count(),
                    v.observed_voxels(),
                    m.vertex_count(),
                    m.face_count()
                );
            }
            Box::new(move || {
                std::hint::black_box(vol.as_ref().map(|v| v.extract_mesh().face_count()));
            })
        }),
    });
}
