//! Training for toposurfel: model state, Adam with schedules, losses (L1, SSIM, scale, single- and
//! multi-view, mesh), density control, warm-up, re-initialisation, co-evolution, checkpoints and
//! the resolved configuration.

pub mod losses;

pub use losses::{psnr, ssim};
pub mod backend;
pub mod checkpoint;
pub mod config;
pub mod cpu_backend;
pub mod density;
pub mod error;
pub mod exposure;
pub mod extract;
pub mod init;
pub mod model;
pub mod neighbour_report;
pub mod stage2;
pub mod step;
pub mod synthetic;
pub mod trainer;
pub mod warmup;

pub use backend::{Backend, BackendFactory, StepOutcome, StepPlan};
pub use config::{Clusters, MeshConfig, Preset, TrainConfig, TsdfDepth};
pub use cpu_backend::CpuBackend;
pub use error::TrainError;
pub use model::Model;
pub use trainer::{StepReport, Trainer, TrainerState};
pub use warmup::{from_warmup, resume, warmup, RunOptions, RunSummary};
