//! `--backend auto|cpu|wgpu` of `train`: where the training iterations run. `auto` takes wgpu
//! only on a hardware adapter, otherwise the CPU, with the reason printed, so the choice is never
//! silent. An explicit `wgpu` runs on whatever adapter exists (lavapipe included).

use train::BackendFactory;

/// Where the warm-up runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// wgpu on a hardware GPU when one exists, else cpu.
    Auto,
    /// This machine's CPU cores (rayon).
    Cpu,
    /// The GPU through wgpu (Vulkan, Metal or DX12; a software adapter such as lavapipe too).
    Wgpu,
}

/// The backend factory for `backend` (`None`: the CPU), after printing the choice on stderr.
pub fn choose(backend: Backend) -> anyhow::Result<Option<BackendFactory>> {
    let factory: BackendFactory = gpu_backend::WgpuBackend::open;
    let rest = "; the final mesh and the evaluation run on the cpu";
    match backend {
        Backend::Cpu => {
            eprintln!("backend: cpu ({})", splat::simd::level().name());
            Ok(None)
        }
        Backend::Wgpu => {
            eprintln!("backend: wgpu{rest}");
            Ok(Some(factory))
        }
        Backend::Auto => {
            let why_not = match gpu::GpuContext::new() {
                Err(e) => Some(format!("no usable GPU adapter ({e})")),
                Ok(ctx) if ctx.is_software() => Some(format!(
                    "the only adapter is a software one, {} (--backend wgpu runs on it anyway)",
                    ctx.describe()
                )),
                Ok(_) => None,
            };
            match why_not {
                Some(why) => {
                    eprintln!("backend: cpu (auto: {why})");
                    Ok(None)
                }
                None => {
                    eprintln!("backend: wgpu (auto: hardware adapter found){rest}");
                    Ok(Some(factory))
                }
            }
        }
    }
}

/// Mesa's Vulkan drivers print `error: XDG_RUNTIME_DIR is invalid or not set in the environment.`
/// on every device open without a runtime directory (containers, ssh sessions), a line that
/// reads like one of ours. Gives the process a private one (mode 0700 under the temp dir) when
/// the environment has none; called first thing in `main`, before any thread starts.
pub fn ensure_runtime_dir() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_some() {
        return;
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let user = std::env::var("USER").unwrap_or_else(|_| "user".into());
        let dir = std::env::temp_dir().join(format!("toposurfel-xdg-{user}"));
        let private = std::fs::create_dir_all(&dir).is_ok()
            && std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).is_ok();
        if private {
            std::env::set_var("XDG_RUNTIME_DIR", &dir);
        }
    }
}
