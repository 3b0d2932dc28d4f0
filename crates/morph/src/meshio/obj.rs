//! Wavefront OBJ: `v x y z` and `f i j k ...` (1-based, negative = relative, `i/t/n` forms);
//! everything else (normals, texture coordinates, groups, materials) is ignored.

use super::parse_err;
use crate::error::MeshError;
use crate::TriMesh;
use std::io::Write;
use std::path::Path;

pub(super) fn parse(bytes: &[u8], path: &Path) -> Result<TriMesh, MeshError> {
    let text = std::str::from_utf8(bytes)
        .map_err(|e| parse_err("OBJ", path, format!("not UTF-8 text: {e}")))?;
    let mut vertices: Vec<[f64; 3]> = Vec::new();
    let mut triangles = Vec::new();
    let mut poly: Vec<u32> = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let err = |m: String| parse_err("OBJ", path, format!("line {}: {m}", ln + 1));
        let mut tok = line.split_whitespace();
        match tok.next() {
            Some("v") => {
                let mut p = [0.0; 3];
                for c in &mut p {
                    let s = tok
                        .next()
                        .ok_or_else(|| err("vertex needs 3 coordinates".into()))?;
                    *c = s.parse().map_err(|_| err(format!("bad number '{s}'")))?;
                }
                vertices.push(p);
            }
            Some("f") => {
                poly.clear();
                for s in tok {
                    let first = s.split('/').next().unwrap_or("");
                    let i: i64 = first
                        .parse()
                        .map_err(|_| err(format!("bad face index '{s}'")))?;
                    let n = vertices.len() as i64;
                    let idx = if i > 0 { i - 1 } else { n + i };
                    if i == 0 || idx < 0 || idx >= n {
                        return Err(err(format!("face index {i} out of range (1..={n} so far)")));
                    }
                    poly.push(idx as u32);
                }
                if poly.len() < 3 {
                    return Err(err(format!("face with {} vertices", poly.len())));
                }
                for k in 1..poly.len() - 1 {
                    triangles.push([poly[0], poly[k], poly[k + 1]]);
                }
            }
            _ => {}
        }
    }
    Ok(TriMesh::new(vertices, triangles))
}

pub(super) fn write(w: &mut dyn Write, m: &TriMesh) -> std::io::Result<()> {
    writeln!(
        w,
        "# grainbreak mesh: {} vertices, {} triangles",
        m.vertices.len(),
        m.triangles.len()
    )?;
    for v in &m.vertices {
        writeln!(w, "v {:e} {:e} {:e}", v[0], v[1], v[2])?;
    }
    for t in &m.triangles {
        writeln!(w, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1)?;
    }
    Ok(())
}
