//! View-independent appearance for the synthesiser: an albedo (the mesh's UV texture, sampled
//! bilinearly, or a procedural 3D texture with detail at several scales so that photometric
//! matching has something to match) times Lambertian shading under fixed world-space lights.
//! Nothing depends on the viewing direction, so every view of a point has the same colour.
//!
//! A scene is several parts (objects, a ground slab, a far background sphere), each with its own
//! [`Material`]: the ground and the background are seen from farther away than the object, so their
//! procedural texture is evaluated at a lower spatial frequency (otherwise the fine speckle would
//! alias into noise at 128 px), and muted to a base colour so they read apart from the object's
//! saturated blotches. The background is unlit: its faces are flat facets of a big sphere, and
//! Lambertian shading of them would show the facets.

use crate::error::EvalError;
use mesh::Mesh;
use std::f64::consts::FRAC_1_SQRT_2;

/// Directional lights (unit vectors towards the light) and their intensities, plus ambient.
const LIGHTS: [([f64; 3], f64); 3] = [
    ([0.577_350_3, 0.577_350_3, 0.577_350_3], 0.55),
    ([-FRAC_1_SQRT_2, 0.0, FRAC_1_SQRT_2], 0.3),
    ([0.0, -0.894_427_2, -0.447_213_6], 0.25),
];
const AMBIENT: f64 = 0.3;

/// A texture image in linear [0, 1] RGB, row-major, top row first.
pub struct Texture {
    width: usize,
    height: usize,
    data: Vec<[f32; 3]>,
}

impl Texture {
    /// Loads the image at `path`.
    pub fn load(path: &std::path::Path) -> Result<Self, EvalError> {
        let img = image::open(path)
            .map_err(|e| EvalError::File {
                path: path.to_path_buf(),
                reason: format!("cannot read the mesh's texture: {e}"),
            })?
            .to_rgb32f();
        Ok(Self {
            width: img.width() as usize,
            height: img.height() as usize,
            data: img.pixels().map(|p| p.0).collect(),
        })
    }

    /// Bilinear sample at texture coordinates (u right, v up, as OBJ stores them), wrapping.
    pub fn sample(&self, u: f64, v: f64) -> [f64; 3] {
        let x = u.rem_euclid(1.0) * self.width as f64 - 0.5;
        let y = (1.0 - v.rem_euclid(1.0)) * self.height as f64 - 0.5;
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let wrap = |i: f64, n: usize| (i as i64).rem_euclid(n as i64) as usize;
        let texel =
            |i: f64, j: f64| self.data[wrap(j, self.height) * self.width + wrap(i, self.width)];
        let (a, b) = (texel(x0, y0), texel(x0 + 1.0, y0));
        let (c, d) = (texel(x0, y0 + 1.0), texel(x0 + 1.0, y0 + 1.0));
        std::array::from_fn(|k| {
            let top = f64::from(a[k]) * (1.0 - fx) + f64::from(b[k]) * fx;
            let bottom = f64::from(c[k]) * (1.0 - fx) + f64::from(d[k]) * fx;
            top * (1.0 - fy) + bottom * fy
        })
    }
}

