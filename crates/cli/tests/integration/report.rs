//! `toposurfel report`: the page of a tiny run (a synthetic sphere, a few dozen warm-up
//! iterations and the final TSDF mesh) references only images that exist, fetches nothing, and
//! shows the charts, the views, the mesh against the ground truth and the configuration; `train`
//! writes the same page at the end; a real headless browser (when one is installed) draws it as
//! a picture that is not blank; a folder that is not a run is refused with a clear message.

use crate::common::run;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// Image width and height of the tiny scene.
const RES: u32 = 32;
/// Test views of the tiny scene (fewer than the report's four, so every one is shown).
const TEST_VIEWS: usize = 3;

fn run_ok(args: &[&str]) -> String {
    let (code, stdout, stderr) = run(args);
    assert_eq!(code, 0, "{args:?}: {stderr}");
    stdout
}

/// The tiny run, trained once for every test of this file: (temp dir, run folder).
fn tiny_run() -> &'static (tempfile::TempDir, PathBuf) {
    static RUN: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    RUN.get_or_init(|| {
        let dir = tempfile::tempdir().expect("temp dir");
        let scene = dir.path().join("scene");
        let out = dir.path().join("run");
        let [s, o] = [&scene, &out].map(|p| p.to_string_lossy().into_owned());
        let res = RES.to_string();
        let tests = TEST_VIEWS.to_string();
        run_ok(&[
            "synth",
            "--shape",
            "sphere",
            "-o",
            &s,
            "--views",
            "12",
            "--test-views",
            &tests,
            "--res",
            &res,
        ]);
        run_ok(&[
            "train",
            "-s",
            &s,
            "-o",
            &o,
            "--iterations",
            "40",
            "--no-mesh-loop",
            "--white-background",
        ]);
        (dir, out)
    })
}

/// The `src` attribute of every `<img>` of `html`.
fn image_sources(html: &str) -> Vec<String> {
    html.split("<img ")
        .skip(1)
        .map(|tag| {
            let rest = tag.split("src=\"").nth(1).expect("an img with src");
            rest.split('"').next().expect("a closing quote").to_string()
        })
        .collect()
}

/// The trimmed contents of every SVG `<text>` element of `html`.
fn svg_texts(html: &str) -> Vec<String> {
    html.split("<text")
        .skip(1)
        .filter_map(|t| {
            let body = t.split_once('>')?.1;
            Some(body.split("</text>").next()?.trim().to_string())
        })
        .collect()
}

/// Variance of the grey level of an 8-bit RGB(A) image, in [0, 1]^2 units.
fn grey_variance(img: &image::RgbaImage) -> f64 {
    let grey: Vec<f64> = img
        .pixels()
        .map(|p| (f64::from(p[0]) + f64::from(p[1]) + f64::from(p[2])) / (3.0 * 255.0))
        .collect();
    let mean = grey.iter().sum::<f64>() / grey.len() as f64;
    grey.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / grey.len() as f64
}

