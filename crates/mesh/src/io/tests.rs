//! Mesh/point IO tests: round trips, the shared OBJ meshes, and each bad-input case.

use super::*;
use scene::ply::{encode_ply, Format};
use scene::test_data::data_path;

fn quad_mesh() -> Mesh {
    Mesh {
        positions: vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.25],
        ],
        triangles: vec![[0, 1, 2], [0, 2, 3]],
        normals: Some(vec![[0.0, 0.0, 1.0]; 4]),
        colors: Some(vec![
            [0.0, 1.0, 51.0 / 255.0],
            [1.0, 0.0, 0.0],
            [0.2, 0.4, 0.6],
            [1.0; 3],
        ]),
        corner_uvs: Some(vec![
            [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]],
            [[0.0, 0.0], [1.0, 1.0], [0.0, 0.5]],
        ]),
        texture: None,
    }
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write");
    p
}

#[test]
fn ply_round_trip_binary_and_ascii() {
    let m = quad_mesh();
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("m.ply");
    write_mesh_ply(&path, &m).expect("writes");
    let back = read_mesh(&path).expect("reads");
    assert_eq!(
        back, m,
        "colours are multiples of 1/255, so uchar round trip is exact"
    );
    let ascii = encode_ply(&ply::mesh_to_ply(&m), Format::Ascii, &path).expect("encodes");
    let apath = write(
        dir.path(),
        "a.ply",
        &String::from_utf8(ascii).expect("utf8"),
    );
    assert_eq!(read_mesh(&apath).expect("reads"), m);
}

#[test]
fn ply_polygons_triangulate_and_colours_scale() {
    let dir = tempfile::tempdir().expect("tempdir");
    let text = "ply\nformat ascii 1.0\nelement vertex 5\nproperty double z\nproperty double x\n\
                property double y\nproperty ushort red\nproperty ushort green\nproperty ushort blue\n\
                element face 2\nproperty list int uint vertex_index\nend_header\n\
                0 0 0 65535 0 0\n0 1 0 0 65535 0\n0 1 1 0 0 65535\n0 0 1 0 0 0\n1 0 0 0 0 0\n\
                4 0 1 2 3\n3 0 1 4\n";
    let m = read_mesh(&write(dir.path(), "p.ply", text)).expect("reads");
    assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3], [0, 1, 4]]);
    assert_eq!(
        m.positions[2],
        [1.0, 1.0, 0.0],
        "x y z by name, not by order"
    );
    assert_eq!(m.colors.as_ref().expect("colours")[1], [0.0, 1.0, 0.0]);
    assert!((m.area() - 1.5).abs() < 1e-6);
}

#[test]
fn ply_bad_faces_are_rejected() {
    let dir = tempfile::tempdir().expect("tempdir");
    let head = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
                property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n\
                0 0 0\n1 0 0\n0 1 0\n";
    let out = write(dir.path(), "o.ply", &format!("{head}3 0 1 3\n"));
    let e = read_mesh(&out).expect_err("out of range");
    assert!(matches!(e, MeshIoError::BadFace { face: 0, .. }), "{e}");
    assert!(e.to_string().contains("out of range") && e.to_string().contains("o.ply"));
    let neg = write(dir.path(), "n.ply", &format!("{head}3 0 -1 2\n"));
    assert!(matches!(read_mesh(&neg), Err(MeshIoError::BadFace { .. })));
    let two = write(dir.path(), "t.ply", &format!("{head}2 0 1\n"));
    assert!(read_mesh(&two)
        .expect_err("2 corners")
        .to_string()
        .contains("at least 3"));
    let nan = head.replace("1 0 0\n", "nan 0 0\n");
    let nan = write(dir.path(), "nan.ply", &format!("{nan}3 0 1 2\n"));
    assert!(matches!(
        read_mesh(&nan),
        Err(MeshIoError::NonFinite { vertex: 1, .. })
    ));
}

#[test]
fn obj_forms_negative_indices_and_mtllib() {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::create_dir(dir.path().join("mat")).expect("mkdir");
    write(
        dir.path(),
        "mat/m.mtl",
        "newmtl a\nKd 1 1 1\nmap_Kd -s 1 1 1 tex.png\n",
    );
    let text = "# test\nmtllib mat/m.mtl\no thing\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n\
                vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n\
                usemtl a\nf -4/-4/-1 -3/-3/-1 -2/-2/-1 -1/-1/-1\ns off\nf 1//1 3//1 4//1\nf 1 2 3\n";
    let m = read_mesh(&write(dir.path(), "q.obj", text)).expect("reads");
    assert_eq!(
        m.triangles,
        vec![[0, 1, 2], [0, 2, 3], [0, 2, 3], [0, 1, 2]]
    );
    let uv = m.corner_uvs.as_ref().expect("uvs");
    assert_eq!(uv[1], [[0.0, 0.0], [1.0, 1.0], [0.0, 1.0]]);
    assert_eq!(uv[2], [[0.0; 2]; 3], "corners without vt get zero UVs");
    assert_eq!(m.normals, Some(vec![[0.0, 0.0, 1.0]; 4]));
    assert_eq!(m.texture, Some(dir.path().join("mat").join("tex.png")));
}

