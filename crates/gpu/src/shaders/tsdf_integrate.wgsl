// TSDF integration of one depth frame, `mesh::tsdf`'s per-voxel update (FrameKernel::update_block)
// with one invocation per voxel of the blocks the frame touched. The host allocates the blocks
// (it needs the back-projected pixels) and hands over, per touched block, its slot in the voxel
// buffers and the camera-space centre of its voxel (0, 0, 0), computed in f64 and rounded once
// exactly as the CPU does; from there the arithmetic follows the CPU operation for operation:
//   p     = base + step0 i + step1 j + step2 k          (voxel (i, j, k), summed in that order)
//   pixel = (u32(fx p.x / p.z + cx), u32(fy p.y / p.z + cy)), skipped unless inside the frame
//   sdf   = (depth - p.z) |ray| / z                     (multiplier at the pixel centre)
// skipped when sdf <= -sdf_trunc, otherwise tsdf = min(1, sdf / sdf_trunc) and tsdf and colour
// are running averages with weight 1 per observation. Unusable pixels (0, non-finite, beyond
// depth_trunc, masked out) arrive as depth 0 from the host, which applies `mesh::tsdf`'s rule, so
// no NaN or infinity test has to survive the shader compiler.

struct Params {
    // Camera-space steps along the volume's x, y, z voxel axes (xyz).
    step0: vec4<f32>,
    step1: vec4<f32>,
    step2: vec4<f32>,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    // The frame size as f32, compared against before truncating (as the CPU does).
    width_f: f32,
    height_f: f32,
    trunc: f32,
    inv_trunc: f32,
    width: u32,
    height: u32,
    // Voxels to update: BLOCK_VOXELS per touched block.
    voxels: u32,
    has_color: u32,
}

// One touched block: camera-space centre of its voxel (0, 0, 0) and its index in the volume.
struct Slot {
    base: vec3<f32>,
    block: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> slots: array<Slot>;
@group(0) @binding(2) var<storage, read> depth: array<f32>;
@group(0) @binding(3) var<storage, read> multiplier: array<f32>;
@group(0) @binding(4) var<storage, read> frame_color: array<f32>;
@group(0) @binding(5) var<storage, read_write> tsdf: array<f32>;
@group(0) @binding(6) var<storage, read_write> weight: array<f32>;
@group(0) @binding(7) var<storage, read_write> color: array<f32>;

// BLOCK (voxels per block edge) and BLOCK_VOXELS come from the constants header (mesh::tsdf).

@compute @workgroup_size(WG)
fn integrate(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let idx = (wid.x + wid.y * nwg.x) * WG + lid.x;
    if idx >= params.voxels {
        return;
    }
    let slot = slots[idx / BLOCK_VOXELS];
    // Voxel (i, j, k) of the block sits at (i * BLOCK + j) * BLOCK + k, x slowest.
    let n = idx % BLOCK_VOXELS;
    let i = f32(n / (BLOCK * BLOCK));
    let j = f32((n / BLOCK) % BLOCK);
    let k = f32(n % BLOCK);
    let row = slot.base + params.step0.xyz * i + params.step1.xyz * j;
    let p = row + params.step2.xyz * k;
    if p.z <= 0.0 {
        return;
    }
    let u = params.fx * p.x / p.z + params.cx;
    let v = params.fy * p.y / p.z + params.cy;
    if !(u >= 0.0 && v >= 0.0 && u < params.width_f && v < params.height_f) {
        return;
    }
    let col = u32(u);
    let line = u32(v);
    if col >= params.width || line >= params.height {
        return;
    }
    let pixel = line * params.width + col;
    let d = depth[pixel];
    if !(d > 0.0) {
        return;
    }
    let sdf = (d - p.z) * multiplier[pixel];
    if sdf <= -params.trunc {
        return;
    }
    let t = min(sdf * params.inv_trunc, 1.0);
    let g = slot.block * BLOCK_VOXELS + n;
    let w = weight[g];
    let inv = 1.0 / (w + 1.0);
    tsdf[g] = (tsdf[g] * w + t) * inv;
    if params.has_color != 0u {
        for (var a = 0u; a < 3u; a++) {
            color[3u * g + a] = (color[3u * g + a] * w + frame_color[3u * pixel + a]) * inv;
        }
    }
    weight[g] = w + 1.0;
}
