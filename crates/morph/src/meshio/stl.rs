//! STL: binary (80-byte header, u32 count, 50 bytes per triangle) and ASCII
//! ("solid / facet normal / outer loop / vertex ..."). Winding follows the vertex order
//! (counter-clockwise seen from outside by the STL convention); stored normals are ignored
//! because many writers fill them with zeros.

use super::parse_err;
use crate::error::MeshError;
use crate::TriMesh;
use std::io::Write;
use std::path::Path;

/// A file is binary STL when its length matches the triangle count in its header; a binary
/// file may legally start with "solid", so the size rule is checked first.
pub(super) fn is_binary(bytes: &[u8]) -> bool {
    if bytes.len() < 84 {
        return false;
    }
    let n = u32::from_le_bytes(bytes[80..84].try_into().unwrap()) as u64;
    bytes.len() as u64 == 84 + 50 * n
}

pub(super) fn parse(bytes: &[u8], path: &Path) -> Result<TriMesh, MeshError> {
    if is_binary(bytes) {
        return Ok(parse_binary(bytes));
    }
    if !bytes.starts_with(b"solid") {
        return Err(parse_err(
            "STL",
            path,
            "neither ASCII (starts with 'solid') nor binary (length = 84 + 50 x triangle count)",
        ));
    }
    parse_ascii(bytes, path)
}

fn parse_binary(bytes: &[u8]) -> TriMesh {
    let n = u32::from_le_bytes(bytes[80..84].try_into().unwrap()) as usize;
    let mut vertices = Vec::with_capacity(3 * n);
    let mut triangles = Vec::with_capacity(n);
    for t in 0..n {
        let rec = &bytes[84 + 50 * t..84 + 50 * (t + 1)];
        for k in 0..3 {
            let off = 12 + 12 * k;
            let f = |i: usize| {
                f32::from_le_bytes(rec[off + 4 * i..off + 4 * i + 4].try_into().unwrap()) as f64
            };
            vertices.push([f(0), f(1), f(2)]);
        }
        let b = 3 * t as u32;
        triangles.push([b, b + 1, b + 2]);
    }
    TriMesh::new(vertices, triangles)
}

fn parse_ascii(bytes: &[u8], path: &Path) -> Result<TriMesh, MeshError> {
    let text = std::str::from_utf8(bytes)
        .map_err(|e| parse_err("STL", path, format!("not UTF-8 text: {e}")))?;
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    let mut in_loop = 0usize;
    for (ln, line) in text.lines().enumerate() {
        let mut tok = line.split_whitespace();
        match tok.next() {
            Some("outer") => in_loop = 0,
            Some("vertex") => {
                let mut p = [0.0f64; 3];
                for c in &mut p {
                    let s = tok.next().ok_or_else(|| {
                        parse_err(
                            "STL",
                            path,
                            format!("line {}: vertex needs 3 coordinates", ln + 1),
                        )
                    })?;
                    *c = s.parse().map_err(|_| {
                        parse_err("STL", path, format!("line {}: bad number '{s}'", ln + 1))
                    })?;
                }
                vertices.push(p);
                in_loop += 1;
            }
            Some("endloop") => {
                if in_loop != 3 {
                    return Err(parse_err(
                        "STL",
                        path,
                        format!(
                            "line {}: facet with {in_loop} vertices (3 expected)",
                            ln + 1
                        ),
                    ));
                }
                let b = (vertices.len() - 3) as u32;
                triangles.push([b, b + 1, b + 2]);
                in_loop = 0;
            }
            _ => {}
        }
    }
    if in_loop != 0 {
        return Err(parse_err("STL", path, "file ends inside a facet"));
    }
    Ok(TriMesh::new(vertices, triangles))
}

pub(super) fn write_binary(w: &mut dyn Write, m: &TriMesh) -> std::io::Result<()> {
    let mut header = [b' '; 80];
    let tag = b"grainbreak binary STL";
    header[..tag.len()].copy_from_slice(tag);
    w.write_all(&header)?;
    w.write_all(&(m.triangles.len() as u32).to_le_bytes())?;
    for t in &m.triangles {
        let p = t.map(|i| m.vertices[i as usize]);
        let u = [p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2]];
        let v = [p[2][0] - p[0][0], p[2][1] - p[0][1], p[2][2] - p[0][2]];
        let mut n = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if len > 0.0 {
            n = n.map(|c| c / len);
        }
        for c in n {
            w.write_all(&(c as f32).to_le_bytes())?;
        }
        for q in p {
            for c in q {
                w.write_all(&(c as f32).to_le_bytes())?;
            }
        }
        w.write_all(&[0, 0])?;
    }
    Ok(())
}
