use super::*;
use crate::testing::test_context;
use mesh::dpsr::prior::surface_prior_keep;
use mesh::dpsr::DpsrSolver;
use scene::rng::SplitMix64;

/// `count` points on a sphere inside the unit cube with outward unit normals.
fn sphere(rng: &mut SplitMix64, count: usize) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let (centre, radius) = ([0.5f32, 0.47, 0.52], 0.3f32);
    let mut points = Vec::with_capacity(count);
    let mut normals = Vec::with_capacity(count);
    while points.len() < count {
        let v = [0; 3].map(|_| rng.range_f32(-1.0, 1.0));
        let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if !(0.1..=1.0).contains(&len) {
            continue;
        }
        let nrm = v.map(|x| x / len);
        points.push([0, 1, 2].map(|a| centre[a] + radius * nrm[a]));
        normals.push(nrm);
    }
    (points, normals)
}

/// Direct 3D DFT in f64, one axis at a time (each a plain `O(R)` sum per output).
fn direct_dft(data: &[[f32; 2]], r: usize) -> Vec<[f64; 2]> {
    let mut cur: Vec<[f64; 2]> = data
        .iter()
        .map(|c| [f64::from(c[0]), f64::from(c[1])])
        .collect();
    for stride in [1, r, r * r] {
        let mut next = vec![[0.0f64; 2]; cur.len()];
        for (n, out) in next.iter_mut().enumerate() {
            let q = (n / stride) % r;
            let base = n - q * stride;
            for t in 0..r {
                let a = -2.0 * std::f64::consts::PI * ((q * t) % r) as f64 / r as f64;
                let x = cur[base + t * stride];
                out[0] += x[0] * a.cos() - x[1] * a.sin();
                out[1] += x[0] * a.sin() + x[1] * a.cos();
            }
        }
        cur = next;
    }
    cur
}

#[test]
fn radices_cover_products_of_2_3_5_only() {
    for r in [4, 6, 8, 10, 24, 40, 48, 64, 96, 128, 160] {
        let rad = radices(r).unwrap_or_default();
        assert_eq!(rad.iter().product::<u32>() as usize, r, "{r}");
    }
    for r in [7, 14, 28, 44, 98] {
        assert!(radices(r).is_none(), "{r}");
    }
}

#[test]
fn fft_matches_direct_dft() {
    let Some(ctx) = test_context() else { return };
    let mut rng = SplitMix64::new(7);
    for r in [6, 8, 10, 12, 20] {
        let solver = GpuDpsr::new(&ctx, r, 0.0).expect("solver");
        let data: Vec<[f32; 2]> = (0..r * r * r)
            .map(|_| [rng.range_f32(-1.0, 1.0), rng.range_f32(-1.0, 1.0)])
            .collect();
        let gpu = solver.fft_only(&ctx, &data).expect("fft");
        let reference = direct_dft(&data, r);
        let scale = reference
            .iter()
            .map(|c| c[0].hypot(c[1]))
            .fold(0.0f64, f64::max);
        let err = gpu
            .iter()
            .zip(&reference)
            .map(|(g, c)| (f64::from(g[0]) - c[0]).hypot(f64::from(g[1]) - c[1]))
            .fold(0.0f64, f64::max);
        eprintln!("fft R = {r}: max |gpu - dft| = {err:.3e} (max |dft| = {scale:.3e})");
        assert!(err <= 2e-6 * scale, "R = {r}: {err} vs {scale}");
    }
}

/// GPU vs CPU forward: max |phi_gpu - phi_cpu| and the relative shift / corner differences.
fn compare(ctx: &GpuContext, r: usize, sigma: f64, prior: bool, count: usize) -> f32 {
    let mut rng = SplitMix64::new(1000 + r as u64);
    let (points, normals) = sphere(&mut rng, count);
    // Per-point weights as the trainer's w n.
    let vectors: Vec<[f32; 3]> = normals
        .iter()
        .map(|n| {
            let w = rng.range_f32(0.5, 1.5);
            n.map(|x| w * x)
        })
        .collect();
    let keep = prior.then(|| surface_prior_keep(&points[..count / 4], r));
    let mut cpu = DpsrSolver::<f32>::new(r, sigma).expect("cpu solver");
    cpu.set_surface_prior(keep.clone()).expect("cpu prior");
    let expected = cpu
        .forward(&points, &vectors)
        .expect("cpu forward")
        .to_vec();
    let (cs, cc) = cpu.shift_and_corner().expect("cpu stats");

    let mut gpu = GpuDpsr::new(ctx, r, sigma).expect("gpu solver");
    gpu.set_surface_prior(keep).expect("gpu prior");
    gpu.forward(ctx, &points, &vectors).expect("gpu forward");
    let field = gpu.read_field(ctx).expect("read field");
    let (gs, gc) = gpu.shift_and_corner().expect("gpu stats");
    assert_eq!(field.len(), expected.len());
    let diff = field
        .iter()
        .zip(&expected)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    let range = expected.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    eprintln!(
        "R = {r}, sigma = {sigma}, prior = {prior}, {count} points: max |gpu - cpu| = {diff:.3e} \
         (max |phi| = {range:.3}); shift {gs:.6e} vs {cs:.6e}, corner {gc:.6e} vs {cc:.6e}"
    );
    assert!((gs - cs).abs() <= 1e-4 * cc.abs(), "shift {gs} vs {cs}");
    assert!((gc - cc).abs() <= 1e-4 * cc.abs(), "corner {gc} vs {cc}");
    assert!(
        (field[0] - 0.5).abs() < 1e-5 || prior,
        "corner value {}",
        field[0]
    );
    diff
}

#[test]
fn forward_matches_cpu_power_of_two_no_prior() {
    let Some(ctx) = test_context() else { return };
    assert!(compare(&ctx, 32, 0.0, false, 3000) < 1e-5);
}

