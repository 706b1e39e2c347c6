//! Evaluation benchmarks: the DTU protocol on the bunny fixture (needs the shared data), Chamfer
//! between two built-in shapes at 100k samples each, the image-metric SSIM at 400x400, and the
//! synthesiser rendering 20 views at 256x256 (2x2 rays per pixel).

use ::eval::bench::Benchmark;
use ::eval::synth::{shapes, synthesize, SynthOptions};

pub fn register(list: &mut Vec<Benchmark>) {
    if let Some(dir) = ::scene::test_data::data_dir().map(|d| d.join("eval_fixture_bunny_mm")) {
        if dir.is_dir() {
            let d = dir.clone();
            list.push(Benchmark {
                name: "eval_dtu_bunny",
                size: "2.5k-vertex mesh, 148k GT points",
                repeats: 3,
                setup: Box::new(move || {
                    let loaded = ::eval::DtuGroundTruth::load(&d.join("gt"), 1).and_then(|gt| {
                        let m = mesh::io::read_mesh(&d.join("data/bunny_decimated_mm.ply"))?;
                        Ok((gt, m))
                    });
                    Box::new(move || match &loaded {
                        Ok((gt, m)) => {
                            if let Err(e) =
                                ::eval::evaluate_dtu(m, gt, &::eval::DtuOptions::default())
                            {
                                eprintln!("eval_dtu_bunny: {e}");
                            }
                        }
                        Err(e) => eprintln!("eval_dtu_bunny: {e}"),
                    })
                }),
            });
        }
    }
    list.push(Benchmark {
        name: "eval_chamfer_100k",
        size: "torus knot vs bumpy sphere, 100k samples each",
        repeats: 5,
        setup: Box::new(|| {
            let a = shapes::builtin_shape("torus-knot").unwrap_or_default();
            let b = shapes::builtin_shape("bumpy-sphere").unwrap_or_default();
            Box::new(move || {
                if let Err(e) = ::eval::chamfer(&a, &b, &::eval::ChamferOptions::default()) {
                    eprintln!("eval_chamfer_100k: {e}");
                }
            })
        }),
    });
    list.push(Benchmark {
        name: "metrics_ssim_400",
        size: "400x400 RGB, f32 direct 11x11 window",
        repeats: 5,
        setup: Box::new(|| {
            let n = 400 * 400 * 3;
            let a: Vec<f64> = (0..n).map(|i| ((i * 7919) % 255) as f64 / 255.0).collect();
            let b: Vec<f64> = (0..n)
                .map(|i| ((i * 104_729) % 255) as f64 / 255.0)
                .collect();
            Box::new(move || {
                std::hint::black_box(::eval::image_metrics::ssim_torch_f32(&a, &b, 400, 400));
            })
        }),
    });
    list.push(Benchmark {
        name: "synth_20x256",
        size: "torus knot, 20 views 256x256, 2x2 rays/pixel",
        repeats: 3,
        setup: Box::new(|| {
            let knot = shapes::builtin_shape("torus-knot").unwrap_or_default();
            let out = std::env::temp_dir().join("toposurfel-bench-synth");
            let options = SynthOptions {
                train_views: 20,
                test_views: 0,
                resolution: 256,
                ..SynthOptions::default()
            };
            Box::new(move || {
                if let Err(e) = synthesize(&knot, &options, &out) {
                    eprintln!("synth_20x256: {e}");
                }
            })
        }),
    });
}
