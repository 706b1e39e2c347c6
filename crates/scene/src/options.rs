//! How a scene is loaded: `LoadOptions` (resolution, image folder, split, background, format)
//! and the target-size rule of `-r`.
//!
//! `-r` follows 3DGS: `1|2|4|8` divide both sides and round half to even (Python's `round`); `-1`
//! caps the width at 1600 px (images at most 1600 wide stay as they are); any other positive value
//! caps the width at that value the same way. The height follows the width's ratio, truncated as
//! 3DGS does. One deliberate difference: 3DGS enlarges images narrower than a given width, which
//! adds pixels (and time: the `fast` preset's 256 on a 128 px scene is four times the pixels)
//! without adding information, so a width here only ever shrinks.

use crate::dataset::SceneFormat;
use crate::error::SceneError;

/// Options of [`crate::load_scene`] and [`crate::load_cameras`].
#[derive(Clone, Debug, PartialEq)]
pub struct LoadOptions {
    /// `1|2|4|8` downscale factor, `-1` for "width at most 1600", or a larger width cap.
    pub resolution: i32,
    /// Image folder relative to the scene root (COLMAP/DTU: default `images`; instant-ngp: the
    /// frames' file names are looked up in it instead of their own folder). Ignored for Blender,
    /// whose frames name their folders (`train/`, `test/`).
    pub images: Option<String>,
    /// Hold out every 8th image (sorted by name, starting with the first) as the test split, for
    /// COLMAP, DTU and instant-ngp. Blender scenes always use their test file.
    pub eval: bool,
    /// Colour RGBA images are composited over (white by default).
    pub background: [f32; 3],
    /// Force a reader instead of detecting the layout.
    pub format: Option<SceneFormat>,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self {
            resolution: 1,
            images: None,
            eval: false,
            background: [1.0, 1.0, 1.0],
            format: None,
        }
    }
}

impl LoadOptions {
    /// Checks the options that do not depend on the scene.
    pub fn validate(&self) -> Result<(), SceneError> {
        if !(self.resolution == -1 || self.resolution >= 1) {
            return Err(SceneError::Option(format!(
                "resolution {} must be 1, 2, 4, 8, -1 or a target width",
                self.resolution
            )));
        }
        if !self.background.iter().all(|c| c.is_finite()) {
            return Err(SceneError::Option(format!(
                "background {:?} is not finite",
                self.background
            )));
        }
        Ok(())
    }

    /// The size an image of `width` x `height` is loaded at.
    pub fn target_size(&self, width: u32, height: u32) -> (u32, u32) {
        let (w, h) = (f64::from(width), f64::from(height));
        let (tw, th) = match self.resolution {
            r @ (1 | 2 | 4 | 8) => {
                let r = f64::from(r);
                ((w / r).round_ties_even(), (h / r).round_ties_even())
            }
            r => {
                let cap = if r == -1 { 1600.0 } else { f64::from(r) };
                if w <= cap {
                    (w, h)
                } else {
                    let scale = w / cap;
                    ((w / scale).floor(), (h / scale).floor())
                }
            }
        };
        (tw.max(1.0) as u32, th.max(1.0) as u32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts(resolution: i32) -> LoadOptions {
        LoadOptions {
            resolution,
            ..LoadOptions::default()
        }
    }

    #[test]
    fn target_sizes_follow_3dgs() {
        assert_eq!(opts(1).target_size(720, 1280), (720, 1280));
        assert_eq!(opts(2).target_size(720, 1280), (360, 640));
        // Python rounds half to even: 801 / 2 = 400.5 -> 400, 803 / 2 = 401.5 -> 402.
        assert_eq!(opts(2).target_size(801, 803), (400, 402));
        assert_eq!(opts(8).target_size(1080, 1920), (135, 240));
        assert_eq!(opts(-1).target_size(1080, 1920), (1080, 1920));
        assert_eq!(opts(-1).target_size(3200, 2000), (1600, 1000));
        assert_eq!(opts(400).target_size(800, 600), (400, 300));
        // A width never enlarges (3DGS would give 256 x 256 here).
        assert_eq!(opts(256).target_size(128, 128), (128, 128));
        assert_eq!(opts(256).target_size(256, 200), (256, 200));
    }

    #[test]
    fn bad_resolutions_are_rejected() {
        assert!(opts(0).validate().is_err());
        assert!(opts(-2).validate().is_err());
        assert!(opts(-1).validate().is_ok());
    }
}
