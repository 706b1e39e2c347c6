// Forward compositing per 16x16 tile, `splat::composite::forward` + `render::assemble_output`:
// one workgroup per tile, one invocation per pixel, the tile's front-to-back list loaded into
// workgroup memory in batches of 256 splats (3DGS). Per pixel, exactly as the CPU: skip splats
// whose pixel box misses the pixel, `power > 0` or `alpha = min(0.99, o exp(power)) < 1/255`;
// stop before the splat that would bring T below 1e-4; blend rgb, normal and plane distance with
// weight alpha T; count the pixels composited while T > 0.5 per surfel (`observe`). `exp` is the
// CPU compositor's polynomial (common.wgsl), so the alphas agree to the ulp. The host prepends
// common.wgsl.
//
// Outputs, row-major (pixel (x, y) at y * width + x) in one f32 buffer of planes:
//   [rgb 3n | alpha n | normal 3n | distance n | depth n | t_final n], n = width * height,
// starting at the *_PLANE multiples of n of the constants header (crate::composite),
// with rgb over the background, alpha = 1 - T, and PGSR's unbiased plane depth
// D / -(N . r + 1e-8) for the pixel-centre ray r = ((x - px) / fx, (y - py) / fy, 1); plus, per
// pixel, 1 + the list index of the last composited splat (for a backward pass).
//
// Termination: a pixel that is outside the image or done counts itself once in `done`; each
// batch starts with a workgroup-uniform read of that count and the whole tile stops when all
// 256 are done.

struct Params {
    background: vec4<f32>,
    fx: f32,
    fy: f32,
    px: f32,
    py: f32,
    width: u32,
    height: u32,
    tiles_x: u32,
    tiles_y: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> splats: array<Splat>;
@group(0) @binding(2) var<storage, read> isect_from_tile: array<u32>;
@group(0) @binding(3) var<storage, read> surfel_from_isect: array<u32>;
@group(0) @binding(4) var<storage, read_write> pixels: array<f32>;
@group(0) @binding(5) var<storage, read_write> last: array<u32>;
@group(0) @binding(6) var<storage, read_write> observe: array<atomic<u32>>;

// One invocation per pixel of the tile, and as many splats loaded per batch.
const BATCH: u32 = TILE * TILE;

var<workgroup> s_xy: array<vec2<f32>, BATCH>;
var<workgroup> s_conic_o: array<vec4<f32>, BATCH>;
var<workgroup> s_bbox: array<vec4<i32>, BATCH>;
var<workgroup> s_id: array<u32, BATCH>;
var<workgroup> s_seen: array<atomic<u32>, BATCH>;
var<workgroup> s_done: atomic<u32>;
var<workgroup> s_range: vec2<u32>;
var<workgroup> s_all_done: u32;

@compute @workgroup_size(BATCH)
fn composite(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let tile = wid.x + wid.y * nwg.x;
    if tile >= params.tiles_x * params.tiles_y {
        return;
    }
    let x = (tile % params.tiles_x) * TILE + lid.x % TILE;
    let y = (tile / params.tiles_x) * TILE + lid.x / TILE;
    let inside = x < params.width && y < params.height;
    if lid.x == 0u {
        s_range = vec2<u32>(isect_from_tile[tile], isect_from_tile[tile + 1u]);
        atomicStore(&s_done, 0u);
    }
    let range = workgroupUniformLoad(&s_range);
    var done = !inside;
    if done {
        atomicAdd(&s_done, 1u);
    }
    let fx = f32(x);
    let fy = f32(y);
    let ix = i32(x);
    let iy = i32(y);
    var t = 1.0;
    // rgb + normal x, then normal y, z and plane distance.
    var acc0 = vec4<f32>(0.0);
    var acc1 = vec3<f32>(0.0);
    var last_k = 0u;
    let n = range.y - range.x;
    let rounds = (n + BATCH - 1u) / BATCH;
    for (var batch = 0u; batch < rounds; batch++) {
        workgroupBarrier();
        if lid.x == 0u {
            s_all_done = atomicLoad(&s_done);
        }
        if workgroupUniformLoad(&s_all_done) == BATCH {
            break;
        }
        let base = batch * BATCH;
        let j = range.x + base + lid.x;
        if j < range.y {
            let id = surfel_from_isect[j];
            let s = splats[id];
            s_id[lid.x] = id;
            s_xy[lid.x] = vec2<f32>(s.x, s.y);
            s_conic_o[lid.x] = vec4<f32>(s.conic_a, s.conic_b, s.conic_c, s.opacity);
            s_bbox[lid.x] = vec4<i32>(s.bx0, s.bx1, s.by0, s.by1);
        }
        atomicStore(&s_seen[lid.x], 0u);
        workgroupBarrier();
        if !done {
            let count = min(BATCH, n - base);
            for (var k = 0u; k < count; k++) {
                let bb = s_bbox[k];
                if ix < bb.x || ix > bb.y || iy < bb.z || iy > bb.w {
                    continue;
                }
                let xy = s_xy[k];
                let co = s_conic_o[k];
                let dx = xy.x - fx;
                let dy = xy.y - fy;
                let power = -0.5 * (co.x * dx * dx + co.z * dy * dy) - co.y * dx * dy;
                if power > 0.0 {
                    continue;
                }
                let alpha = min(co.w * exp_cephes(power), ALPHA_MAX);
                if alpha < ALPHA_MIN {
                    continue;
                }
                let test_t = t * (1.0 - alpha);
                if test_t < T_MIN {
                    done = true;
                    atomicAdd(&s_done, 1u);
                    break;
                }
                let wgt = alpha * t;
                let id = s_id[k];
                acc0 += vec4<f32>(splats[id].r, splats[id].g, splats[id].b, splats[id].nx) * wgt;
                acc1 += vec3<f32>(splats[id].ny, splats[id].nz, splats[id].dist) * wgt;
                if t > 0.5 {
                    atomicAdd(&s_seen[k], 1u);
                }
                t = test_t;
                last_k = base + k + 1u;
            }
        }
        workgroupBarrier();
        if j < range.y {
            let seen = atomicLoad(&s_seen[lid.x]);
            if seen > 0u {
                atomicAdd(&observe[s_id[lid.x]], seen);
            }
        }
    }
    if !inside {
        return;
    }
    let np = params.width * params.height;
    let p = y * params.width + x;
    let bg = params.background.xyz;
    pixels[3u * p] = acc0.x + t * bg.x;
    pixels[3u * p + 1u] = acc0.y + t * bg.y;
    pixels[3u * p + 2u] = acc0.z + t * bg.z;
    pixels[ALPHA_PLANE * np + p] = 1.0 - t;
    pixels[NORMAL_PLANE * np + 3u * p] = acc0.w;
    pixels[NORMAL_PLANE * np + 3u * p + 1u] = acc1.x;
    pixels[NORMAL_PLANE * np + 3u * p + 2u] = acc1.y;
    pixels[DISTANCE_PLANE * np + p] = acc1.z;
    let rx = (fx - params.px) / params.fx;
    let ry = (fy - params.py) / params.fy;
    let den = -(acc0.w * rx + acc1.x * ry + acc1.y + PLANE_DEPTH_EPS);
    pixels[DEPTH_PLANE * np + p] = acc1.z / den;
    pixels[T_FINAL_PLANE * np + p] = t;
    last[p] = last_k;
}
