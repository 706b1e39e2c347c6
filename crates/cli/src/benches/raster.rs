//! Mesh rasteriser benchmarks: a marching-cubes sphere (128^3 grid, radius 1) seen
//! from distance 3 at 400x400, forward (face id, depth, normal, visibility) and forward + backward
//! with unit gradients on depth and normal.

use eval::bench::Benchmark;
use glam::{DMat3, DVec3};
use mesh::raster::{rasterize, rasterize_backward};

const R: usize = 128;
const SIZE: u32 = 400;

fn sphere() -> Option<mesh::Mesh> {
    let mut values = vec![0.0f32; R * R * R];
    for i in 0..R {
        for j in 0..R {
            for k in 0..R {
                let p = [i, j, k].map(|c| (c as f32 + 0.5) / R as f32 * 2.4 - 1.2);
                values[(i * R + j) * R + k] =
                    (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - 1.0;
            }
        }
    }
    let iso = mesh::isosurface::marching_cubes(&values, [R, R, R], 0.0).ok()?;
    // Node i sits at (i + 0.5) / R * 2.4 - 1.2.
    let h = 2.4 / R as f32;
    Some(iso.to_mesh(h, [0.5 * h - 1.2; 3]))
}

fn camera() -> Option<scene::Camera> {
    let centre = DVec3::new(0.0, -3.0, 0.5);
    let z = (-centre).normalize();
    let x = z.cross(DVec3::Z).normalize();
    let rotation = DMat3::from_cols(x, z.cross(x), z).transpose();
    let f = 1.2 * f64::from(SIZE);
    let c = f64::from(SIZE) / 2.0;
    scene::Camera::new(
        "raster",
        SIZE,
        SIZE,
        f,
        f,
        c,
        c,
        rotation,
        -(rotation * centre),
    )
    .ok()
}

fn bench(backward: bool) -> Box<dyn FnMut()> {
    let (Some(mesh), Some(cam)) = (sphere(), camera()) else {
        eprintln!("raster benchmark: cannot build its sphere or camera");
        return Box::new(|| {});
    };
    let n = (SIZE * SIZE) as usize;
    let (d_depth, d_normal) = (vec![1.0f32; n], vec![[1.0f32; 3]; n]);
    Box::new(move || {
        let out = rasterize(&mesh.positions, &mesh.triangles, &cam, 0.01);
        if let (true, Ok(out)) = (backward, &out) {
            let g = rasterize_backward(
                &mesh.positions,
                &mesh.triangles,
                &cam,
                out,
                &d_depth,
                &d_normal,
            );
            std::hint::black_box(&g);
        }
        std::hint::black_box(&out);
    })
}

pub fn register(list: &mut Vec<Benchmark>) {
    list.push(Benchmark {
        name: "mesh_raster_fwd_400",
        size: "400x400, MC sphere 128^3",
        repeats: 10,
        setup: Box::new(|| bench(false)),
    });
    list.push(Benchmark {
        name: "mesh_raster_fwd_bwd_400",
        size: "400x400, MC sphere 128^3",
        repeats: 10,
        setup: Box::new(|| bench(true)),
    });
}
