//! The marching-cubes case table, generated (never copied) from one local rule per cube face.
//!
//! Why generated: the classic Lorensen/Bourke table resolves an ambiguous face (two diagonal
//! corners inside, the other two outside) differently in a cube and in its neighbour for some
//! cases, which leaves holes. Here every face of a cube is resolved by a rule that looks at that
//! face's four corners only, so the two cubes sharing a face always draw the same boundary
//! segments on it:
//! - on a face with two crossing edges, one segment joins them;
//! - on an ambiguous face (four crossing edges), the inside corners are *separated*: each inside
//!   corner gets its own segment cutting it off (the outside corners connect through the face
//!   centre).
//!
//! Each segment is directed so that, seen with the surface normal (toward increasing value) up,
//! the cube lies on its left. Every crossing edge lies on exactly two faces, so it starts one
//! segment and ends another, and the segments chain into closed loops. Each loop is triangulated by
//! dynamic programming over the polygon's triangulations: a diagonal joining two crossing edges of
//! one cube face is never used (the neighbour cube could use the same diagonal, giving an edge in
//! four triangles), and among the allowed triangulations the one with the largest minimum angle at
//! mid-edge crossings is chosen. Loop order gives consistently oriented triangles, shared boundary
//! segments give watertight surfaces; both are checked on random fields in the tests.
//!
//! Conventions: corner `c` of a cube has offset `(c & 1, (c >> 1) & 1, (c >> 2) & 1)` along
//! (axis 0, axis 1, axis 2); the case index has bit `c` set when corner `c` is inside
//! (value < iso). Edge `e = 4 a + m` runs along axis `a` from corner `EDGE_CORNERS[e][0]` (the
//! `m`-th corner, in increasing order, without bit `a`) to the corner with bit `a` set.

use std::sync::OnceLock;

/// Most triangles of one case (12 crossing edges in one loop would give 10; loops are shorter).
pub(crate) const MAX_TRIS: usize = 12;

/// The generated table: for each of the 256 cases, its triangles as triples of cube edges.
pub(crate) struct CaseTable {
    pub(crate) count: [u8; 256],
    pub(crate) tris: [[[u8; 3]; MAX_TRIS]; 256],
}

/// Corners `[from, to]` of each of the 12 cube edges; `to = from | 1 << axis`.
pub(crate) const EDGE_CORNERS: [[u8; 2]; 12] = edge_corners();

const fn edge_corners() -> [[u8; 2]; 12] {
    let mut out = [[0u8; 2]; 12];
    let mut a = 0;
    while a < 3 {
        let mut m = 0;
        let mut c = 0u8;
        while c < 8 {
            if c & (1 << a) == 0 {
                out[a * 4 + m] = [c, c | (1 << a)];
                m += 1;
            }
            c += 1;
        }
        a += 1;
    }
    out
}

/// The edge joining corners `a` and `b` (which must differ in exactly one bit).
fn edge_between(a: u8, b: u8) -> usize {
    let lo = a.min(b);
    let hi = a.max(b);
    EDGE_CORNERS
        .iter()
        .position(|e| e[0] == lo && e[1] == hi)
        .unwrap_or(usize::MAX)
}

fn corner_pos(c: u8) -> [f64; 3] {
    [
        f64::from(c & 1),
        f64::from((c >> 1) & 1),
        f64::from((c >> 2) & 1),
    ]
}