/// Checks the page at `dir/index.html` and every image it references; returns its text.
fn check_page(dir: &Path) -> String {
    let page = dir.join("index.html");
    let html = std::fs::read_to_string(&page).unwrap_or_else(|e| panic!("{}: {e}", page.display()));
    assert!(html.starts_with("<!DOCTYPE html>"));
    assert!(!html.contains("<script"), "the page has a script");
    assert!(!html.contains("href="), "the page links to something");
    // The only URL is the SVG namespace, which browsers never fetch.
    let urls = html.matches("http").count();
    let namespaces = html.matches("xmlns=\"http://www.w3.org/2000/svg\"").count();
    assert_eq!(urls, namespaces, "the page refers to the network");

    for heading in [
        "Summary",
        "Mesh against the ground truth",
        "Training",
        "Views",
        "Configuration",
    ] {
        assert!(
            html.contains(&format!("<h2>{heading}</h2>")),
            "no section {heading}"
        );
    }
    let texts = svg_texts(&html);
    for chart in [
        "Losses",
        "PSNR",
        "SSIM",
        "Surfel count",
        "Step time by phase",
    ] {
        assert!(texts.iter().any(|t| t == chart), "no chart {chart}");
    }
    assert!(html.contains("test PSNR"), "no test score");
    // The only setting the run changed from the defaults (besides those --white-background and
    // --no-mesh-loop set) comes first, highlighted.
    assert!(html.contains("<tr class=\"differs\"><td>iterations</td><td>40</td>"));

    let sources = image_sources(&html);
    // Every test view, each as GT | render | error | depth | normal | mesh | mesh error.
    assert_eq!(sources.len(), TEST_VIEWS * 7, "{sources:?}");
    let mut mesh_seen = false;
    for src in &sources {
        assert!(
            !src.starts_with('/') && !src.contains(".."),
            "{src} is not beside the page"
        );
        let path = dir.join(src);
        let img = image::open(&path)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
            .to_rgba8();
        assert_eq!(img.dimensions(), (RES, RES), "{src}");
        if src.ends_with("_render.png") || src.ends_with("_gt.png") {
            assert!(grey_variance(&img) > 1e-3, "{src} is flat");
        }
        if src.ends_with("_mesh.png") {
            mesh_seen |= img.pixels().any(|p| p[0] < 250);
        }
    }
    assert!(mesh_seen, "the final mesh is in no view");
    html
}

#[test]
fn report_of_a_tiny_run_references_only_images_that_exist() {
    let (dir, out) = tiny_run();
    // Written by train at the end.
    check_page(&out.join("report"));
    // And on demand, elsewhere.
    let elsewhere = dir.path().join("elsewhere");
    let o = out.to_string_lossy();
    let e = elsewhere.to_string_lossy();
    let stdout = run_ok(&["report", &o, "-o", &e]);
    assert_eq!(
        stdout.trim(),
        elsewhere.join("index.html").to_string_lossy()
    );
    check_page(&elsewhere);
}

#[test]
fn report_refuses_a_folder_that_is_not_a_run() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path().to_string_lossy();
    let (code, _, stderr) = run(&["report", &d]);
    assert_eq!(code, 1);
    assert!(stderr.contains("not a train output folder"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let missing = dir.path().join("missing");
    let (code, _, stderr) = run(&["report", &missing.to_string_lossy()]);
    assert_eq!(code, 1);
    assert!(stderr.contains("not a folder"), "{stderr}");
}

/// `chromium` or `chromium-browser` on PATH.
fn browser() -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .flat_map(|d| ["chromium", "chromium-browser"].map(|b| d.join(b)))
        .find(|p| p.is_file())
}

#[test]
fn report_page_draws_in_a_headless_browser() {
    let Some(browser) = browser() else {
        println!("skipped: no chromium or chromium-browser on PATH");
        return;
    };
    let (dir, out) = tiny_run();
    let page = out.join("report").join("index.html");
    let shot = dir.path().join("screenshot.png");
    let profile = tempfile::tempdir().expect("temp dir");
    // --no-sandbox: CI runs as root, where Chromium refuses its sandbox.
    let mut child = Command::new(&browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            "--window-size=1200,2000",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg(format!("--screenshot={}", shot.display()))
        .arg(format!("file://{}", page.display()))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("the browser starts");
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().expect("waiting for the browser") {
            break status;
        }
        if start.elapsed() > Duration::from_secs(120) {
            let _ = child.kill();
            panic!("{} took over 120 s", browser.display());
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(status.success(), "{}: {status}", browser.display());
    let img = image::open(&shot).expect("a PNG screenshot").to_rgba8();
    assert_eq!(img.dimensions(), (1200, 2000));
    // A blank page is one flat colour; the report is mostly white with text, charts and images.
    let variance = grey_variance(&img);
    assert!(
        variance > 1e-3,
        "the screenshot is nearly blank (variance {variance})"
    );
    let dark = img.pixels().filter(|p| p[0] < 128).count();
    assert!(
        dark > 2_000,
        "only {dark} dark pixels: text and charts are missing"
    );
}
