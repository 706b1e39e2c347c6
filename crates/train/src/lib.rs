//! Training for toposurfel: model state, Adam with schedules, losses (L1, SSIM, scale, single- and
//! multi-view, mesh), density control, warm-up, re-initialisation, co-evolution, checkpoints and
//! the resolved configuration.
