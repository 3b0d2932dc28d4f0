//! Mesh files: binary STL, PLY and OBJ export; STL (ASCII and binary), PLY (ASCII and
//! binary) and OBJ import. Hand-written rather than through stl_io / ply-rs because the three
//! formats are short, and owning the parsers gives errors with line numbers, a single welding
//! rule and no extra dependency tree.
//!
//! Readers return an indexed mesh welded on exactly equal coordinates (STL stores a triangle
//! soup), polygons fan-triangulated. Units are whatever the file uses (STL has none); the
//! caller scales.

mod obj;
mod ply;
mod stl;

use crate::error::MeshError;
use crate::TriMesh;
use std::io::Write;
use std::path::Path;

/// Mesh file formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum MeshFormat {
    /// STL (stereolithography triangles).
    Stl,
    /// PLY (Stanford polygon format).
    Ply,
    /// Wavefront OBJ.
    Obj,
}

impl MeshFormat {
    /// Format from the file extension (case-insensitive).
    pub fn from_path(path: &Path) -> Option<MeshFormat> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "stl" => Some(MeshFormat::Stl),
            "ply" => Some(MeshFormat::Ply),
            "obj" => Some(MeshFormat::Obj),
            _ => None,
        }
    }

    /// Format from the first bytes (PLY magic, binary-STL size rule, "solid", OBJ keywords).
    fn sniff(bytes: &[u8]) -> Option<MeshFormat> {
        if bytes.starts_with(b"ply") {
            return Some(MeshFormat::Ply);
        }
        if stl::is_binary(bytes) || bytes.starts_with(b"solid") {
            return Some(MeshFormat::Stl);
        }
        let head = String::from_utf8_lossy(&bytes[..bytes.len().min(4096)]);
        if head.lines().any(|l| l.trim_start().starts_with("v ")) {
            return Some(MeshFormat::Obj);
        }
        None
    }
}

/// Reads a triangle mesh from an STL (ASCII or binary), PLY (ASCII or binary) or OBJ file,
/// chosen by extension, or by content when the extension is unknown. The mesh is welded on
/// exactly coincident vertices and its indices and coordinates validated; it is not required
/// to be closed (see [`read_closed_mesh`]).
pub fn read_mesh(path: impl AsRef<Path>) -> Result<TriMesh, MeshError> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| MeshError::Io {
        path: path.into(),
        source,
    })?;
    let format = MeshFormat::from_path(path)
        .or_else(|| MeshFormat::sniff(&bytes))
        .ok_or_else(|| MeshError::UnsupportedFormat { path: path.into() })?;
    let mesh = match format {
        MeshFormat::Stl => stl::parse(&bytes, path)?,
        MeshFormat::Ply => ply::parse(&bytes, path)?,
        MeshFormat::Obj => obj::parse(&bytes, path)?,
    };
    mesh.validate()?;
    let mesh = mesh.weld_exact();
    mesh.validate()?;
    Ok(mesh)
}

/// [`read_mesh`], then [`TriMesh::repaired`]: consistent outward winding is restored where
/// possible; an open or non-manifold surface is rejected with [`MeshError::Open`] /
/// [`MeshError::NonManifold`], because its volume and inertia would be meaningless.
pub fn read_closed_mesh(path: impl AsRef<Path>) -> Result<TriMesh, MeshError> {
    read_mesh(path)?.repaired()
}

/// Writes `mesh` as binary STL (f32), binary little-endian PLY (f64 vertices) or OBJ (17
/// significant digits), chosen by extension, atomically (temporary file in the same folder,
/// then rename).
pub fn write_mesh(path: impl AsRef<Path>, mesh: &TriMesh) -> Result<(), MeshError> {
    let path = path.as_ref();
    mesh.validate()?;
    let format = MeshFormat::from_path(path)
        .ok_or_else(|| MeshError::UnsupportedFormat { path: path.into() })?;
    write_atomic(path, |w| match format {
        MeshFormat::Stl => stl::write_binary(w, mesh),
        MeshFormat::Ply => ply::write_binary(w, mesh),
        MeshFormat::Obj => obj::write(w, mesh),
    })
}

/// Writes through grainbreak_volume's atomic writer, so a crash never leaves a truncated mesh.
pub(crate) fn write_atomic(
    path: &Path,
    f: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), MeshError> {
    grainbreak_volume::atomic::write_atomic_io(path, |w| f(w)).map_err(|source| MeshError::Io {
        path: path.into(),
        source,
    })
}

