fn main() {
    let dir = std::path::PathBuf::from("/work/shared/data/eval_fixture_bunny_mm");
    let mesh = mesh::io::read_mesh(&dir.join("data/bunny_decimated_mm.ply")).unwrap();
    let pts = eval::sampling::sample_dtu_grid(&mesh, 0.2, 1 << 30).unwrap();
    let t = std::time::Instant::now();
    let mut order: Vec<u32> = (0..pts.len() as u32).collect();
    eval::rng::SplitMix64::new(0).shuffle(&mut order);
    eprintln!("shuffle {:?}", t.elapsed());
    let t = std::time::Instant::now();
    let mut cells: Vec<[i64;3]> = pts.iter().map(|p| p.map(|c| (c/0.2).floor() as i64)).collect();
    cells.sort_unstable();
    eprintln!("sort {:?}", t.elapsed());
    let mut runs = std::collections::HashMap::<[i64;2], usize>::new();
    for c in &cells { *runs.entry([c[0],c[1]]).or_default() += 1; }
    let max = runs.values().max().unwrap();
    eprintln!("columns {} max {}", runs.len(), max);
    let t = std::time::Instant::now();
    let th = eval::sampling::thin_by_radius(&pts, 0.2, 0);
    eprintln!("thin {:?} {}", t.elapsed(), th.len());
}