#[test]
fn obj_round_trip_keeps_everything() {
    let mut m = quad_mesh();
    let dir = tempfile::tempdir().expect("tempdir");
    m.texture = Some(dir.path().join("t.png"));
    let path = dir.path().join("r.obj");
    write_mesh(&path, &m).expect("writes");
    let back = read_mesh(&path).expect("reads");
    assert_eq!(back, m);
}

#[test]
fn obj_bad_input_is_named() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cases = [
        (
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n",
            "line 4: index 4 out of range",
        ),
        (
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 0\n",
            "index 0 out of range",
        ),
        (
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2/7 3\n",
            "index 7 out of range",
        ),
        ("v 0 zero 0\n", "line 1: 'zero' is not a number"),
        ("v 0 0\n", "expected 3 numbers"),
        ("v 0 0 0\nv 1 0 0\nf 1 2\n", "at least 3"),
        (
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n",
            "'x' is not an index",
        ),
    ];
    for (text, want) in cases {
        let e = read_mesh(&write(dir.path(), "bad.obj", text)).expect_err(text);
        assert!(
            e.to_string().contains(want) && e.to_string().contains("bad.obj"),
            "{text}: {e}"
        );
    }
    let nan = write(
        dir.path(),
        "nan.obj",
        "v 0 0 0\nv NaN 0 0\nv 0 1 0\nf 1 2 3\n",
    );
    assert!(matches!(
        read_mesh(&nan),
        Err(MeshIoError::NonFinite { vertex: 1, .. })
    ));
    let missing = read_mesh(Path::new("/nonexistent/m.obj")).expect_err("missing");
    assert!(
        matches!(missing, MeshIoError::Io { .. })
            && missing.to_string().contains("/nonexistent/m.obj")
    );
    let missing = read_mesh(Path::new("/nonexistent/m.ply")).expect_err("missing");
    assert!(missing.to_string().contains("/nonexistent/m.ply"));
    assert!(matches!(
        read_mesh(Path::new("m.stl")),
        Err(MeshIoError::UnknownExtension { .. })
    ));
    // A missing material library only loses the texture.
    let m = read_mesh(&write(
        dir.path(),
        "nomtl.obj",
        "mtllib gone.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    ))
    .expect("reads");
    assert_eq!((m.texture.is_none(), m.face_count()), (true, 1));
}

#[test]
fn shared_spot_has_uvs_and_its_texture() {
    let Some(path) = data_path("shared_spot_has_uvs_and_its_texture", "meshes/spot.obj") else {
        return;
    };
    let m = read_mesh(&path).expect("reads");
    let uv = m.corner_uvs.as_ref().expect("spot has UVs");
    assert_eq!(uv.len(), m.face_count());
    // spot's atlas reaches a little past [0, 1] (wrapping); it is a real atlas, not zeros.
    assert!(uv
        .iter()
        .flatten()
        .all(|t| (-0.1..=1.1).contains(&t[0]) && (-0.1..=1.1).contains(&t[1])));
    assert!(uv.iter().flatten().any(|t| t[0] > 0.5) && uv.iter().flatten().any(|t| t[1] < 0.5));
    let tex = m.texture.as_ref().expect("texture");
    assert_eq!(
        tex.file_name().and_then(|n| n.to_str()),
        Some("spot_texture.png")
    );
    assert!(tex.is_file());
}

#[test]
fn shared_suzanne_quads_triangulate() {
    let Some(path) = data_path("shared_suzanne_quads_triangulate", "meshes/suzanne.obj") else {
        return;
    };
    let m = read_mesh(&path).expect("reads");
    // 468 quads and 32 triangles.
    assert_eq!(m.face_count(), 468 * 2 + 32);
    assert!(m.normals.is_some());
    assert!(m
        .triangles
        .iter()
        .all(|t| t[0] != t[1] && t[1] != t[2] && t[0] != t[2]));
    assert!(m.area() > 1.0);
}

#[test]
fn points_read_extra_columns_and_round_trip() {
    let p = PlyPoints {
        positions: vec![[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]],
        normals: Some(vec![[1.0, 0.0, 0.0]; 2]),
        colors: None,
        extra: vec![("w".into(), vec![0.5, 0.75])],
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("p.ply");
    write_points_ply(&path, &p).expect("writes");
    let back = read_points_ply(&path).expect("reads");
    assert_eq!(back, p);
    assert_eq!(back.extra("w"), Some(&[0.5, 0.75][..]));
}

#[test]
fn shared_point_clouds_load() {
    if let Some(path) = data_path(
        "shared_point_clouds_load",
        "eval_fixture_bunny_mm/gt/Points/stl/stl001_total.ply",
    ) {
        let p = read_points_ply(&path).expect("reads");
        assert_eq!(p.positions.len(), 148_401);
        assert!(p.normals.is_none() && p.extra.is_empty());
    }
    if let Some(path) = data_path(
        "shared_point_clouds_load",
        "reference_fixtures/dpsr/points.ply",
    ) {
        let p = read_points_ply(&path).expect("reads");
        assert_eq!(p.positions.len(), 3000);
        let w = p.extra("w").expect("weights");
        assert!(w.iter().all(|&w| (0.5..=1.0).contains(&w)));
        let n = p.normals.expect("normals");
        assert!(n
            .iter()
            .all(|n| ((n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt() - 1.0).abs() < 1e-3));
    }
}