#[test]
fn forward_matches_cpu_mixed_radix_with_prior_and_sigma() {
    let Some(ctx) = test_context() else { return };
    // 24 = 2^3 3, 40 = 2^3 5, 48 = 2^4 3.
    assert!(compare(&ctx, 24, 0.0, true, 2000) < 1e-5);
    assert!(compare(&ctx, 40, 1.5, false, 3000) < 1e-5);
    assert!(compare(&ctx, 48, 2.0, true, 3000) < 1e-5);
}

#[test]
fn forward_is_deterministic() {
    let Some(ctx) = test_context() else { return };
    let mut rng = SplitMix64::new(3);
    let (points, normals) = sphere(&mut rng, 2000);
    let mut gpu = GpuDpsr::new(&ctx, 20, 0.0).expect("solver");
    gpu.forward(&ctx, &points, &normals).expect("forward");
    let a = gpu.read_field(&ctx).expect("read");
    gpu.forward(&ctx, &points, &normals).expect("forward");
    let b = gpu.read_field(&ctx).expect("read");
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
}

#[test]
fn bad_inputs_are_errors() {
    let Some(ctx) = test_context() else { return };
    let err = GpuDpsr::new(&ctx, 28, 0.0).expect_err("R = 28 has the factor 7");
    assert!(err.to_string().contains("R = 28"), "{err}");
    assert!(GpuDpsr::new(&ctx, 2, 0.0).is_err());
    assert!(GpuDpsr::new(&ctx, 16, -1.0).is_err());
    let mut gpu = GpuDpsr::new(&ctx, 8, 0.0).expect("solver");
    let p = [[0.31f32, 0.42, 0.6], [0.7, 0.55, 0.35]];
    let v = [[1.0f32, 0.0, 0.0]; 2];
    let empty = gpu.forward(&ctx, &[], &[]).expect_err("empty");
    assert!(empty
        .to_string()
        .contains(&DpsrError::EmptyPoints.to_string()));
    assert!(matches!(
        gpu.forward(&ctx, &p, &v[..1]),
        Err(GpuError::LengthMismatch { .. })
    ));
    assert!(gpu.forward(&ctx, &[[1.5, 0.5, 0.5]], &v[..1]).is_err());
    assert!(gpu.forward(&ctx, &[[f32::NAN, 0.5, 0.5]], &v[..1]).is_err());
    let degenerate = gpu
        .forward(&ctx, &p, &[[0.0; 3]; 2])
        .expect_err("zero vectors");
    assert!(degenerate
        .to_string()
        .contains(&DpsrError::Degenerate.to_string()));
    assert!(gpu.shift_and_corner().is_none());
    assert!(gpu.set_surface_prior(Some(vec![1.0; 7])).is_err());
    gpu.forward(&ctx, &p, &v).expect("valid after errors");
}

#[test]
fn field_buffer_feeds_device_marching_cubes() {
    let Some(ctx) = test_context() else { return };
    let mut rng = SplitMix64::new(11);
    let (points, normals) = sphere(&mut rng, 2000);
    let r = 24;
    let mut gpu = GpuDpsr::new(&ctx, r, 0.0).expect("solver");
    gpu.forward(&ctx, &points, &normals).expect("forward");
    let iso = crate::isosurface::marching_cubes_device(&ctx, gpu.field_buffer(), [r; 3], 0.0, None)
        .expect("marching cubes");
    let field = gpu.read_field(&ctx).expect("read");
    let cpu = mesh::isosurface::marching_cubes(&field, [r; 3], 0.0).expect("cpu marching cubes");
    eprintln!(
        "sphere at R = {r}: {} vertices, {} triangles",
        iso.vertex_count, iso.triangle_count
    );
    assert!(iso.triangle_count > 100);
    assert_eq!(iso.triangle_count, cpu.triangles.len());
}

#[test]
fn forward_from_device_points_equals_forward_from_host_points() {
    let Some(ctx) = test_context() else { return };
    let mut rng = SplitMix64::new(5);
    let (p, n) = sphere(&mut rng, 2000);
    let mut sums = [0.0f64; 3];
    for v in &n {
        for d in 0..3 {
            sums[d] += f64::from(v[d].abs());
        }
    }
    let mut host = GpuDpsr::new(&ctx, 24, 0.5).expect("dpsr");
    host.forward(&ctx, &p, &n).expect("host forward");
    let a = host.read_field(&ctx).expect("field");
    let pb = storage_from(&ctx, "points", &p).expect("upload");
    let vb = storage_from(&ctx, "vectors", &n).expect("upload");
    let mut dev = GpuDpsr::new(&ctx, 24, 0.5).expect("dpsr");
    dev.forward_device(&ctx, &pb, &vb, p.len(), sums)
        .expect("device forward");
    // Same points, same fixed-point scale: the same field, bit for bit.
    assert_eq!(dev.read_field(&ctx).expect("field"), a);
    assert_eq!(dev.shift_and_corner(), host.shift_and_corner());
    // The backward runs from it too.
    let g = vec![1e-3f32; 24 * 24 * 24];
    let gh = host.backward(&ctx, &g).expect("host backward");
    let gd = dev.backward(&ctx, &g).expect("device backward");
    assert_eq!(gh, gd);
    for bad in [
        dev.forward_device(&ctx, &pb, &vb, 0, sums),
        dev.forward_device(&ctx, &pb, &vb, p.len() + 1, sums),
        dev.forward_device(&ctx, &pb, &vb, p.len(), [0.0; 3]),
        dev.forward_device(&ctx, &pb, &vb, p.len(), [f64::NAN, 1.0, 1.0]),
    ] {
        assert!(bad.is_err());
    }
}