pub(crate) fn parse_err(format: &'static str, path: &Path, msg: impl Into<String>) -> MeshError {
    MeshError::Parse {
        format,
        path: path.into(),
        msg: msg.into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::box_mesh;

    fn check_round_trip(ext: &str, tol: f64) {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join(format!("box.{ext}"));
        let m = box_mesh([3.0, 2.0, 1.0], [0.25, 0.5, 0.125]);
        write_mesh(&p, &m).unwrap();
        let r = read_closed_mesh(&p).unwrap();
        assert_eq!(r.triangles.len(), 12);
        assert_eq!(r.vertices.len(), 8);
        assert!((r.signed_volume() - 6.0).abs() < tol, "{ext}");
        assert!((r.area() - m.area()).abs() < tol, "{ext}");
        // No temporary file left behind.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn round_trips() {
        check_round_trip("stl", 1e-6);
        check_round_trip("ply", 1e-14);
        check_round_trip("obj", 1e-14);
    }

    #[test]
    fn ascii_stl_and_ascii_ply_and_obj_text() {
        let dir = tempfile::tempdir().unwrap();
        let m = box_mesh([1.0, 1.0, 1.0], [0.0; 3]);
        let mut s = String::from("solid t\n");
        for t in &m.triangles {
            s.push_str("facet normal 0 0 0\n outer loop\n");
            for &i in t {
                let v = m.vertices[i as usize];
                s.push_str(&format!("  vertex {} {} {}\n", v[0], v[1], v[2]));
            }
            s.push_str(" endloop\nendfacet\n");
        }
        s.push_str("endsolid t\n");
        let p = dir.path().join("a.stl");
        std::fs::write(&p, &s).unwrap();
        assert!((read_closed_mesh(&p).unwrap().signed_volume() - 1.0).abs() < 1e-12);

        let mut ply = format!(
            "ply\nformat ascii 1.0\ncomment x\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
            m.vertices.len(),
            m.triangles.len() / 2
        );
        for v in &m.vertices {
            ply.push_str(&format!("{} {} {} 7\n", v[0], v[1], v[2]));
        }
        // Quads (pairs of triangles sharing an edge) exercise the polygon fan.
        let quads = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        for q in quads {
            ply.push_str(&format!("4 {} {} {} {}\n", q[0], q[1], q[2], q[3]));
        }
        let p = dir.path().join("a.ply");
        std::fs::write(&p, &ply).unwrap();
        let r = read_closed_mesh(&p).unwrap();
        assert_eq!(r.triangles.len(), 12);
        assert!((r.signed_volume() - 1.0).abs() < 1e-12);

        let mut obj = String::from("# cube\no c\n");
        for v in &m.vertices {
            obj.push_str(&format!("v {} {} {}\n", v[0], v[1], v[2]));
        }
        obj.push_str("vn 0 0 1\n");
        for q in quads {
            obj.push_str(&format!(
                "f {}//1 {}//1 {}//1 -{}\n",
                q[0] + 1,
                q[1] + 1,
                q[2] + 1,
                8 - q[3]
            ));
        }
        let p = dir.path().join("a.obj");
        std::fs::write(&p, &obj).unwrap();
        assert!((read_closed_mesh(&p).unwrap().signed_volume() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn malformed_files_give_errors() {
        let dir = tempfile::tempdir().unwrap();
        let cases: [(&str, &[u8]); 6] = [
            ("t.stl", b"solid x\nfacet normal 0 0 0\nouter loop\nvertex 0 0 0\nvertex 1 0\nendloop\n"),
            ("u.stl", b"\x00\x01garbage"),
            ("t.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\n0\n"),
            ("u.ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n3 0 1 2\n"),
            ("t.obj", b"v 0 0 0\nv 1 0 0\nf 1 2 9\n"),
            ("e.obj", b"# nothing\n"),
        ];
        for (name, data) in cases {
            let p = dir.path().join(name);
            std::fs::write(&p, data).unwrap();
            let e = read_mesh(&p);
            assert!(e.is_err(), "{name} should fail");
        }
        assert!(matches!(
            read_mesh(dir.path().join("missing.stl")),
            Err(MeshError::Io { .. })
        ));
        assert!(matches!(
            write_mesh(dir.path().join("x.vtk"), &box_mesh([1.0; 3], [0.0; 3])),
            Err(MeshError::UnsupportedFormat { .. })
        ));
    }

    #[test]
    fn open_rock_mesh_rejected() {
        let p = Path::new("/work/shared/data/rock-blocks/STL/SP1A.stl");
        if !p.exists() {
            eprintln!("skipping: {} not present", p.display());
            return;
        }
        let m = read_mesh(p).unwrap();
        let t = m.topology();
        assert!(t.boundary_edges > 0);
        let e = read_closed_mesh(p).unwrap_err();
        assert!(matches!(e, MeshError::Open { .. }), "{e}");
        assert!(e.to_string().contains("not closed"));
        // The closed boulders are accepted; volume as in the data README (trimesh).
        let p2 = Path::new("/work/shared/data/rock-blocks/STL/SP2A.stl");
        let v = read_closed_mesh(p2).unwrap().signed_volume();
        assert!((v - 0.414).abs() < 0.001, "SP2A volume {v}");
    }
}
