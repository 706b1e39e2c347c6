//! The report page: one self-contained `index.html` (inline CSS and SVG, no scripts, nothing
//! fetched) whose images are PNG files beside it, referenced by relative paths so the folder
//! can be moved or archived as a whole.

use super::config_diff::ConfigRow;
use super::picture::{inferno, viridis, INSIDE, OUTSIDE};
use super::views::ERROR_FULL_SCALE;
use std::fmt::Write;

/// One row of the image table: a view and its panels (paths relative to the page).
pub struct ViewRow {
    pub name: String,
    pub files: Vec<String>,
}

/// Everything the page shows.
pub struct Page {
    pub title: String,
    /// Label and value pairs under the title (run and scene folders).
    pub header: Vec<(String, String)>,
    pub summary: Vec<(String, String)>,
    /// Empty when the scene has no ground truth.
    pub geometry: Vec<(String, String)>,
    /// Things the reader should know (what is missing and why).
    pub notes: Vec<String>,
    /// SVG documents.
    pub charts: Vec<String>,
    /// What the views are, e.g. "4 of 10 test views".
    pub views_caption: String,
    pub view_columns: Vec<String>,
    pub view_rows: Vec<ViewRow>,
    /// The proxy snapshots over stage 2 from the first view: (caption, file).
    pub proxy_strip: Vec<(String, String)>,
    /// Whether the panels are small enough to be shown enlarged with square pixels.
    pub small_images: bool,
    /// Saturation distance of the mesh error colouring, when it is shown.
    pub mesh_error_scale: Option<f64>,
    /// Phase, warm-up mean, stage-2 mean.
    pub timings: Vec<[String; 3]>,
    pub config: Vec<ConfigRow>,
}