/// Hash of an integer lattice point to [0, 1).
fn lattice(x: i64, y: i64, z: i64, seed: u64) -> f64 {
    let mut h = seed ^ (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    h ^= (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    h ^= (z as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
    h = (h ^ (h >> 31)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 29;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// Smooth value noise in [0, 1]: lattice values blended with a quintic fade.
fn value_noise(p: [f64; 3], seed: u64) -> f64 {
    let cell = p.map(f64::floor);
    let f = [p[0] - cell[0], p[1] - cell[1], p[2] - cell[2]];
    let w = f.map(|t| t * t * t * (t * (t * 6.0 - 15.0) + 10.0));
    let c = cell.map(|v| v as i64);
    let mut sum = 0.0;
    for corner in 0..8 {
        let d = [corner & 1, (corner >> 1) & 1, (corner >> 2) & 1];
        let weight: f64 = (0..3)
            .map(|k| if d[k] == 1 { w[k] } else { 1.0 - w[k] })
            .product();
        sum += weight * lattice(c[0] + d[0], c[1] + d[1], c[2] + d[2], seed);
    }
    sum
}

/// Procedural albedo at a point of the normalised (unit-sphere) mesh: coloured blotches at
/// scale ~0.25, stripes of value noise at ~0.09 and fine speckle at ~0.035.
pub fn procedural_albedo(p: [f64; 3]) -> [f64; 3] {
    let at = |s: f64| p.map(|c| c * s);
    let coarse = [
        value_noise(at(4.0), 1),
        value_noise(at(4.0), 2),
        value_noise(at(4.0), 3),
    ];
    let mid = value_noise(at(11.0), 4);
    let fine = value_noise(at(29.0), 5);
    std::array::from_fn(|k| {
        let base = 0.2 + 0.6 * coarse[k];
        (base * (0.65 + 0.5 * mid) + 0.25 * (fine - 0.5)).clamp(0.02, 1.0)
    })
}

/// Lambertian shading factor for a unit normal.
pub fn shading(n: [f64; 3]) -> f64 {
    AMBIENT
        + LIGHTS
            .iter()
            .map(|(l, i)| i * (n[0] * l[0] + n[1] * l[1] + n[2] * l[2]).max(0.0))
            .sum::<f64>()
}

/// The albedo source of a mesh.
pub enum Albedo {
    Texture(Texture),
    /// [`procedural_albedo`] at the point scaled by `frequency` (1 = the object's detail scale).
    Procedural {
        frequency: f64,
    },
    /// The surroundings' albedo: see [`muted_albedo`].
    Muted(Muted),
}

/// A muted procedural albedo: the brightness of [`procedural_albedo`] (at the point scaled by
/// `frequency`) modulating a base colour, with a little of its hue left, and, with `tile`, a
/// checkerboard of that period on x and y (a floor's tiles: large, sharp structure to match).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Muted {
    pub frequency: f64,
    pub base: [f64; 3],
    pub tile: Option<f64>,
}

/// The colour of a [`Muted`] albedo at `p`. Much less saturated than the objects' rainbow
/// blotches, so objects stand out from the ground and the background; the brightness keeps the
/// full detail at every scale.
pub fn muted_albedo(m: &Muted, p: [f64; 3]) -> [f64; 3] {
    let a = procedural_albedo(p.map(|c| c * m.frequency));
    let lum = (a[0] + a[1] + a[2]) / 3.0;
    let check = m.tile.map_or(1.0, |s| {
        let parity = ((p[0] / s).floor() + (p[1] / s).floor()).rem_euclid(2.0);
        if parity < 0.5 {
            1.1
        } else {
            0.9
        }
    });
    std::array::from_fn(|k| {
        ((m.base[k] * (0.4 + 1.2 * lum) + 0.3 * (a[k] - lum)) * check).clamp(0.02, 1.0)
    })
}

impl Albedo {
    /// The mesh's texture when it has UVs and a texture file, else the procedural texture.
    pub fn for_mesh(mesh: &Mesh) -> Result<Self, EvalError> {
        match (&mesh.corner_uvs, &mesh.texture) {
            (Some(_), Some(path)) => Ok(Self::Texture(Texture::load(path)?)),
            _ => Ok(Self::Procedural { frequency: 1.0 }),
        }
    }

    /// Albedo at barycentrics (u, v) of `face`, at world point `p`.
    pub fn at(&self, mesh: &Mesh, face: usize, u: f64, v: f64, p: [f64; 3]) -> [f64; 3] {
        match (self, &mesh.corner_uvs) {
            (Self::Texture(t), Some(uvs)) => {
                let [a, b, c] = uvs[face];
                let w = 1.0 - u - v;
                let tu = w * f64::from(a[0]) + u * f64::from(b[0]) + v * f64::from(c[0]);
                let tv = w * f64::from(a[1]) + u * f64::from(b[1]) + v * f64::from(c[1]);
                t.sample(tu, tv)
            }
            _ => self.at_point(p),
        }
    }

    /// Albedo at world point `p` without a texture lookup (a COLMAP point has no UV): the
    /// procedural texture stands in for an image texture.
    pub fn at_point(&self, p: [f64; 3]) -> [f64; 3] {
        match self {
            Self::Procedural { frequency } => procedural_albedo(p.map(|c| c * frequency)),
            Self::Muted(m) => muted_albedo(m, p),
            Self::Texture(_) => procedural_albedo(p),
        }
    }
}

/// How a material turns albedo into colour.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shading {
    /// [`shading`] of the face normal.
    Lambert,
    /// A fixed factor, whatever the normal.
    Constant(f64),
}

/// The appearance of one part of a scene.
pub struct Material {
    pub albedo: Albedo,
    pub shading: Shading,
}

impl Material {
    /// An object: its own texture or the procedural one at full detail, lit.
    pub fn object(mesh: &Mesh) -> Result<Self, EvalError> {
        Ok(Self {
            albedo: Albedo::for_mesh(mesh)?,
            shading: Shading::Lambert,
        })
    }

    /// The ground slab: seen from up to twice the object's distance, so half the frequency;
    /// sandy, with tiles of half a unit (about 15 px across at 128 px from radius 4).
    pub fn ground() -> Self {
        Self {
            albedo: Albedo::Muted(Muted {
                frequency: 0.5,
                base: [0.62, 0.52, 0.4],
                tile: Some(0.5),
            }),
            shading: Shading::Lambert,
        }
    }

    /// The background sphere at three camera radii: a quarter of the frequency, blue-grey,
    /// unlit (see the module doc).
    pub fn background() -> Self {
        Self {
            albedo: Albedo::Muted(Muted {
                frequency: 0.25,
                base: [0.45, 0.55, 0.7],
                tile: None,
            }),
            shading: Shading::Constant(1.0),
        }
    }

    /// Shaded colour of a hit on `face`, at world point `p`, barycentrics (u, v).
    pub fn colour(&self, mesh: &Mesh, face: usize, u: f64, v: f64, p: [f64; 3]) -> [f64; 3] {
        let s = match self.shading {
            Shading::Lambert => {
                let n = mesh.face_normal_scaled(face).map(f64::from);
                let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt().max(1e-300);
                shading(n.map(|c| c / len))
            }
            Shading::Constant(s) => s,
        };
        self.albedo
            .at(mesh, face, u, v, p)
            .map(|c| (c * s).min(1.0))
    }
}

/// The materials of a scene and which one each face uses.
pub struct Appearance {
    materials: Vec<Material>,
    material_from_face: Vec<u32>,
}

impl Appearance {
    /// `parts[i]` = (material, number of faces): faces are numbered part after part.
    pub fn new(parts: Vec<(Material, usize)>) -> Self {
        let mut materials = Vec::with_capacity(parts.len());
        let mut material_from_face = Vec::new();
        for (i, (material, faces)) in parts.into_iter().enumerate() {
            materials.push(material);
            let id = u32::try_from(i).unwrap_or(u32::MAX);
            material_from_face.extend(std::iter::repeat_n(id, faces));
        }
        if materials.is_empty() {
            // No parts means no faces, so this is never looked up; it keeps `material` total.
            materials.push(Material {
                albedo: Albedo::Procedural { frequency: 1.0 },
                shading: Shading::Lambert,
            });
        }
        Self {
            materials,
            material_from_face,
        }
    }

    /// The material of `face`.
    pub fn material(&self, face: usize) -> &Material {
        let id = self.material_from_face.get(face).copied().unwrap_or(0);
        &self.materials[(id as usize).min(self.materials.len() - 1)]
    }

    /// Shaded colour of a hit on `face` (see [`Material::colour`]).
    pub fn colour(&self, mesh: &Mesh, face: usize, u: f64, v: f64, p: [f64; 3]) -> [f64; 3] {
        self.material(face).colour(mesh, face, u, v, p)
    }

    /// Whether any part uses an image texture.
    pub fn textured(&self) -> bool {
        self.materials
            .iter()
            .any(|m| matches!(m.albedo, Albedo::Texture(_)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn procedural_texture_has_detail_and_stays_in_range() {
        let n = 2000;
        let vals: Vec<[f64; 3]> = (0..n)
            .map(|i| procedural_albedo([f64::from(i) * 0.003, 0.1, -0.2]))
            .collect();
        assert!(vals.iter().flatten().all(|&c| (0.0..=1.0).contains(&c)));
        // Neighbouring samples 0.003 apart differ (fine detail) but vary smoothly.
        let steps: f64 = vals
            .windows(2)
            .map(|w| (w[1][0] - w[0][0]).abs())
            .sum::<f64>()
            / n as f64;
        assert!(steps > 1e-3 && steps < 0.05, "{steps}");
        // The lit side is brighter than the side facing away from the main light.
        assert!(shading([0.577, 0.577, 0.577]) > shading([-0.577, -0.577, -0.577]) + 0.3);
    }
}
