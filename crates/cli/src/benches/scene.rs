//! Scene-loading benchmarks: the beer capture (71 JPEGs 720x1280, SIMPLE_RADIAL, undistorted and
//! area-downscaled) at `-r 2`, full load and cameras only. Registered only when the shared data is
//! present.

use ::scene::{load_cameras, load_scene, LoadOptions};
use eval::bench::Benchmark;

pub fn register(list: &mut Vec<Benchmark>) {
    let Some(root) = ::scene::test_data::data_dir().map(|d| d.join("colmap_beer")) else {
        return;
    };
    if !root.is_dir() {
        return;
    }
    let opts = LoadOptions {
        resolution: 2,
        ..LoadOptions::default()
    };
    let (r, o) = (root.clone(), opts.clone());
    list.push(Benchmark {
        name: "load_beer_r2",
        size: "71 JPEG 720x1280 -> 360x640",
        repeats: 3,
        setup: Box::new(move || {
            let (r, o) = (r.clone(), o.clone());
            Box::new(move || {
                // A failure here is a broken data folder: report it, the timing is meaningless.
                if let Err(e) = load_scene(&r, &o) {
                    eprintln!("load_beer_r2: {e}");
                }
            })
        }),
    });
    list.push(Benchmark {
        name: "load_beer_cameras",
        size: "71 cameras, 4414 points",
        repeats: 5,
        setup: Box::new(move || {
            let (r, o) = (root.clone(), opts.clone());
            Box::new(move || {
                if let Err(e) = load_cameras(&r, &o) {
                    eprintln!("load_beer_cameras: {e}");
                }
            })
        }),
    });
}
