//! PLY (Stanford polygon format): ASCII, binary little- and big-endian. Reads the `x, y, z`
//! vertex properties (any scalar type) and the `vertex_indices` / `vertex_index` face list;
//! other properties and elements are skipped. Writes binary little-endian with double
//! coordinates so a round trip is lossless.

use super::parse_err;
use crate::error::MeshError;
use crate::TriMesh;
use std::io::Write;
use std::path::Path;

#[derive(Clone, Copy, PartialEq, Debug)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Scalar> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }
}

enum Prop {
    Scalar(Scalar, String),
    List(Scalar, Scalar, String),
}

struct Element {
    name: String,
    count: usize,
    props: Vec<Prop>,
}

#[derive(Clone, Copy, PartialEq)]
enum Encoding {
    Ascii,
    Le,
    Be,
}

/// Sequential reader over the body, ASCII tokens or binary values.
struct Body<'a> {
    bytes: &'a [u8],
    pos: usize,
    enc: Encoding,
}

impl Body<'_> {
    fn next(&mut self, t: Scalar) -> Result<f64, String> {
        if self.enc == Encoding::Ascii {
            while self.pos < self.bytes.len() && self.bytes[self.pos].is_ascii_whitespace() {
                self.pos += 1;
            }
            let start = self.pos;
            while self.pos < self.bytes.len() && !self.bytes[self.pos].is_ascii_whitespace() {
                self.pos += 1;
            }
            if start == self.pos {
                return Err("unexpected end of data".into());
            }
            let s = std::str::from_utf8(&self.bytes[start..self.pos])
                .map_err(|_| "non-ASCII number".to_string())?;
            return s.parse::<f64>().map_err(|_| format!("bad number '{s}'"));
        }
        let n = t.size();
        if self.pos + n > self.bytes.len() {
            return Err("unexpected end of binary data".into());
        }
        let mut b = [0u8; 8];
        b[..n].copy_from_slice(&self.bytes[self.pos..self.pos + n]);
        if self.enc == Encoding::Be {
            b[..n].reverse();
        }
        self.pos += n;
        Ok(match t {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::I32 => i32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            Scalar::U32 => u32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            Scalar::F32 => f32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            Scalar::F64 => f64::from_le_bytes(b),
        })
    }
}

