//! PSNR and SSIM against the shared oracle fixture (`image_metric_fixture`, torch reference).

#[test]
fn psnr_and_ssim_reproduce_the_fixture() {
    let Some(dir) = scene::test_data::data_path(
        "psnr_and_ssim_reproduce_the_fixture",
        "image_metric_fixture",
    ) else {
        return;
    };
    let gt = scene::images::decode(&dir.join("gt_lego_test_r0_white.png")).expect("gt");
    let render = scene::images::decode(&dir.join("render_blur1_noise3.png")).expect("render");
    let (w, h) = (gt.rgb.width as usize, gt.rgb.height as usize);
    let psnr = train::psnr(&render.rgb.data, &gt.rgb.data);
    let ssim = f64::from(train::ssim(&render.rgb.data, &gt.rgb.data, w, h, 3));
    eprintln!("PSNR {psnr:.6} SSIM {ssim:.6}");
    assert!((psnr - 28.959293).abs() < 1e-4, "PSNR {psnr}");
    // The fixture's 0.910863 is torch's float32 result; torch computes the same formula in
    // float64 as 0.910689 (checked with torch 2.15 on these two files): the 1.7e-4 gap is float32
    // cancellation in `E[x^2] - mu^2` on the flat white background. The training loss is the
    // exact value; `eval::image_metrics::ssim_torch_f32` reproduces the float32 number for
    // paper tables.
    assert!((ssim - 0.910689).abs() < 2e-5, "SSIM {ssim}");
}
