//! Training losses, each a forward and an explicit backward over flat HWC buffers, checked by
//! finite differences in f64.

pub mod depth_normal;
pub mod multiview;
pub mod photometric;
pub mod scale;
pub mod ssim;

pub use depth_normal::{depth_normal_loss, edge_weight};
pub use photometric::{l1, rgb_loss, RgbLoss};
pub use scale::scale_loss;
pub use ssim::{psnr, ssim, ssim_backward, ssim_generic};
