fn main() {
    let d = std::path::PathBuf::from("/work/shared/data/image_metric_fixture");
    let a = eval::image_metrics::load_rgb(&d.join("render_blur1_noise3.png")).unwrap();
    let b = eval::image_metrics::load_rgb(&d.join("gt_lego_test_r0_white.png")).unwrap();
    let a32: Vec<f32> = a.data.iter().map(|&v| v as f32).collect();
    let b32: Vec<f32> = b.data.iter().map(|&v| v as f32).collect();
    println!("train f32 {}", train::losses::ssim::ssim(&a32, &b32, 400, 400, 3));
    println!("train f32 swapped {}", train::losses::ssim::ssim(&b32, &a32, 400, 400, 3));
}