pub(super) fn parse(bytes: &[u8], path: &Path) -> Result<TriMesh, MeshError> {
    let err = |m: String| parse_err("PLY", path, m);
    let end = find(bytes, b"end_header").ok_or_else(|| err("no end_header line".into()))?;
    let mut body_start = end + b"end_header".len();
    // The header ends with "\n" or "\r\n".
    if bytes.get(body_start) == Some(&b'\r') {
        body_start += 1;
    }
    if bytes.get(body_start) == Some(&b'\n') {
        body_start += 1;
    }
    let header =
        std::str::from_utf8(&bytes[..end]).map_err(|_| err("header is not ASCII".into()))?;
    let mut enc = None;
    let mut elements: Vec<Element> = Vec::new();
    for (ln, line) in header.lines().enumerate() {
        let t: Vec<&str> = line.split_whitespace().collect();
        let bad = |m: &str| err(format!("header line {}: {m}", ln + 1));
        match t.first().copied() {
            Some("format") => {
                enc = Some(match t.get(1).copied() {
                    Some("ascii") => Encoding::Ascii,
                    Some("binary_little_endian") => Encoding::Le,
                    Some("binary_big_endian") => Encoding::Be,
                    _ => return Err(bad("unknown format")),
                })
            }
            Some("element") => {
                let count = t
                    .get(2)
                    .and_then(|s| s.parse().ok())
                    .ok_or_else(|| bad("element needs a count"))?;
                elements.push(Element {
                    name: t.get(1).unwrap_or(&"").to_string(),
                    count,
                    props: Vec::new(),
                });
            }
            Some("property") => {
                let el = elements
                    .last_mut()
                    .ok_or_else(|| bad("property before any element"))?;
                if t.get(1) == Some(&"list") {
                    let (c, i) = (
                        t.get(2).and_then(|s| Scalar::parse(s)),
                        t.get(3).and_then(|s| Scalar::parse(s)),
                    );
                    match (c, i, t.get(4)) {
                        (Some(c), Some(i), Some(n)) => {
                            el.props.push(Prop::List(c, i, n.to_string()))
                        }
                        _ => return Err(bad("bad list property")),
                    }
                } else {
                    match (t.get(1).and_then(|s| Scalar::parse(s)), t.get(2)) {
                        (Some(s), Some(n)) => el.props.push(Prop::Scalar(s, n.to_string())),
                        _ => return Err(bad("bad property")),
                    }
                }
            }
            _ => {}
        }
    }
    let enc = enc.ok_or_else(|| err("no format line".into()))?;
    let mut body = Body {
        bytes: &bytes[body_start..],
        pos: 0,
        enc,
    };
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    let mut poly = Vec::new();
    for el in &elements {
        let xyz = ["x", "y", "z"].map(|n| {
            el.props
                .iter()
                .position(|p| matches!(p, Prop::Scalar(_, m) if m == n))
        });
        if el.name == "vertex" && xyz.iter().any(|p| p.is_none()) {
            return Err(err("vertex element lacks x, y or z".into()));
        }
        // Guard absurd counts before reserving memory.
        if el.count > bytes.len() {
            return Err(err(format!(
                "element {} claims {} entries in a {}-byte file",
                el.name,
                el.count,
                bytes.len()
            )));
        }
        for i in 0..el.count {
            let mut p = [0.0f64; 3];
            for (k, prop) in el.props.iter().enumerate() {
                match prop {
                    Prop::Scalar(t, _) => {
                        let v = body
                            .next(*t)
                            .map_err(|m| err(format!("{} {i}: {m}", el.name)))?;
                        if let Some(c) = xyz.iter().position(|q| *q == Some(k)) {
                            p[c] = v;
                        }
                    }
                    Prop::List(ct, it, name) => {
                        let n = body
                            .next(*ct)
                            .map_err(|m| err(format!("{} {i}: {m}", el.name)))?;
                        if !(0.0..=1e6).contains(&n) || n.fract() != 0.0 {
                            return Err(err(format!("{} {i}: bad list length {n}", el.name)));
                        }
                        poly.clear();
                        for _ in 0..n as usize {
                            poly.push(
                                body.next(*it)
                                    .map_err(|m| err(format!("{} {i}: {m}", el.name)))?,
                            );
                        }
                        if el.name == "face" && (name == "vertex_indices" || name == "vertex_index")
                        {
                            if poly.len() < 3 {
                                return Err(err(format!("face {i} has {} vertices", poly.len())));
                            }
                            if let Some(b) = poly
                                .iter()
                                .find(|v| **v < 0.0 || v.fract() != 0.0 || **v >= u32::MAX as f64)
                            {
                                return Err(err(format!("face {i}: bad vertex index {b}")));
                            }
                            for k in 1..poly.len() - 1 {
                                triangles.push([
                                    poly[0] as u32,
                                    poly[k] as u32,
                                    poly[k + 1] as u32,
                                ]);
                            }
                        }
                    }
                }
            }
            if el.name == "vertex" {
                vertices.push(p);
            }
        }
    }
    Ok(TriMesh::new(vertices, triangles))
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

pub(super) fn write_binary(w: &mut dyn Write, m: &TriMesh) -> std::io::Result<()> {
    write!(
        w,
        "ply\nformat binary_little_endian 1.0\ncomment grainbreak mesh\nelement vertex {}\n\
         property double x\nproperty double y\nproperty double z\nelement face {}\n\
         property list uchar uint vertex_indices\nend_header\n",
        m.vertices.len(),
        m.triangles.len()
    )?;
    for v in &m.vertices {
        for c in v {
            w.write_all(&c.to_le_bytes())?;
        }
    }
    for t in &m.triangles {
        w.write_all(&[3u8])?;
        for i in t {
            w.write_all(&i.to_le_bytes())?;
        }
    }
    Ok(())
}
