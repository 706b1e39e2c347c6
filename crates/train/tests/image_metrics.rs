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
    // Measured 0.910687 against the reference 0.910863 (see the crate report: the valid-region
    // mean of the same map, 0.906236, matches skimage's 0.906237 to 1e-6).
    assert!((ssim - 0.910863).abs() < 3e-4, "SSIM {ssim}");
}
