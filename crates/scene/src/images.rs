//! Image files: header-only size queries (for loading cameras without pixels) and decoding to
//! f32 planes in [0, 1] (the file's sRGB values; no linearisation, as 3DGS does), with the alpha
//! channel kept separately when the file has one.

use crate::error::SceneError;
use crate::resample::Plane;
use std::path::Path;

/// A decoded colour image: RGB and, for files with alpha, the alpha plane.
pub struct Decoded {
    pub rgb: Plane,
    pub alpha: Option<Plane>,
}

fn decode_error(path: &Path, e: impl std::fmt::Display) -> SceneError {
    SceneError::Decode {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// What an image file's header says.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Header {
    pub width: u32,
    pub height: u32,
    /// The file has an alpha channel (kept as the view's mask).
    pub has_alpha: bool,
}

/// Reads only the file header. A missing file is `MissingImage` naming `listed_in` (the file
/// that listed it) and the image `name`.
pub fn header(path: &Path, listed_in: &Path, name: &str) -> Result<Header, SceneError> {
    use image::ImageDecoder;
    if !path.is_file() {
        return Err(SceneError::MissingImage {
            path: listed_in.to_path_buf(),
            name: name.to_string(),
            image: path.to_path_buf(),
        });
    }
    let decoder = image::ImageReader::open(path)
        .map_err(|e| SceneError::io(path, e))?
        .with_guessed_format()
        .map_err(|e| SceneError::io(path, e))?
        .into_decoder()
        .map_err(|e| decode_error(path, e))?;
    let (width, height) = decoder.dimensions();
    Ok(Header {
        width,
        height,
        has_alpha: decoder.color_type().has_alpha(),
    })
}

fn open(path: &Path) -> Result<image::DynamicImage, SceneError> {
    image::ImageReader::open(path)
        .map_err(|e| SceneError::io(path, e))?
        .with_guessed_format()
        .map_err(|e| SceneError::io(path, e))?
        .decode()
        .map_err(|e| decode_error(path, e))
}

/// Decodes a colour image.
pub fn decode(path: &Path) -> Result<Decoded, SceneError> {
    let img = open(path)?;
    let (width, height) = (img.width(), img.height());
    let plane = |channels, data| Plane {
        width,
        height,
        channels,
        data,
    };
    if img.color().has_alpha() {
        let rgba = img.into_rgba32f().into_raw();
        let mut rgb = Vec::with_capacity(rgba.len() / 4 * 3);
        let mut alpha = Vec::with_capacity(rgba.len() / 4);
        for p in rgba.chunks_exact(4) {
            rgb.extend_from_slice(&p[..3]);
            alpha.push(p[3]);
        }
        Ok(Decoded {
            rgb: plane(3, rgb),
            alpha: Some(plane(1, alpha)),
        })
    } else {
        Ok(Decoded {
            rgb: plane(3, img.into_rgb32f().into_raw()),
            alpha: None,
        })
    }
}

/// Decodes a mask as one channel in [0, 1] (luma of a colour file).
pub fn decode_mask(path: &Path) -> Result<Plane, SceneError> {
    let img = open(path)?;
    let (width, height) = (img.width(), img.height());
    Ok(Plane {
        width,
        height,
        channels: 1,
        data: img.to_luma32f().into_raw(),
    })
}

/// Composites RGB over `background` with `alpha` (both in the file's sRGB values, as 3DGS does).
pub fn composite(rgb: &mut Plane, alpha: &Plane, background: [f32; 3]) {
    for (p, &a) in rgb.data.chunks_exact_mut(3).zip(&alpha.data) {
        for (c, b) in p.iter_mut().zip(background) {
            *c = *c * a + b * (1.0 - a);
        }
    }
}
