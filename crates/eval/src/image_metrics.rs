//! Image metrics as 3DGS/2DGS `metrics.py` computes them: images read as RGB in [0, 1] (8-bit
//! values / 255; an alpha channel is dropped, not composited, as `to_tensor(img)[:3]` does), PSNR
//! over every pixel and channel, SSIM of the 3DGS variant. Folders are compared image by image,
//! matched by file name, and summarised by the mean over images.
//!
//! Why SSIM has its own kernel here rather than `train::losses::ssim`: the reported numbers come
//! from PyTorch's float32 convolution, and `sigma^2 = E[x^2] - mu^2` cancels badly where images
//! are flat near 1 (the white background of object scenes): on the fixture the exact SSIM is
//! 0.910685 while torch reports 0.910863. Reproducing the papers' numbers (to 1e-4) needs the same
//! arithmetic: f32 throughout, the 11x11 window applied directly (not separably) with fused
//! multiply-adds in row-major tap order, as oneDNN's depthwise convolution does on the CPU. This
//! kernel gives 0.910794 on the fixture; the training loss keeps its more accurate kernel.

use crate::error::EvalError;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// An RGB image with values in [0, 1], row-major interleaved.
#[derive(Clone, Debug)]
pub struct RgbImage {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f64>,
}

/// Scores of one image pair.
#[derive(Clone, Debug, Serialize)]
pub struct ImageScores {
    pub name: String,
    pub psnr: f64,
    pub ssim: f64,
}

/// Scores per image and their means.
#[derive(Clone, Debug, Serialize)]
pub struct MetricsReport {
    pub psnr: f64,
    pub ssim: f64,
    pub images: Vec<ImageScores>,
}

/// Reads an image file as RGB in [0, 1] (alpha dropped; 16-bit images scaled by 1/65535).
pub fn load_rgb(path: &Path) -> Result<RgbImage, EvalError> {
    let img = image::open(path).map_err(|e| EvalError::File {
        path: path.to_path_buf(),
        reason: format!("cannot read image: {e}"),
    })?;
    let rgb = img.to_rgb32f();
    Ok(RgbImage {
        width: rgb.width() as usize,
        height: rgb.height() as usize,
        data: rgb.as_raw().iter().map(|&v| f64::from(v)).collect(),
    })
}

/// PSNR in dB, `20 log10(1 / sqrt(MSE))` over C, H, W (infinite for identical images).
pub fn psnr(a: &[f64], b: &[f64]) -> f64 {
    let sse: f64 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
    -10.0 * (sse / a.len() as f64).log10()
}

/// The 11x11 Gaussian window (sigma 1.5) as 3DGS builds it in f32: taps normalised by their f32
/// sum, the 2D window the outer product.
fn window_f32() -> [[f32; 11]; 11] {
    let g: [f32; 11] = std::array::from_fn(|k| {
        let x = k as f64 - 5.0;
        (-x * x / (2.0 * 1.5 * 1.5)).exp() as f32
    });
    let sum = g.iter().fold(0.0f32, |s, &v| s + v);
    let g = g.map(|v| v / sum);
    std::array::from_fn(|i| std::array::from_fn(|j| g[i] * g[j]))
}

/// Mean SSIM (3DGS variant: zero padding, C1 = 0.01^2, C2 = 0.03^2) of two RGB interleaved
/// images in [0, 1], computed in f32 the way PyTorch's CPU convolution does (see the module docs).
pub fn ssim_torch_f32(a: &[f64], b: &[f64], width: usize, height: usize) -> f64 {
    use rayon::prelude::*;
    let w = window_f32();
    let (c1, c2) = (0.01f64.powi(2) as f32, 0.03f64.powi(2) as f32);
    let mut total = 0.0f64;
    for c in 0..3 {
        let plane = |img: &[f64]| -> Vec<f32> {
            img.iter().skip(c).step_by(3).map(|&v| v as f32).collect()
        };
        let (pa, pb) = (plane(a), plane(b));
        let aa: Vec<f32> = pa.iter().map(|v| v * v).collect();
        let bb: Vec<f32> = pb.iter().map(|v| v * v).collect();
        let ab: Vec<f32> = pa.iter().zip(&pb).map(|(x, y)| x * y).collect();
        total += (0..height)
            .into_par_iter()
            .map(|y| {
                let mut row = 0.0f64;
                for x in 0..width {
                    let mut m = [0.0f32; 5];
                    for (i, wrow) in w.iter().enumerate() {
                        let Some(yy) = (y + i).checked_sub(5).filter(|&v| v < height) else {
                            continue;
                        };
                        for (j, &wij) in wrow.iter().enumerate() {
                            let Some(xx) = (x + j).checked_sub(5).filter(|&v| v < width) else {
                                continue;
                            };
                            let k = yy * width + xx;
                            for (acc, src) in m.iter_mut().zip([&pa, &pb, &aa, &bb, &ab]) {
                                *acc = src[k].mul_add(wij, *acc);
                            }
                        }
                    }
                    let [mu1, mu2, e11, e22, e12] = m;
                    let (mu1_sq, mu2_sq, mu1_mu2) = (mu1 * mu1, mu2 * mu2, mu1 * mu2);
                    let (s1, s2, s12) = (e11 - mu1_sq, e22 - mu2_sq, e12 - mu1_mu2);
                    let num = (2.0 * mu1_mu2 + c1) * (2.0 * s12 + c2);
                    let den = (mu1_sq + mu2_sq + c1) * (s1 + s2 + c2);
                    row += f64::from(num / den);
                }
                row
            })
            .sum::<f64>();
    }
    total / (3 * width * height) as f64
}

