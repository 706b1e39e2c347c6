//! Turns [`ViewSource`]s into [`View`]s: decode (in parallel over views), check the size against
//! the lens, composite alpha over the background, downscale with the area filter, undistort to
//! the ideal pinhole. Masks go through the same resampling so they stay aligned with their image.

use crate::dataset::{ImageGray, ImageRgb, View};
use crate::error::SceneError;
use crate::images;
use crate::load::ViewSource;
use crate::resample::{self, Plane};
use rayon::prelude::*;

fn check_size(
    plane: &Plane,
    source: &ViewSource,
    path: &std::path::Path,
) -> Result<(), SceneError> {
    let lens = &source.lens;
    if (plane.width, plane.height) == (lens.width, lens.height) {
        return Ok(());
    }
    Err(SceneError::InconsistentSize {
        path: path.to_path_buf(),
        what: format!("the camera of '{}'", source.camera.name),
        expected_width: lens.width,
        expected_height: lens.height,
        found_width: plane.width,
        found_height: plane.height,
    })
}

/// Downscales, then undistorts, a plane to the view's camera. Downscaling first makes the
/// bilinear undistortion run at the target size (16x fewer pixels at `-r 4`); the distortion is
/// defined in normalised coordinates, so the lens only needs its intrinsics scaled.
fn to_camera(plane: Plane, source: &ViewSource) -> Plane {
    let (w, h) = (source.camera.width, source.camera.height);
    let plane = resample::resize_area(plane, w, h);
    let lens = &source.lens;
    let (sx, sy) = (
        f64::from(w) / f64::from(lens.width),
        f64::from(h) / f64::from(lens.height),
    );
    let scaled = crate::distortion::LensModel {
        width: w,
        height: h,
        fx: lens.fx * sx,
        fy: lens.fy * sy,
        cx: lens.cx * sx,
        cy: lens.cy * sy,
        ..lens.clone()
    };
    resample::undistort(plane, &scaled)
}

/// Decodes one view.
pub fn decode_view(source: &ViewSource, background: [f32; 3]) -> Result<View, SceneError> {
    let images::Decoded { mut rgb, alpha } = images::decode(&source.image)?;
    check_size(&rgb, source, &source.image)?;
    if let Some(a) = &alpha {
        images::composite(&mut rgb, a, background);
    }
    let mask = match &source.mask {
        Some(path) => {
            let m = images::decode_mask(path)?;
            check_size(&m, source, path)?;
            Some(m)
        }
        None => alpha,
    };
    let rgb = to_camera(rgb, source);
    let mask = mask.map(|m| {
        let m = to_camera(m, source);
        ImageGray {
            width: m.width,
            height: m.height,
            data: m.data,
        }
    });
    Ok(View {
        camera: source.camera.clone(),
        image: ImageRgb {
            width: rgb.width,
            height: rgb.height,
            data: rgb.data,
        },
        mask,
    })
}

/// Decodes views in parallel, keeping their order; the first error wins.
pub fn decode_views(sources: &[ViewSource], background: [f32; 3]) -> Result<Vec<View>, SceneError> {
    sources
        .par_iter()
        .map(|s| decode_view(s, background))
        .collect()
}
