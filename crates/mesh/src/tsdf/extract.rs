//! Mesh extraction: per-block marching cubes on the block plus a one-node apron, then welding of
//! vertices on shared grid edges (semantics in the module docs of `tsdf`).

use super::{TsdfVolume, BLOCK};
use crate::grid_hash::GridMap;
use crate::isosurface::{marching_cubes_masked, IsoMesh};
use crate::Mesh;
use rayon::prelude::*;

/// Nodes per apron-block edge.
const APRON: usize = BLOCK + 1;

/// The blocks at offsets (dx, dy, dz) in {0, 1}^3 from a block, index dx * 4 + dy * 2 + dz.
type Neighbours<'a> = [Option<&'a super::Block>; 8];

/// Values and validity (weight > 0) of an apron grid, and the blocks its nodes come from.
type ApronGrid<'a> = (Vec<f32>, Vec<bool>, Neighbours<'a>);

/// One block's surface in local grid units, with vertex colours.
struct BlockSurface {
    key: [i32; 3],
    mesh: IsoMesh,
    colors: Vec<[f32; 3]>,
}

impl TsdfVolume {
    /// Fills the (8 + 1)^3 apron grid of block `key`; `None` when it holds no zero crossing.
    fn apron_grid(&self, key: [i32; 3]) -> Option<ApronGrid<'_>> {
        let neighbours: Neighbours = std::array::from_fn(|n| {
            let off = [(n >> 2) & 1, (n >> 1) & 1, n & 1];
            let k = [0, 1, 2].map(|a| key[a] + i32::from(off[a] == 1));
            self.block_from_key.get(&k).map(|&b| &self.blocks[b])
        });
        let total = APRON * APRON * APRON;
        let mut values = vec![0.0f32; total];
        let mut valid = vec![false; total];
        let (mut neg, mut pos) = (false, false);
        // Each apron row (a, b) is the first BLOCK nodes of a row of one block and the first
        // node of the same row of its +z neighbour.
        for a in 0..APRON {
            for b in 0..APRON {
                let dst_row = (a * APRON + b) * APRON;
                let src_row = ((a % BLOCK) * BLOCK + b % BLOCK) * BLOCK;
                let which = (a / BLOCK) * 4 + (b / BLOCK) * 2;
                for (dz, range) in [(0, 0..BLOCK), (1, 0..1)] {
                    let Some(block) = neighbours[which + dz] else {
                        continue;
                    };
                    for c in range {
                        let (src, dst) = (src_row + c, dst_row + dz * BLOCK + c);
                        if block.weight[src] > 0.0 {
                            let t = block.tsdf[src];
                            values[dst] = t;
                            valid[dst] = true;
                            neg |= t < 0.0;
                            pos |= t >= 0.0;
                        }
                    }
                }
            }
        }
        if !(neg && pos) {
            return None;
        }
        Some((values, valid, neighbours))
    }

    /// The colour of apron node `n` (zero where its block is absent), read from the block
    /// that holds it: only the nodes of crossing edges need one.
    fn apron_color(neighbours: &Neighbours, n: usize) -> [f32; 3] {
        let (a, b, c) = (n / (APRON * APRON), (n / APRON) % APRON, n % APRON);
        let which = (a / BLOCK) * 4 + (b / BLOCK) * 2 + c / BLOCK;
        neighbours[which].map_or([0.0; 3], |block| {
            block.color[((a % BLOCK) * BLOCK + b % BLOCK) * BLOCK + c % BLOCK]
        })
    }

    fn block_surface(&self, key: [i32; 3]) -> Option<BlockSurface> {
        let (values, valid, neighbours) = self.apron_grid(key)?;
        let mesh = marching_cubes_masked(&values, &valid, [APRON; 3], 0.0).ok()?;
        if mesh.triangles.is_empty() {
            return None;
        }
        let colors = mesh
            .crossings
            .iter()
            .map(|x| {
                let c0 = Self::apron_color(&neighbours, x.nodes[0]);
                let c1 = Self::apron_color(&neighbours, x.nodes[1]);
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
        let mut vertex_from_edge: GridMap<([i32; 3], u8), u32> = GridMap::default();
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
                // Only an edge on a face of the block's apron (a coordinate across the edge
                // at 0 or BLOCK) is also in a neighbour's apron; the others are this block's.
                let on_face = (0..3)
                    .any(|a| a != usize::from(x.axis) && (x.node0[a] == 0 || x.node0[a] == b));
                let id = if on_face {
                    *vertex_from_edge.entry((node, x.axis)).or_insert(next)
                } else {
                    next
                };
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
