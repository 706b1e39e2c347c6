//! A bounding-volume hierarchy over a mesh's triangles for exact ray casting in the synthesiser:
//! median split of the centroids along the longest axis of their bounds (simple, and within a
//! small factor of SAH for the well-shaped meshes we render), flat node array, leaves of at most
//! 4 triangles, Möller-Trumbore intersection in f64 so depths are exact to ~1e-12.

use mesh::Mesh;

/// A ray-triangle hit: distance along the ray (in units of the direction's length), the face
/// and the barycentric coordinates (u, v) of corners 1 and 2.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    pub t: f64,
    pub face: u32,
    pub u: f64,
    pub v: f64,
}

#[derive(Clone, Copy, Debug)]
struct Node {
    lo: [f64; 3],
    hi: [f64; 3],
    /// Leaf: first triangle in `order`; inner: index of the left child (the right is next to it).
    start: u32,
    /// Triangles in a leaf; 0 for an inner node.
    count: u32,
}

/// The hierarchy and each triangle as (v0, e1 = v1 - v0, e2 = v2 - v0).
pub struct Bvh {
    nodes: Vec<Node>,
    order: Vec<u32>,
    tris: Vec<[[f64; 3]; 3]>,
}

const LEAF: usize = 4;

fn bounds(tris: &[[[f64; 3]; 3]], ids: &[u32]) -> ([f64; 3], [f64; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for &i in ids {
        let [a, e1, e2] = tris[i as usize];
        for p in [a, add(a, e1), add(a, e2)] {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
    }
    (lo, hi)
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl Bvh {
    /// Builds the hierarchy over a validated mesh.
    pub fn build(mesh: &Mesh) -> Self {
        let tris: Vec<[[f64; 3]; 3]> = mesh
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| mesh.positions[i as usize].map(f64::from));
                [
                    a,
                    [b[0] - a[0], b[1] - a[1], b[2] - a[2]],
                    [c[0] - a[0], c[1] - a[1], c[2] - a[2]],
                ]
            })
            .collect();
        let centroid = |i: u32| -> [f64; 3] {
            let [a, e1, e2] = tris[i as usize];
            std::array::from_fn(|k| a[k] + (e1[k] + e2[k]) / 3.0)
        };
        let mut order: Vec<u32> = (0..tris.len() as u32).collect();
        let mut nodes = Vec::with_capacity(2 * tris.len() / LEAF + 1);
        let (lo, hi) = bounds(&tris, &order);
        nodes.push(Node {
            lo,
            hi,
            start: 0,
            count: order.len() as u32,
        });
        let mut stack = vec![0usize];
        while let Some(n) = stack.pop() {
            let (start, count) = (nodes[n].start as usize, nodes[n].count as usize);
            if count <= LEAF {
                continue;
            }
            let ids = &mut order[start..start + count];
            let mut clo = [f64::INFINITY; 3];
            let mut chi = [f64::NEG_INFINITY; 3];
            for &i in ids.iter() {
                let c = centroid(i);
                for k in 0..3 {
                    clo[k] = clo[k].min(c[k]);
                    chi[k] = chi[k].max(c[k]);
                }
            }
            let axis = (0..3)
                .max_by(|&a, &b| (chi[a] - clo[a]).total_cmp(&(chi[b] - clo[b])))
                .unwrap_or(0);
            let mid = count / 2;
            ids.select_nth_unstable_by(mid, |&a, &b| {
                centroid(a)[axis].total_cmp(&centroid(b)[axis])
            });
            let left = nodes.len();
            for (s, c) in [(start, mid), (start + mid, count - mid)] {
                let (lo, hi) = bounds(&tris, &order[s..s + c]);
                nodes.push(Node {
                    lo,
                    hi,
                    start: s as u32,
                    count: c as u32,
                });
            }
            nodes[n].start = left as u32;
            nodes[n].count = 0;
            stack.push(left);
            stack.push(left + 1);
        }
        Self { nodes, order, tris }
    }

    /// Entry distance of the ray into a node's box, if it enters before `t_max`.
    fn enter(node: &Node, origin: [f64; 3], inv: [f64; 3], t_max: f64) -> Option<f64> {
        let (mut t0, mut t1) = (0.0f64, t_max);
        for k in 0..3 {
            let a = (node.lo[k] - origin[k]) * inv[k];
            let b = (node.hi[k] - origin[k]) * inv[k];
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
        (t0 <= t1).then_some(t0)
    }

    /// The nearest hit with `t` in `(t_min, t_max)`, front or back face.
    pub fn intersect(
        &self,
        origin: [f64; 3],
        dir: [f64; 3],
        t_min: f64,
        t_max: f64,
    ) -> Option<Hit> {
        let inv = dir.map(|d| 1.0 / d);
        let mut best: Option<Hit> = None;
        let mut limit = t_max;
        let mut stack = [0u32; 64];
        let mut top = 0usize;
        if Self::enter(&self.nodes[0], origin, inv, limit).is_some() {
            stack[0] = 0;
            top = 1;
        }
        while top > 0 {
            top -= 1;
            let node = self.nodes[stack[top] as usize];
            if Self::enter(&node, origin, inv, limit).is_none() {
                continue;
            }
            if node.count > 0 {
                let s = node.start as usize;
                for &f in &self.order[s..s + node.count as usize] {
                    let [a, e1, e2] = self.tris[f as usize];
                    let p = cross(dir, e2);
                    let det = dot(e1, p);
                    if det.abs() < 1e-300 {
                        continue;
                    }
                    let inv_det = 1.0 / det;
                    let s_vec = [origin[0] - a[0], origin[1] - a[1], origin[2] - a[2]];
                    let u = dot(s_vec, p) * inv_det;
                    if !(0.0..=1.0).contains(&u) {
                        continue;
                    }
                    let q = cross(s_vec, e1);
                    let v = dot(dir, q) * inv_det;
                    if v < 0.0 || u + v > 1.0 {
                        continue;
                    }
                    let t = dot(e2, q) * inv_det;
                    if t > t_min && t < limit {
                        limit = t;
                        best = Some(Hit { t, face: f, u, v });
                    }
                }
            } else if top + 2 <= stack.len() {
                stack[top] = node.start;
                stack[top + 1] = node.start + 1;
                top += 2;
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use scene::rng::SplitMix64;

    #[test]
    fn matches_brute_force_on_random_rays() {
        let mesh = crate::synth::shapes::builtin_shape("torus-knot").expect("shape");
        let bvh = Bvh::build(&mesh);
        let mut rng = SplitMix64::new(9);
        let mut hits = 0;
        for _ in 0..300 {
            let o = [0.0, 0.0, 0.0].map(|_: f64| rng.next_f64() * 6.0 - 3.0);
            let d = [0.0, 0.0, 0.0].map(|_: f64| rng.next_f64() * 2.0 - 1.0);
            let fast = bvh.intersect(o, d, 0.0, f64::INFINITY);
            let all: Vec<u32> = (0..bvh.tris.len() as u32).collect();
            let slow = Bvh {
                nodes: vec![Node {
                    lo: [-1e9; 3],
                    hi: [1e9; 3],
                    start: 0,
                    count: all.len() as u32,
                }],
                order: all,
                tris: bvh.tris.clone(),
            }
            .intersect(o, d, 0.0, f64::INFINITY);
            assert_eq!(fast.map(|h| h.face), slow.map(|h| h.face));
            hits += usize::from(fast.is_some());
        }
        assert!(hits > 20, "{hits}");
    }
}
