use super::super::GpuDpsr;
use crate::buffers::storage_from;
use crate::error::GpuError;
use crate::testing::test_context;
use crate::GpuContext;
use mesh::dpsr::prior::surface_prior_keep;
use mesh::dpsr::{DpsrError, DpsrGrads, DpsrSolver};
use scene::rng::SplitMix64;

/// `count` points on a sphere inside the unit cube with outward normals times random weights.
fn weighted_sphere(rng: &mut SplitMix64, count: usize) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let (centre, radius) = ([0.5f32, 0.47, 0.52], 0.3f32);
    let mut points = Vec::with_capacity(count);
    let mut vectors = Vec::with_capacity(count);
    while points.len() < count {
        let v = [0; 3].map(|_| rng.range_f32(-1.0, 1.0));
        let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if !(0.1..=1.0).contains(&len) {
            continue;
        }
        let w = rng.range_f32(0.5, 1.5);
        points.push([0, 1, 2].map(|a| centre[a] + radius * v[a] / len));
        vectors.push(v.map(|x| w * x / len));
    }
    (points, vectors)
}

fn widen(v: &[[f32; 3]]) -> Vec<[f64; 3]> {
    v.iter().map(|p| p.map(f64::from)).collect()
}

/// `max |a - b| / max |b|` over all components.
fn relative_error<T: Copy + Into<f64>>(a: &[[f32; 3]], b: &[[T; 3]]) -> f64 {
    assert_eq!(a.len(), b.len());
    let mut diff = 0.0f64;
    let mut scale = 0.0f64;
    for (x, y) in a.iter().zip(b) {
        for k in 0..3 {
            let y: f64 = y[k].into();
            diff = diff.max((f64::from(x[k]) - y).abs());
            scale = scale.max(y.abs());
        }
    }
    diff / scale
}

/// GPU vs CPU backward (f32 and f64) for one random `dL/dphi`; returns the relative errors
/// against the f32 CPU (points, vectors).
fn compare(ctx: &GpuContext, r: usize, sigma: f64, prior: bool, count: usize) -> (f64, f64) {
    let mut rng = SplitMix64::new(2000 + r as u64);
    let (points, vectors) = weighted_sphere(&mut rng, count);
    let keep = prior.then(|| surface_prior_keep(&points[..count / 4], r));
    let grad_phi: Vec<f32> = (0..r * r * r).map(|_| rng.range_f32(-1.0, 1.0)).collect();

    let mut cpu = DpsrSolver::<f32>::new(r, sigma).expect("cpu solver");
    cpu.set_surface_prior(keep.clone()).expect("cpu prior");
    cpu.forward(&points, &vectors).expect("cpu forward");
    let expected = cpu
        .backward(&points, &vectors, &grad_phi)
        .expect("cpu backward");

    let (points64, vectors64) = (widen(&points), widen(&vectors));
    let mut cpu64 = DpsrSolver::<f64>::new(r, sigma).expect("f64 solver");
    cpu64
        .set_surface_prior(
            keep.as_ref()
                .map(|k| k.iter().copied().map(f64::from).collect()),
        )
        .expect("f64 prior");
    cpu64.forward(&points64, &vectors64).expect("f64 forward");
    let grad64: Vec<f64> = grad_phi.iter().copied().map(f64::from).collect();
    let exact = cpu64
        .backward(&points64, &vectors64, &grad64)
        .expect("f64 backward");

    let mut gpu = GpuDpsr::new(ctx, r, sigma).expect("gpu solver");
    gpu.set_surface_prior(keep).expect("gpu prior");
    gpu.forward(ctx, &points, &vectors).expect("gpu forward");
    let got = gpu.backward(ctx, &grad_phi).expect("gpu backward");
    assert!(got
        .points
        .iter()
        .chain(&got.vectors)
        .flatten()
        .all(|x| x.is_finite()));

    let (ep, ev) = (
        relative_error(&got.points, &expected.points),
        relative_error(&got.vectors, &expected.vectors),
    );
    let (ep64, ev64) = (
        relative_error(&got.points, &exact.points),
        relative_error(&got.vectors, &exact.vectors),
    );
    let (cp64, cv64) = (
        relative_error(&expected.points, &exact.points),
        relative_error(&expected.vectors, &exact.vectors),
    );
    eprintln!(
        "backward R = {r}, sigma = {sigma}, prior = {prior}, {count} points: max rel. error vs \
         CPU f32: points {ep:.2e}, vectors {ev:.2e}; vs CPU f64: points {ep64:.2e}, vectors \
         {ev64:.2e} (CPU f32 vs f64: {cp64:.2e}, {cv64:.2e})"
    );
    (ep, ev)
}

const TOLERANCE: f64 = 1e-5;