/// Scores one pair; `name` labels it in errors and in the report.
pub fn score_pair(name: &str, pred: &RgbImage, gt: &RgbImage) -> Result<ImageScores, EvalError> {
    if (pred.width, pred.height) != (gt.width, gt.height) {
        return Err(EvalError::BadInput {
            what: name.to_string(),
            reason: format!(
                "predicted image is {}x{}, ground truth is {}x{}",
                pred.width, pred.height, gt.width, gt.height
            ),
        });
    }
    Ok(ImageScores {
        name: name.to_string(),
        psnr: psnr(&pred.data, &gt.data),
        ssim: ssim_torch_f32(&pred.data, &gt.data, gt.width, gt.height),
    })
}

fn is_image(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
}

/// The image files of a folder, sorted by name.
fn list_images(dir: &Path) -> Result<Vec<PathBuf>, EvalError> {
    let entries = std::fs::read_dir(dir).map_err(|e| EvalError::File {
        path: dir.to_path_buf(),
        reason: format!("cannot list folder: {e}"),
    })?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.is_file() && is_image(p))
        .collect();
    files.sort();
    Ok(files)
}

/// Compares two image files, or every image of folder `pred` with the file of the same name in
/// folder `gt`.
pub fn compare_paths(pred: &Path, gt: &Path) -> Result<MetricsReport, EvalError> {
    let pairs: Vec<(String, PathBuf, PathBuf)> = if pred.is_dir() {
        if !gt.is_dir() {
            return Err(EvalError::File {
                path: gt.to_path_buf(),
                reason: "must be a folder when the prediction is a folder".to_string(),
            });
        }
        let files = list_images(pred)?;
        if files.is_empty() {
            return Err(EvalError::File {
                path: pred.to_path_buf(),
                reason: "no PNG or JPEG images in the folder".to_string(),
            });
        }
        files
            .into_iter()
            .map(|p| {
                let name = p.file_name().map(|n| n.to_string_lossy().into_owned());
                let name = name.unwrap_or_default();
                let g = gt.join(&name);
                if !g.is_file() {
                    return Err(EvalError::File {
                        path: g,
                        reason: format!("missing: no ground truth for predicted image {name}"),
                    });
                }
                Ok((name, p, g))
            })
            .collect::<Result<_, _>>()?
    } else {
        let name = pred.file_name().map(|n| n.to_string_lossy().into_owned());
        vec![(
            name.unwrap_or_default(),
            pred.to_path_buf(),
            gt.to_path_buf(),
        )]
    };
    let mut images = Vec::with_capacity(pairs.len());
    for (name, p, g) in pairs {
        images.push(score_pair(&name, &load_rgb(&p)?, &load_rgb(&g)?)?);
    }
    let n = images.len() as f64;
    Ok(MetricsReport {
        psnr: images.iter().map(|s| s.psnr).sum::<f64>() / n,
        ssim: images.iter().map(|s| s.ssim).sum::<f64>() / n,
        images,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reproduces_the_reference_metrics_fixture() {
        let Some(dir) = scene::test_data::data_path(
            "reproduces_the_reference_metrics_fixture",
            "image_metric_fixture",
        ) else {
            return;
        };
        let r = compare_paths(
            &dir.join("render_blur1_noise3.png"),
            &dir.join("gt_lego_test_r0_white.png"),
        )
        .expect("fixture");
        assert!((r.psnr - 28.959_293).abs() < 1e-4, "{r:?}");
        assert!((r.ssim - 0.910_863).abs() < 1e-4, "{r:?}");
        // The f32 kernel against the exact (f64) SSIM of the same images: only cancellation.
        let (a, b) = (
            load_rgb(&dir.join("render_blur1_noise3.png")).expect("png"),
            load_rgb(&dir.join("gt_lego_test_r0_white.png")).expect("png"),
        );
        let exact = train::losses::ssim::ssim_generic(&a.data, &b.data, 400, 400, 3);
        assert!(
            (exact - 0.910_685).abs() < 2e-6 && (r.ssim - exact).abs() < 2e-4,
            "{exact}"
        );
    }

    #[test]
    fn folders_match_by_name_and_sizes_must_agree() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (pred, gt) = (dir.path().join("pred"), dir.path().join("gt"));
        std::fs::create_dir_all(&pred).expect("mkdir");
        std::fs::create_dir_all(&gt).expect("mkdir");
        let grey = |v: u8, w: u32| image::RgbImage::from_pixel(w, 8, image::Rgb([v, v, v]));
        grey(100, 8).save(pred.join("a.png")).expect("png");
        grey(110, 8).save(gt.join("a.png")).expect("png");
        grey(50, 8).save(pred.join("b.png")).expect("png");
        grey(50, 8).save(gt.join("b.png")).expect("png");
        let r = compare_paths(&pred, &gt).expect("valid");
        assert_eq!(r.images.len(), 2);
        // A uniform error of 10/255: PSNR = 20 log10(25.5).
        assert!((r.images[0].psnr - 20.0 * 25.5f64.log10()).abs() < 1e-5);
        assert!(r.images[1].psnr.is_infinite() && (r.images[1].ssim - 1.0).abs() < 1e-12);
        grey(50, 9).save(gt.join("b.png")).expect("png");
        let e = compare_paths(&pred, &gt).expect_err("size mismatch");
        assert!(e.to_string().contains("9x8"), "{e}");
        grey(50, 8).save(pred.join("c.png")).expect("png");
        let e = compare_paths(&pred, &gt).expect_err("unmatched");
        assert!(e.to_string().contains("c.png"), "{e}");
    }
}
