//! The `toposurfel` command line: the only place that knows about files and flags at once.
//! Each subcommand lives in its own module under `commands/`; library errors are reported here
//! with the file and the reason, and the process exits with status 1.

mod benches;
mod commands;

use clap::{Parser, Subcommand};

/// Surface reconstruction from posed photographs with Gaussian surfels and a differentiable
/// proxy mesh (TopoSurfel).
#[derive(Parser)]
#[command(name = "toposurfel", version, about, long_about = None)]
struct Cli {
    /// Worker threads (default: all cores). Same seed and thread count give the same result.
    #[arg(long, global = true)]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

// The train variant carries every training flag; the enum is parsed once per process, so its
// size is irrelevant.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
enum Command {
    /// Print what a scene folder contains: cameras, images, points, bounds.
    Info(commands::info::Args),
    /// Train surfels and a mesh from a scene.
    Train(commands::train::Args),
    /// Fuse a trained model's rendered depth into a TSDF mesh.
    Extract(commands::extract::Args),
    /// Render surfels into every camera of a scene split.
    Render(commands::render::Args),
    /// Write an HTML report of a train run: charts, renders, the mesh, scores, configuration.
    Report(commands::report::Args),
    /// Oriented points -> differentiable Poisson solve -> marching-cubes mesh.
    Poisson(commands::poisson::Args),
    /// Score a mesh against ground truth (Chamfer, DTU protocol, F1).
    Eval(commands::eval::Args),
    /// PSNR and SSIM between predicted and ground-truth images.
    Metrics(commands::metrics::Args),
    /// Render a scene with known geometry from a mesh or a built-in shape.
    Synth(commands::synth::Args),
    /// Texture a mesh from the training images (UV atlas + optimised texture, CPU only):
    /// a textured OBJ, test renders and their PSNR/SSIM.
    Texture(commands::texture::Args),
    /// Run named benchmarks and print JSON.
    Bench(commands::bench::Args),
}

fn main() {
    commands::backend::ensure_runtime_dir();
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    if let Some(n) = cli.threads {
        if let Err(e) = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
        {
            eprintln!("error: cannot start {n} threads: {e}");
            std::process::exit(1);
        }
    }
    // A bad instruction-set override is refused here, before any kernel falls back silently.
    if let Err(e) = splat::simd::from_env() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
    let result = match cli.command {
        Command::Info(a) => commands::info::run(a),
        Command::Train(a) => commands::train::run(a),
        Command::Extract(a) => commands::extract::run(a),
        Command::Render(a) => commands::render::run(a),
        Command::Report(a) => commands::report::run(a),
        Command::Poisson(a) => commands::poisson::run(a),
        Command::Eval(a) => commands::eval::run(a),
        Command::Metrics(a) => commands::metrics::run(a),
        Command::Synth(a) => commands::synth::run(a),
        Command::Texture(a) => commands::texture::run(a),
        Command::Bench(a) => commands::bench::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {}", error_chain(&e));
        std::process::exit(1);
    }
}

/// The error and its causes joined with ": ", skipping a cause whose text the message already
/// contains (library errors often print their source themselves, so `{:#}` would repeat it).
fn error_chain(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let part = cause.to_string();
        if text.contains(&part) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&part);
    }
    text
}
