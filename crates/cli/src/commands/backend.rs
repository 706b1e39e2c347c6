//! `--backend auto|cpu|wgpu` of `train`: where the warm-up's iterations run. `auto` takes wgpu
//! only on a hardware adapter and only for settings the wgpu trainer runs; otherwise the CPU,
//! with the reason printed, so the choice is never silent. An explicit `wgpu` runs on whatever
//! adapter exists (lavapipe included) and refuses unsupported settings by name.

use train::device::{unsupported, DeviceFactory};
use train::neighbour_report::NeighbourReport;
use train::TrainConfig;

/// Where the warm-up runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// wgpu on a hardware GPU when one exists and the settings are supported there, else cpu.
    Auto,
    /// This machine's CPU cores (rayon).
    Cpu,
    /// The GPU through wgpu (Vulkan, Metal or DX12; a software adapter such as lavapipe too).
    Wgpu,
}

/// The device factory for `backend` on `scene` with `config` (`None`: the CPU), after printing
/// the choice on stderr.
pub fn choose(
    backend: Backend,
    scene: &scene::Scene,
    config: &TrainConfig,
) -> anyhow::Result<Option<DeviceFactory>> {
    let factory: DeviceFactory = gpu::warmup::GpuWarmup::open;
    let stage2 = if config.stage2.no_mesh_loop {
        ""
    } else {
        "; stage 2 (the mesh loop), the final mesh and the evaluation run on the cpu"
    };
    match backend {
        Backend::Cpu => {
            eprintln!("backend: cpu");
            Ok(None)
        }
        Backend::Wgpu => {
            eprintln!("backend: wgpu for the warm-up{stage2}");
            Ok(Some(factory))
        }
        Backend::Auto => {
            let active = NeighbourReport::new(scene, config).views_with_neighbours > 0;
            let why_not = match gpu::GpuContext::new() {
                Err(e) => Some(format!("no usable GPU adapter ({e})")),
                Ok(ctx) if ctx.is_software() => Some(format!(
                    "the only adapter is a software one, {} (--backend wgpu runs on it anyway)",
                    ctx.describe()
                )),
                Ok(_) => unsupported(config, active),
            };
            match why_not {
                Some(why) => {
                    eprintln!("backend: cpu (auto: {why})");
                    Ok(None)
                }
                None => {
                    eprintln!(
                        "backend: wgpu (auto: hardware adapter found) for the warm-up{stage2}"
                    );
                    Ok(Some(factory))
                }
            }
        }
    }
}
