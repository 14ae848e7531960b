//! Reading back the binary mesh PLYs bodyfuse writes (`bodyfuse::io::write_mesh_ply`), for the
//! test binaries that check fitted meshes (`tests/fit.rs`, `tests/service.rs`).
use bodyfuse::geom::Point3;

/// Vertices of a binary little-endian PLY mesh as bodyfuse writes it (float x, y, z first).
pub fn read_mesh_vertices(path: &std::path::Path) -> Vec<Point3> {
    let bytes = std::fs::read(path).unwrap();
    let end = b"end_header\n";
    let at = bytes.windows(end.len()).position(|w| w == end).unwrap() + end.len();
    let header = String::from_utf8_lossy(&bytes[..at]);
    let n: usize = header
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    let f = |i: usize| f32::from_le_bytes(bytes[at + 4 * i..at + 4 * i + 4].try_into().unwrap()) as f64;
    (0..n).map(|k| Point3::new(f(3 * k), f(3 * k + 1), f(3 * k + 2))).collect()
}
