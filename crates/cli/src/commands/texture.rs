//! `toposurfel texture`: mesh-based novel-view synthesis. UV-unwraps a mesh (by default a run's
//! `OUT/mesh/final.ply`), bakes the training images into a texture, optimises only the texels
//! against them (see the `texture` crate), and writes a textured mesh a user can open
//! (`DIR/mesh.obj` + `mesh.mtl` + `texture.png`), the test renders (`DIR/test/NAME.png`) and their
//! PSNR/SSIM (`DIR/metrics.json`, scored on 8-bit images as `render -m` does). CPU only.
//!
//! With `-m OUT` the run's scene (`OUT/source.json`, or `-s`), resolution, split and background
//! (`OUT/config.json`) are used; without it, `--mesh`, `-s` and `-o` are required and the scene is
//! loaded with `-r`, `--eval` and `--bg`.

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use scene::LoadOptions;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;
use texture::bake::bake;
use texture::fetch::{render, to_8bit, view_fetch, ViewFetch};
use texture::optimise::TrainView;
use texture::{AtlasOptions, OptimiseOptions};

/// Flags of `toposurfel texture` (CPU only).
#[derive(clap::Args)]
pub struct Args {
    /// A `train` output folder: its OUT/mesh/final.ply, scene, resolution and background.
    #[arg(short = 'm', long)]
    pub model: Option<PathBuf>,
    /// Scene folder (default with -m: the folder the run recorded).
    #[arg(short = 's', long = "source", required_unless_present = "model")]
    pub source: Option<PathBuf>,
    /// Mesh to texture (.ply or .obj; default with -m: OUT/mesh/final.ply).
    #[arg(long, required_unless_present = "model")]
    pub mesh: Option<PathBuf>,
    /// Texture side in texels: a power of two, 16 to 16384.
    #[arg(long, default_value_t = 2048)]
    pub size: u32,
    /// Optimisation steps (one training view each); 0 keeps the initial projection.
    #[arg(long, default_value_t = 3000)]
    pub iterations: usize,
    /// Initial Adam learning rate of the texels (values in [0, 1]); decays to 1% by the end.
    #[arg(long, default_value_t = 0.005)]
    pub lr: f32,
    /// Weight of D-SSIM in the loss (0: L1 only).
    #[arg(long, default_value_t = 0.2)]
    pub lambda_ssim: f32,
    /// Empty texels around each UV chart (default: 2, 4 from --size 2048 on).
    #[arg(long)]
    pub padding: Option<u32>,
    /// Output folder (default with -m: OUT/texture).
    #[arg(short = 'o', long, required_unless_present = "model")]
    pub output: Option<PathBuf>,
    /// Without -m: downscale (1, 2, 4, 8, -1 or a width cap), as `train -r`.
    #[arg(short = 'r', long, default_value_t = 1, allow_hyphen_values = true)]
    pub resolution: i32,
    /// Without -m: hold out every 8th image as the test split (COLMAP, DTU, instant-ngp).
    #[arg(long)]
    pub eval: bool,
    /// Without -m: background colour `r,g,b` in [0, 1] (RGBA images are composited over it,
    /// pixels that see no face get it).
    #[arg(long, value_parser = super::parse_rgb, default_value = "1,1,1")]
    pub bg: [f32; 3],
    /// Memory the command may use, GiB (default: what the system reports available); larger
    /// jobs are refused before any work.
    #[arg(long)]
    pub max_memory: Option<f64>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// What to texture, resolved from the flags and, with -m, the run's files.
struct Job {
    mesh: PathBuf,
    source: PathBuf,
    output: PathBuf,
    options: LoadOptions,
}

fn resolve(args: &Args) -> anyhow::Result<Job> {
    let Some(model) = &args.model else {
        let (Some(mesh), Some(source), Some(output)) = (&args.mesh, &args.source, &args.output)
        else {
            anyhow::bail!("give --mesh, -s and -o, or -m with a train output folder");
        };
        return Ok(Job {
            mesh: mesh.clone(),
            source: source.clone(),
            output: output.clone(),
            options: LoadOptions {
                resolution: args.resolution,
                eval: args.eval,
                background: args.bg,
                ..LoadOptions::default()
            },
        });
    };
    let config = super::run_config::read(model)?;
    Ok(Job {
        mesh: args
            .mesh
            .clone()
            .unwrap_or_else(|| model.join("mesh").join("final.ply")),
        source: super::run_source::resolve(model, args.source.as_deref())?,
        output: args.output.clone().unwrap_or_else(|| model.join("texture")),
        options: config.load_options(),
    })
}

/// `MemAvailable` of /proc/meminfo in bytes, if readable.
fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

fn gib(bytes: u64) -> f64 {
    bytes as f64 / (1u64 << 30) as f64
}

/// A file stem safe to write: the camera name without folders or extension.
fn stem(name: &str) -> String {
    let base = Path::new(name)
        .file_stem()
        .map_or_else(|| name.to_string(), |s| s.to_string_lossy().into_owned());
    base.replace(['/', '\\'], "_")
}

fn rgb_image(pixels: &[u8], width: usize, height: usize) -> eval::image_metrics::RgbImage {
    eval::image_metrics::RgbImage {
        width,
        height,
        data: pixels.iter().map(|&p| f64::from(p) / 255.0).collect(),
    }
}

fn progress_bar(len: u64) -> Option<ProgressBar> {
    if !std::io::stderr().is_terminal() {
        return None;
    }
    let b = ProgressBar::new(len);
    b.set_style(
        ProgressStyle::with_template(
            "{bar:30} {pos}/{len} [{elapsed_precise} < {eta_precise}] {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    Some(b)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let started = Instant::now();
    let job = resolve(&args)?;
    texture::check_size(args.size).with_context(|| format!("--size {}", args.size))?;
    if !(args.lr.is_finite() && args.lr > 0.0) {
        anyhow::bail!("--lr {}: must be finite and > 0", args.lr);
    }
    if !(0.0..=1.0).contains(&args.lambda_ssim) {
        anyhow::bail!("--lambda-ssim {}: must be in [0, 1]", args.lambda_ssim);
    }
    let mesh = mesh::io::read_mesh(&job.mesh)
        .with_context(|| format!("reading mesh {}", job.mesh.display()))?;
    if mesh.triangles.is_empty() {
        anyhow::bail!(
            "{}: the mesh has no faces ({} vertices); nothing to texture",
            job.mesh.display(),
            mesh.positions.len()
        );
    }
    let cameras = scene::load_cameras(&job.source, &job.options)
        .with_context(|| format!("loading scene {}", job.source.display()))?;
    if cameras.train.is_empty() {
        anyhow::bail!("{}: the scene has no training views", job.source.display());
    }
    // Refuse up front what cannot fit: texture buffers, the fetches and the decoded images.
    let pixels = |v: &[scene::ViewSource]| -> u64 {
        v.iter()
            .map(|s| u64::from(s.camera.width) * u64::from(s.camera.height))
            .sum()
    };
    let (train_px, test_px) = (pixels(&cameras.train), pixels(&cameras.test));
    let needed = texture::memory_estimate(args.size, train_px) + (train_px + test_px) * 12;
    let limit = match args.max_memory {
        Some(g) if g.is_finite() && g > 0.0 => Some((g * (1u64 << 30) as f64) as u64),
        Some(g) => anyhow::bail!("--max-memory {g}: must be finite and > 0"),
        None => available_memory(),
    };
    if let Some(available) = limit {
        if needed > available {
            anyhow::bail!(
                "--size {}: texturing {} needs about {:.1} GiB (texture buffers and {} training \
                 images), more than the {:.1} GiB available; use a smaller --size or -r",
                args.size,
                job.mesh.display(),
                gib(needed),
                cameras.train.len(),
                gib(available)
            );
        }
    }
    let padding = args
        .padding
        .unwrap_or(if args.size >= 2048 { 4 } else { 2 });
    let t = Instant::now();
    let atlas = texture::unwrap(
        &mesh.positions,
        &mesh.triangles,
        &AtlasOptions {
            size: args.size,
            padding,
        },
    )
    .with_context(|| format!("unwrapping {}", job.mesh.display()))?;
    let unwrap_s = t.elapsed().as_secs_f64();
    eprintln!(
        "atlas: {} charts on {}x{} texels ({:.1} s)",
        atlas.charts, args.size, args.size, unwrap_s
    );
    let source = job.source.clone();
    let scene = cameras
        .decode()
        .with_context(|| format!("decoding images of {}", source.display()))?;
    let background = job.options.background;
    // Near plane: a small fraction of the mesh's size (faces crossing it are dropped).
    let near = mesh.bounds().map_or(1e-4, |(lo, hi)| {
        let d: f64 = (0..3).map(|a| f64::from(hi[a] - lo[a]).powi(2)).sum();
        (1e-4 * d.sqrt()).max(1e-9)
    });
    let t = Instant::now();
    let fetch_of = |v: &scene::View| -> anyhow::Result<ViewFetch> {
        let fetch = view_fetch(&mesh.positions, &mesh.triangles, &atlas, &v.camera, near)
            .with_context(|| {
                format!("rasterising {} into {}", job.mesh.display(), v.camera.name)
            })?;
        Ok(fetch)
    };
    let train_fetch: Vec<ViewFetch> = scene.train.iter().map(fetch_of).collect::<Result<_, _>>()?;
    let seen: usize = train_fetch.iter().map(ViewFetch::len).sum();
    if seen == 0 {
        anyhow::bail!(
            "{}: no training view of {} sees the mesh (is it in the scene's coordinates?)",
            job.mesh.display(),
            source.display()
        );
    }
    let fetch_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let pairs: Vec<(&ViewFetch, &[f32])> = train_fetch
        .iter()
        .zip(&scene.train)
        .map(|(f, v)| (f, v.image.data.as_slice()))
        .collect();
    let baked = bake(&pairs, args.size, background);
    let bake_s = t.elapsed().as_secs_f64();
    let mut tex = baked.texture;
    let views: Vec<TrainView<'_>> = train_fetch
        .iter()
        .zip(&scene.train)
        .map(|(f, v)| TrainView {
            name: &v.camera.name,
            fetch: f,
            image: &v.image.data,
        })
        .collect();
    std::fs::create_dir_all(job.output.join("test"))
        .with_context(|| format!("creating {}", job.output.join("test").display()))?;
    let log_path = job.output.join("log.jsonl");
    let mut log = std::io::BufWriter::new(
        std::fs::File::create(&log_path)
            .with_context(|| format!("writing {}", log_path.display()))?,
    );
    let bar = progress_bar(args.iterations as u64);
    let t = Instant::now();
    let mut log_error = None;
    let report = texture::optimise(
        &mut tex,
        &baked.set,
        &views,
        &OptimiseOptions {
            iterations: args.iterations,
            lr: args.lr,
            lambda_ssim: args.lambda_ssim,
            background,
            seed: args.seed,
        },
        &mut |it, loss| {
            if let Some(b) = &bar {
                b.set_position(it as u64 + 1);
                if it % 10 == 0 {
                    b.set_message(format!("loss {loss:.4}"));
                }
            }
            if it % 10 == 0 || it + 1 == args.iterations {
                let line = serde_json::json!({ "iteration": it, "loss": loss });
                if let Err(e) = writeln!(log, "{line}") {
                    log_error.get_or_insert(e);
                }
            }
        },
    )
    .with_context(|| format!("optimising the texture of {}", job.mesh.display()))?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    if let Some(e) = log_error {
        return Err(e).with_context(|| format!("writing {}", log_path.display()));
    }
    log.flush()
        .with_context(|| format!("writing {}", log_path.display()))?;
    let optimise_s = t.elapsed().as_secs_f64();
    texture::obj::write_textured_mesh(&job.output, &mesh.positions, &atlas, &tex)?;
    // Test views: render, save, score on 8-bit images.
    let mut scores = Vec::with_capacity(scene.test.len());
    for v in &scene.test {
        let cam = &v.camera;
        let fetch = fetch_of(v)?;
        let mut out = vec![0.0f32; 3 * fetch.width * fetch.height];
        render(&fetch, &tex.data, background, &mut out);
        let (pred, gt) = (to_8bit(&out), to_8bit(&v.image.data));
        let name = stem(&cam.name);
        let png = job.output.join("test").join(format!("{name}.png"));
        image::save_buffer(
            &png,
            &pred,
            cam.width,
            cam.height,
            image::ExtendedColorType::Rgb8,
        )
        .with_context(|| format!("writing {}", png.display()))?;
        let (w, h) = (cam.width as usize, cam.height as usize);
        scores.push(eval::image_metrics::score_pair(
            &name,
            &rgb_image(&pred, w, h),
            &rgb_image(&gt, w, h),
        )?);
    }
    let n = scores.len() as f64;
    let mean = |f: fn(&eval::image_metrics::ImageScores) -> f64| {
        (!scores.is_empty()).then(|| scores.iter().map(f).sum::<f64>() / n)
    };
    let metrics = serde_json::json!({
        "mesh": job.mesh,
        "scene": source,
        "split": "test",
        "views": scores.len(),
        "psnr": mean(|s| s.psnr),
        "ssim": mean(|s| s.ssim),
        "images": scores,
        "texture": {
            "size": args.size,
            "charts": atlas.charts,
            "padding": padding,
            "texels_constrained": baked.set.iter().filter(|&&s| s).count(),
        },
        "optimisation": {
            "iterations": report.iterations,
            "lr": args.lr,
            "lambda_ssim": args.lambda_ssim,
            "first_epoch_loss": report.first_epoch_loss,
            "last_epoch_loss": report.last_epoch_loss,
            "train_views": views.len(),
        },
        "seconds": {
            "unwrap": unwrap_s,
            "fetch": fetch_s,
            "bake": bake_s,
            "optimise": optimise_s,
            "total": started.elapsed().as_secs_f64(),
        },
    });
    let path = job.output.join("metrics.json");
    std::fs::write(&path, serde_json::to_string_pretty(&metrics)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    println!(
        "{}",
        serde_json::to_string_pretty(&serde_json::json!({
            "psnr": metrics["psnr"],
            "ssim": metrics["ssim"],
            "views": scores.len(),
            "obj": job.output.join(texture::obj::OBJ_NAME),
            "metrics": path,
        }))?
    );
    Ok(())
}
