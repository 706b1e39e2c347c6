//! Mesh extraction: per-block marching cubes on the block plus a one-node apron, then welding of
//! vertices on shared grid edges (semantics in the module docs of `tsdf`).

use super::{TsdfVolume, BLOCK};
use crate::isosurface::{marching_cubes_masked, IsoMesh};
use crate::Mesh;
use rayon::prelude::*;
use std::collections::HashMap;

/// Nodes per apron-block edge.
const APRON: usize = BLOCK + 1;

/// Values, validity (weight > 0) and colours of an apron grid.
type ApronGrid = (Vec<f32>, Vec<bool>, Vec<[f32; 3]>);

/// One block's surface in local grid units, with vertex colours.
struct BlockSurface {
    key: [i32; 3],
    mesh: IsoMesh,
    colors: Vec<[f32; 3]>,
}

impl TsdfVolume {
    /// Fills the (8 + 1)^3 apron grid of block `key`; `None` when it holds no zero crossing.
    fn apron_grid(&self, key: [i32; 3]) -> Option<ApronGrid> {
        // Blocks at offsets (dx, dy, dz) in {0, 1}^3, index dx * 4 + dy * 2 + dz.
        let neighbours: [Option<&super::Block>; 8] = std::array::from_fn(|n| {
            let off = [(n >> 2) & 1, (n >> 1) & 1, n & 1];
            let k = [0, 1, 2].map(|a| key[a] + i32::from(off[a] == 1));
            self.block_from_key.get(&k).map(|&b| &self.blocks[b])
        });
        let total = APRON * APRON * APRON;
        let mut values = vec![0.0f32; total];
        let mut valid = vec![false; total];
        let (mut neg, mut pos) = (false, false);
        for a in 0..APRON {
            for b in 0..APRON {
                for c in 0..APRON {
                    let which = (a / BLOCK) * 4 + (b / BLOCK) * 2 + c / BLOCK;
                    let Some(block) = neighbours[which] else {
                        continue;
                    };
                    let src = ((a % BLOCK) * BLOCK + b % BLOCK) * BLOCK + c % BLOCK;
                    if block.weight[src] > 0.0 {
                        let dst = (a * APRON + b) * APRON + c;
                        let t = block.tsdf[src];
                        values[dst] = t;
                        valid[dst] = true;
                        neg |= t < 0.0;
                        pos |= t >= 0.0;
                    }
                }
            }
        }
        if !(neg && pos) {
            return None;
        }
        let mut colors = vec![[0.0f32; 3]; total];
        for (dst, c) in colors.iter_mut().enumerate() {
            let (a, b, cc) = (dst / (APRON * APRON), (dst / APRON) % APRON, dst % APRON);
            let which = (a / BLOCK) * 4 + (b / BLOCK) * 2 + cc / BLOCK;
            if let Some(block) = neighbours[which] {
                *c = block.color[((a % BLOCK) * BLOCK + b % BLOCK) * BLOCK + cc % BLOCK];
            }
        }
        Some((values, valid, colors))
    }

    fn block_surface(&self, key: [i32; 3]) -> Option<BlockSurface> {
        let (values, valid, grid_colors) = self.apron_grid(key)?;
        let mesh = marching_cubes_masked(&values, &valid, [APRON; 3], 0.0).ok()?;
        if mesh.triangles.is_empty() {
            return None;
        }
        let colors = mesh
            .crossings
            .iter()
            .map(|x| {
                let c0 = grid_colors.get(x.nodes[0]).copied().unwrap_or_default();
                let c1 = grid_colors.get(x.nodes[1]).copied().unwrap_or_default();
                [0, 1, 2].map(|a| c0[a] + x.t * (c1[a] - c0[a]))
            })
            .collect();
        Some(BlockSurface { key, mesh, colors })
    }

    /// Extracts the zero level set as a mesh with vertex colours (see the module docs).
    pub fn extract_mesh(&self) -> Mesh {
        let _span = tracing::trace_span!("tsdf_extract").entered();
        let mut keys = self.keys.clone();
        keys.sort_unstable();
        let surfaces: Vec<BlockSurface> = keys
            .par_iter()
            .filter_map(|&k| self.block_surface(k))
            .collect();
        let v = f64::from(self.params.voxel_length);
        let b = BLOCK as i32;
        let mut vertex_from_edge: HashMap<([i32; 3], u8), u32> = HashMap::new();
        let mut mesh = Mesh {
            colors: Some(Vec::new()),
            ..Mesh::default()
        };
        let mut local_to_global = Vec::new();
        for s in &surfaces {
            local_to_global.clear();
            for (x, &color) in s.mesh.crossings.iter().zip(&s.colors) {
                let node = [0, 1, 2].map(|a| s.key[a] * b + x.node0[a]);
                let next = u32::try_from(mesh.positions.len()).unwrap_or(u32::MAX);
                let id = *vertex_from_edge.entry((node, x.axis)).or_insert(next);
                if id == next {
                    #[allow(clippy::cast_possible_truncation)]
                    let p = [0, 1, 2].map(|a| {
                        let along = if usize::from(x.axis) == a {
                            f64::from(x.t)
                        } else {
                            0.0
                        };
                        ((f64::from(node[a]) + along + 0.5) * v) as f32
                    });
                    mesh.positions.push(p);
                    if let Some(c) = mesh.colors.as_mut() {
                        c.push(color);
                    }
                }
                local_to_global.push(id);
            }
            mesh.triangles.extend(
                s.mesh
                    .triangles
                    .iter()
                    .map(|t| t.map(|i| local_to_global[i as usize])),
            );
        }
        mesh
    }
}