fn edge_mid(e: usize) -> [f64; 3] {
    let [a, b] = EDGE_CORNERS[e].map(corner_pos);
    [
        0.5 * (a[0] + b[0]),
        0.5 * (a[1] + b[1]),
        0.5 * (a[2] + b[2]),
    ]
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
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

/// The six faces: `(axis, side)`, with its four corners in cyclic order.
fn faces() -> [(usize, u8, [u8; 4]); 6] {
    let mut out = [(0, 0, [0u8; 4]); 6];
    for a in 0..3 {
        let (b, c) = ((a + 1) % 3, (a + 2) % 3);
        for s in 0..2u8 {
            let base = s << a;
            let ring = [0u8, 1 << b, (1 << b) | (1 << c), 1 << c].map(|o| base | o);
            out[a * 2 + usize::from(s)] = (a, s, ring);
        }
    }
    out
}

/// Directed boundary segments (from edge, to edge) of one case on the cube's faces.
fn segments(case: u8) -> Vec<(usize, usize)> {
    let inside = |c: u8| case & (1 << c) != 0;
    let mut out = Vec::new();
    for (axis, side, ring) in faces() {
        let mut normal = [0.0; 3];
        normal[axis] = if side == 1 { 1.0 } else { -1.0 };
        let ring_edge = |i: usize| edge_between(ring[i % 4], ring[(i + 1) % 4]);
        let crossing: Vec<usize> = (0..4)
            .filter(|&i| inside(ring[i]) != inside(ring[(i + 1) % 4]))
            .collect();
        let mut pairs = Vec::new();
        match crossing.len() {
            2 => pairs.push((ring_edge(crossing[0]), ring_edge(crossing[1]))),
            4 => {
                // Ambiguous face: cut off each inside corner on its own.
                for i in 0..4 {
                    if inside(ring[i]) {
                        pairs.push((ring_edge(i + 3), ring_edge(i)));
                    }
                }
            }
            _ => {}
        }
        for (a, b) in pairs {
            // Direction toward the outside endpoint of edge a, the in-face surface normal there.
            let [c0, c1] = EDGE_CORNERS[a];
            let out_corner = if inside(c0) { c1 } else { c0 };
            let n = sub(corner_pos(out_corner), edge_mid(a));
            let tangent = cross(n, normal);
            if dot(sub(edge_mid(b), edge_mid(a)), tangent) > 0.0 {
                out.push((a, b));
            } else {
                out.push((b, a));
            }
        }
    }
    out
}

/// Minimum angle of the triangle on mid-edge points (radians).
fn min_angle(tri: [usize; 3]) -> f64 {
    let p = tri.map(edge_mid);
    (0..3)
        .map(|i| {
            let u = sub(p[(i + 1) % 3], p[i]);
            let v = sub(p[(i + 2) % 3], p[i]);
            let c = dot(u, v) / (dot(u, u) * dot(v, v)).sqrt();
            c.clamp(-1.0, 1.0).acos()
        })
        .fold(f64::INFINITY, f64::min)
}

/// Whether two cube edges lie on a common cube face.
pub(crate) fn share_face(a: usize, b: usize) -> bool {
    faces().iter().any(|(_, _, ring)| {
        let on = |e: usize| {
            let [c0, c1] = EDGE_CORNERS[e];
            ring.contains(&c0) && ring.contains(&c1)
        };
        on(a) && on(b)
    })
}

/// Best allowed triangulation of a loop (cyclic list of edges), in loop orientation.
fn triangulate(lp: &[usize]) -> Option<Vec<[usize; 3]>> {
    let n = lp.len();
    // best[i][j]: best minimum angle triangulating the sub-polygon i..=j, with its apex choice.
    let mut best = vec![vec![None::<(f64, usize)>; n]; n];
    let allowed =
        |i: usize, j: usize| j == i + 1 || (i == 0 && j == n - 1) || !share_face(lp[i], lp[j]);
    for len in 2..n {
        for i in 0..n - len {
            let j = i + len;
            if !allowed(i, j) {
                continue;
            }
            let mut pick: Option<(f64, usize)> = None;
            for k in i + 1..j {
                let left = if k == i + 1 {
                    Some(f64::INFINITY)
                } else {
                    best[i][k].map(|b| b.0)
                };
                let right = if j == k + 1 {
                    Some(f64::INFINITY)
                } else {
                    best[k][j].map(|b| b.0)
                };
                if let (Some(l), Some(r)) = (left, right) {
                    let q = l.min(r).min(min_angle([lp[i], lp[k], lp[j]]));
                    if pick.is_none_or(|p| q > p.0 + 1e-12) {
                        pick = Some((q, k));
                    }
                }
            }
            best[i][j] = pick;
        }
    }
    let mut tris = Vec::new();
    let mut stack = vec![(0usize, n - 1)];
    while let Some((i, j)) = stack.pop() {
        if j < i + 2 {
            continue;
        }
        let (_, k) = best[i][j]?;
        tris.push([lp[i], lp[k], lp[j]]);
        stack.push((i, k));
        stack.push((k, j));
    }
    Some(tris)
}

/// Triangles of one case, or `None` if a loop cannot be triangulated under the rules.
pub(crate) fn case_triangles(case: u8) -> Option<Vec<[usize; 3]>> {
    let segs = segments(case);
    let mut next = [usize::MAX; 12];
    for &(a, b) in &segs {
        if next[a] != usize::MAX {
            return None;
        }
        next[a] = b;
    }
    let mut seen = [false; 12];
    let mut tris = Vec::new();
    for start in 0..12 {
        if next[start] == usize::MAX || seen[start] {
            continue;
        }
        let mut lp = Vec::new();
        let mut e = start;
        while !seen[e] {
            seen[e] = true;
            lp.push(e);
            e = next[e];
            if e == usize::MAX {
                return None;
            }
        }
        tris.extend(triangulate(&lp)?);
    }
    Some(tris)
}

fn build() -> CaseTable {
    let mut table = CaseTable {
        count: [0; 256],
        tris: [[[0; 3]; MAX_TRIS]; 256],
    };
    for case in 0..=255u8 {
        // Every case triangulates (checked by `every_case_is_generated` in the tests); a case
        // that did not would simply produce no triangles.
        let tris = case_triangles(case).unwrap_or_default();
        let c = usize::from(case);
        for (slot, t) in table.tris[c].iter_mut().zip(&tris) {
            *slot = t.map(|e| e as u8);
        }
        table.count[c] = tris.len().min(MAX_TRIS) as u8;
    }
    table
}

/// The table, generated on first use (a computed constant, not mutable state).
pub(crate) fn cases() -> &'static CaseTable {
    static TABLE: OnceLock<CaseTable> = OnceLock::new();
    TABLE.get_or_init(build)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_case_is_generated() {
        for case in 0..=255u8 {
            let tris = case_triangles(case).expect("case triangulates");
            assert!(
                tris.len() <= MAX_TRIS,
                "case {case}: {} triangles",
                tris.len()
            );
            let crossing = (0..12)
                .filter(|&e| {
                    let [a, b] = EDGE_CORNERS[e];
                    (case >> a) & 1 != (case >> b) & 1
                })
                .count();
            let used: std::collections::BTreeSet<usize> = tris.iter().flatten().copied().collect();
            assert_eq!(
                used.len(),
                crossing,
                "case {case}: every crossing edge gets a vertex"
            );
        }
        assert_eq!(cases().count[0], 0);
        assert_eq!(cases().count[255], 0);
        assert_eq!(cases().count[1], 1);
    }

    #[test]
    fn complementary_single_corner_cases_are_opposite() {
        // Corner 0 inside: the triangle's normal points away from corner 0 (toward outside).
        let t = case_triangles(1).expect("case 1");
        let p = t[0].map(edge_mid);
        let n = cross(sub(p[1], p[0]), sub(p[2], p[0]));
        assert!(dot(n, [1.0, 1.0, 1.0]) > 0.0);
        let t = case_triangles(254).expect("case 254");
        let p = t[0].map(edge_mid);
        let n = cross(sub(p[1], p[0]), sub(p[2], p[0]));
        assert!(dot(n, [1.0, 1.0, 1.0]) < 0.0);
    }
}