const STYLE: &str = "
body { font-family: system-ui, sans-serif; margin: 24px; color: #222; max-width: 1400px; }
h1 { font-size: 22px; margin-bottom: 4px; } h2 { font-size: 18px; margin-top: 28px; }
table { border-collapse: collapse; font-size: 14px; }
td, th { padding: 3px 10px; border-bottom: 1px solid #e4e4e4; text-align: left; vertical-align: top; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
.header td { border: none; padding: 1px 10px 1px 0; color: #555; }
.charts { display: grid; grid-template-columns: repeat(auto-fill, minmax(520px, 1fr)); gap: 8px; }
.charts svg { width: 100%; height: auto; }
.views img { width: 150px; display: block; }
.views.small img { image-rendering: pixelated; }
.views td, .views th { border: none; padding: 2px; font-size: 12px; text-align: center; }
.views th.name { text-align: right; font-weight: normal; padding-right: 6px; }
.legend { font-size: 13px; color: #444; margin: 6px 0; }
.bar { display: inline-block; width: 120px; height: 10px; vertical-align: middle; margin: 0 4px; }
.differs td { background: #fff6dd; }
.note { color: #8a4b00; }
";

/// HTML-escaped `text`.
fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for ch in text.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// `x` rounded to four decimals; in exponent form below 1e-3 or from 1e4 on.
fn short(x: f64) -> String {
    if x == 0.0 || (1e-3..1e4).contains(&x.abs()) {
        format!("{}", (x * 1e4).round() / 1e4)
    } else {
        format!("{x:.3e}")
    }
}

/// A CSS gradient through `colours` (each in [0, 1]).
fn gradient(colours: &[[f32; 3]]) -> String {
    let stops: Vec<String> = colours
        .iter()
        .map(|c| {
            let [r, g, b] = c.map(|x| (x.clamp(0.0, 1.0) * 255.0).round() as u8);
            format!("rgb({r},{g},{b})")
        })
        .collect();
    format!(
        "<span class=\"bar\" style=\"background: linear-gradient(to right, {})\"></span>",
        stops.join(", ")
    )
}

/// A two-column table; `class` "header" is the plain one under the title, others align numbers.
fn table(out: &mut String, rows: &[(String, String)], class: &str) {
    let _ = writeln!(out, "<table class=\"{class}\">");
    let value_class = if class == "header" {
        ""
    } else {
        " class=\"num\""
    };
    for (k, v) in rows {
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td{value_class}>{}</td></tr>",
            escape(k),
            escape(v)
        );
    }
    out.push_str("</table>\n");
}

/// The page as HTML text.
pub fn render(page: &Page) -> String {
    let mut out = String::new();
    let _ = write!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <title>{}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n<h1>{}</h1>\n",
        escape(&page.title),
        escape(&page.title)
    );
    table(&mut out, &page.header, "header");
    for note in &page.notes {
        let _ = writeln!(out, "<p class=\"note\">{}</p>", escape(note));
    }
    out.push_str("<h2>Summary</h2>\n");
    table(&mut out, &page.summary, "summary");
    if !page.geometry.is_empty() {
        out.push_str("<h2>Mesh against the ground truth</h2>\n");
        table(&mut out, &page.geometry, "geometry");
    }
    if !page.charts.is_empty() {
        out.push_str("<h2>Training</h2>\n<div class=\"charts\">\n");
        for svg in &page.charts {
            out.push_str(svg);
            out.push('\n');
        }
        out.push_str("</div>\n");
    }
    views(&mut out, page);
    proxy_strip(&mut out, &page.proxy_strip);
    if !page.timings.is_empty() {
        out.push_str(
            "<h2>Step time by phase</h2>\n<p class=\"legend\">Mean seconds per logged \
             iteration.</p>\n<table>\n<tr><th>phase</th><th>warm-up</th><th>stage 2</th></tr>\n",
        );
        for [phase, warm, stage2] in &page.timings {
            let _ = writeln!(
                out,
                "<tr><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
                escape(phase),
                escape(warm),
                escape(stage2)
            );
        }
        out.push_str("</table>\n");
    }
    config(&mut out, &page.config);
    out.push_str("</body>\n</html>\n");
    out
}

fn views(out: &mut String, page: &Page) {
    if page.view_rows.is_empty() {
        return;
    }
    let _ = writeln!(
        out,
        "<h2>Views</h2>\n<p class=\"legend\">{}</p>",
        escape(&page.views_caption)
    );
    let _ = writeln!(
        out,
        "<p class=\"legend\">error: 0 {} {ERROR_FULL_SCALE} mean absolute difference \
         &nbsp; depth: near {} far &nbsp; normal: camera space (x red, y green, toward the viewer \
         blue)</p>",
        gradient(&[inferno(0.0), inferno(0.5), inferno(1.0)]),
        gradient(&[viridis(1.0), viridis(0.5), viridis(0.0)]),
    );
    if page.view_columns.iter().any(|c| c.starts_with("mesh")) {
        out.push_str(
            "<p class=\"legend\">mesh: the final mesh through the mesh rasteriser, headlight \
             shading; orange where a face is seen from behind</p>\n",
        );
    }
    if let Some(scale) = page.mesh_error_scale {
        let scale = short(scale);
        let _ = writeln!(
            out,
            "<p class=\"legend\">mesh error: signed distance of each vertex to the ground \
             truth, inside {scale} {} {scale} outside (95% of the vertices are within)</p>",
            gradient(&[INSIDE, [1.0; 3], OUTSIDE])
        );
    }
    let class = if page.small_images {
        "views small"
    } else {
        "views"
    };
    let _ = writeln!(out, "<table class=\"{class}\">\n<tr><th></th>");
    for c in &page.view_columns {
        let _ = write!(out, "<th>{}</th>", escape(c));
    }
    out.push_str("</tr>\n");
    for row in &page.view_rows {
        let _ = write!(out, "<tr><th class=\"name\">{}</th>", escape(&row.name));
        for (file, caption) in row.files.iter().zip(&page.view_columns) {
            let _ = write!(
                out,
                "<td><img src=\"{}\" alt=\"{} {}\"></td>",
                escape(file),
                escape(&row.name),
                escape(caption)
            );
        }
        out.push_str("</tr>\n");
    }
    out.push_str("</table>\n");
}

fn proxy_strip(out: &mut String, strip: &[(String, String)]) {
    if strip.is_empty() {
        return;
    }
    out.push_str(
        "<h2>Proxy mesh over stage 2</h2>\n<p class=\"legend\">The differentiable proxy (DPSR \
         + marching cubes) as saved during stage 2, from the first view above.</p>\n\
         <table class=\"views\">\n<tr>",
    );
    for (caption, _) in strip {
        let _ = write!(out, "<th>{}</th>", escape(caption));
    }
    out.push_str("</tr>\n<tr>");
    for (caption, file) in strip {
        let _ = write!(
            out,
            "<td><img src=\"{}\" alt=\"proxy, {}\"></td>",
            escape(file),
            escape(caption)
        );
    }
    out.push_str("</tr>\n</table>\n");
}

fn config(out: &mut String, rows: &[ConfigRow]) {
    if rows.is_empty() {
        return;
    }
    let differing = rows.iter().filter(|r| r.differs).count();
    let _ = writeln!(
        out,
        "<h2>Configuration</h2>\n<p class=\"legend\">{differing} of {} settings differ from \
         the defaults of <code>toposurfel train</code> (highlighted, first).</p>\n<table>\n\
         <tr><th>setting</th><th>value</th><th>default</th></tr>",
        rows.len()
    );
    for r in rows {
        let _ = writeln!(
            out,
            "<tr{}><td>{}</td><td>{}</td><td>{}</td></tr>",
            if r.differs { " class=\"differs\"" } else { "" },
            escape(&r.key),
            escape(&r.value),
            escape(r.default.as_deref().unwrap_or("(none)"))
        );
    }
    out.push_str("</table>\n");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn report_page_escapes_text_and_references_its_images_relatively() {
        let page = Page {
            title: "run <a&b>".into(),
            header: vec![],
            summary: vec![("surfels".into(), "12".into())],
            geometry: vec![],
            notes: vec![],
            charts: vec!["<svg></svg>".into()],
            views_caption: "2 test views".into(),
            view_columns: vec!["render".into()],
            view_rows: vec![ViewRow {
                name: "r_0".into(),
                files: vec!["img/00_render.png".into()],
            }],
            proxy_strip: vec![(
                "stage-2 iteration 250".into(),
                "img/proxy_000250.png".into(),
            )],
            small_images: true,
            mesh_error_scale: None,
            timings: vec![],
            config: vec![],
        };
        let html = render(&page);
        assert!(html.contains("<title>run &lt;a&amp;b&gt;</title>"));
        assert!(html.contains("<img src=\"img/00_render.png\""));
        assert!(html.contains("<img src=\"img/proxy_000250.png\""));
        assert!(html.contains("Proxy mesh over stage 2"));
        assert!(html.contains("<svg></svg>"));
        assert!(!html.contains("<script"));
    }

    #[test]
    fn report_scale_numbers_are_short() {
        assert_eq!(short(0.02840), "0.0284");
        assert_eq!(short(1.0421), "1.0421");
        assert_eq!(short(2.5e-5), "2.500e-5");
    }
}
