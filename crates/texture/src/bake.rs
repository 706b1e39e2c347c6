//! The initial texture: the training images projected onto the texels.
//!
//! Every covered pixel of every training view, except those on an edge of the view (see
//! [`crate::fetch::ViewFetch::edge`]), splats its colour onto its 2 x 2 texel footprint
//! with weight `bilinear weight x |cos incidence|` (visibility comes from the rasteriser's depth
//! test: a pixel only reaches the face it sees; grazing views count less). Each texel becomes the
//! weighted mean of what reached it: for a linear renderer this is the diagonal approximation of
//! the least-squares texture, so the optimiser starts close to its optimum. Texels nothing
//! reached are filled by push-pull ([`crate::fill`]). The scatter runs in view and pixel order,
//! so the result does not depend on the thread count.

use crate::fetch::{Texture, ViewFetch};
use crate::fill::push_pull;

/// Texels with a total bake weight at or below this are "unset": a tenth of a frontal pixel's
/// evidence. Weaker ones would be fitted to the few pixels that graze them and show as speckle in
/// other views; push-pull fills them from their neighbours instead, and the optimiser leaves them.
const MIN_WEIGHT: f32 = 0.1;

/// The bake of a texture: the texture and which texels some training pixel constrains.
#[derive(Clone, Debug)]
pub struct Bake {
    pub texture: Texture,
    /// Per texel: whether any training pixel reads it with a positive weight.
    pub set: Vec<bool>,
}

/// Bakes `views` (each a fetch and its image, HWC RGB) into a `size x size` texture; `fallback`
/// colours a texture no pixel reaches.
pub fn bake(views: &[(&ViewFetch, &[f32])], size: u32, fallback: [f32; 3]) -> Bake {
    let _span = tracing::trace_span!("texture_bake").entered();
    let n = size as usize * size as usize;
    let mut sum = vec![0.0f32; 3 * n];
    let mut weight = vec![0.0f32; n];
    for (fetch, image) in views {
        for k in (0..fetch.len()).filter(|&k| !fetch.edge[k]) {
            let p = fetch.pixel[k] as usize;
            let colour = &image[3 * p..3 * p + 3];
            let cosine = fetch.cosine[k];
            let (texels, weights) = fetch.footprint(k);
            for (&t, &w) in texels.iter().zip(&weights) {
                let w = w * cosine;
                weight[t] += w;
                for c in 0..3 {
                    sum[3 * t + c] += w * colour[c];
                }
            }
        }
    }
    let set: Vec<bool> = weight.iter().map(|&w| w > MIN_WEIGHT).collect();
    for t in 0..n {
        if set[t] {
            for c in 0..3 {
                sum[3 * t + c] /= weight[t];
            }
        }
    }
    push_pull(&mut sum, &set, size as usize, fallback);
    Bake {
        texture: Texture { size, data: sum },
        set,
    }
}