#[test]
fn backward_matches_cpu_power_of_two() {
    let Some(ctx) = test_context() else { return };
    let (p, v) = compare(&ctx, 32, 0.0, false, 3000);
    assert!(p < TOLERANCE && v < TOLERANCE, "{p} {v}");
    let (p, v) = compare(&ctx, 32, 1.0, true, 3000);
    assert!(p < TOLERANCE && v < TOLERANCE, "{p} {v}");
}

#[test]
fn backward_matches_cpu_mixed_radix() {
    let Some(ctx) = test_context() else { return };
    // 24 = 2^3 3 and 40 = 2^3 5 (9 transform passes); 20 = 4 5 (6 passes: the adjoint's
    // transform starts in the other buffer).
    for (r, sigma, prior, count) in [
        (24, 0.0, true, 2000),
        (40, 1.5, false, 3000),
        (20, 0.5, true, 1500),
    ] {
        let (p, v) = compare(&ctx, r, sigma, prior, count);
        assert!(p < TOLERANCE && v < TOLERANCE, "R = {r}: {p} {v}");
    }
}

fn bits(g: &DpsrGrads<f32>) -> Vec<u32> {
    g.points
        .iter()
        .chain(&g.vectors)
        .flatten()
        .map(|x| x.to_bits())
        .collect()
}

#[test]
fn backward_is_deterministic_and_repeatable() {
    let Some(ctx) = test_context() else { return };
    let mut rng = SplitMix64::new(5);
    let r = 20;
    let (points, vectors) = weighted_sphere(&mut rng, 2000);
    let grad_phi: Vec<f32> = (0..r * r * r).map(|_| rng.range_f32(-1.0, 1.0)).collect();
    let mut gpu = GpuDpsr::new(&ctx, r, 0.0).expect("solver");
    gpu.set_surface_prior(Some(surface_prior_keep(&points[..500], r)))
        .expect("prior");
    gpu.forward(&ctx, &points, &vectors).expect("forward");
    let field = gpu.read_field(&ctx).expect("field");
    let a = gpu.backward(&ctx, &grad_phi).expect("backward");
    // Again for the same forward (from the saved field), and after a fresh forward.
    let b = gpu.backward(&ctx, &grad_phi).expect("second backward");
    gpu.forward(&ctx, &points, &vectors).expect("forward");
    let c = gpu
        .backward(&ctx, &grad_phi)
        .expect("backward after forward");
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(bits(&a), bits(&c));
    // The device variant gives the same gradients.
    let buffer = storage_from(&ctx, "test field gradient", &grad_phi).expect("upload");
    gpu.backward_device(&ctx, &buffer).expect("device backward");
    let d = gpu.read_grads(&ctx).expect("read");
    assert_eq!(bits(&a), bits(&d));
    // The backward leaves the field alone (marching cubes may still read it).
    let again = gpu.read_field(&ctx).expect("field");
    assert!(field
        .iter()
        .zip(&again)
        .all(|(x, y)| x.to_bits() == y.to_bits()));
}

#[test]
fn backward_errors() {
    let Some(ctx) = test_context() else { return };
    let r = 8;
    let mut gpu = GpuDpsr::new(&ctx, r, 0.0).expect("solver");
    let grad = vec![0.5f32; r * r * r];
    let early = gpu.backward(&ctx, &grad).expect_err("no forward");
    assert!(
        early
            .to_string()
            .contains(&DpsrError::NoForward.to_string()),
        "{early}"
    );
    assert!(gpu.read_grads(&ctx).is_err());
    let p = [[0.31f32, 0.42, 0.6], [0.7, 0.55, 0.35]];
    let v = [[1.0f32, 0.2, -0.3], [0.1, -1.0, 0.4]];
    gpu.forward(&ctx, &p, &v).expect("forward");
    assert!(matches!(
        gpu.backward(&ctx, &grad[1..]),
        Err(GpuError::LengthMismatch { .. })
    ));
    let short = storage_from(&ctx, "short gradient", &grad[..100]).expect("upload");
    assert!(matches!(
        gpu.backward_device(&ctx, &short),
        Err(GpuError::LengthMismatch { .. })
    ));
    // fft_only before the first backward destroys the raw solve: an error, not garbage.
    let data = vec![[0.0f32; 2]; r * r * r];
    gpu.fft_only(&ctx, &data).expect("fft");
    assert!(gpu.backward(&ctx, &grad).is_err());
    gpu.forward(&ctx, &p, &v).expect("forward");
    let a = gpu.backward(&ctx, &grad).expect("backward");
    assert_eq!(a.points.len(), 2);
    // After it, the saved field survives fft_only.
    gpu.fft_only(&ctx, &data).expect("fft");
    let b = gpu.backward(&ctx, &grad).expect("backward after fft_only");
    assert_eq!(bits(&a), bits(&b));
    // A failed forward leaves no forward to differentiate.
    assert!(gpu.forward(&ctx, &p, &[[0.0; 3]; 2]).is_err());
    assert!(gpu.backward(&ctx, &grad).is_err());
}
