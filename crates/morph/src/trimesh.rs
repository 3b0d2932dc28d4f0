//! An indexed triangle mesh: the surface representation shared by meshing, the mesh readers and
//! writers, shape measures and the crusher.

use crate::error::MeshError;

/// Indexed triangle mesh. Vertices are in metres; triangles are counter-clockwise seen from
/// outside (outward normals by the right-hand rule) when the mesh is closed and oriented.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TriMesh {
    /// Vertex positions (x, y, z), m.
    pub vertices: Vec<[f64; 3]>,
    /// Vertex indices of each triangle, counter-clockwise from outside.
    pub triangles: Vec<[u32; 3]>,
}

/// Edge-level topology of a mesh, from [`TriMesh::topology`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Topology {
    /// Vertices referenced by at least one triangle.
    pub n_vertices: usize,
    /// Undirected edges.
    pub n_edges: usize,
    /// Triangles.
    pub n_triangles: usize,
    /// Edges used by exactly one triangle (holes).
    pub boundary_edges: usize,
    /// Edges used by three or more triangles.
    pub nonmanifold_edges: usize,
    /// Two-triangle edges traversed twice in the same direction (inconsistent winding).
    pub misoriented_edges: usize,
    /// Euler characteristic V - E + F (2 for each closed genus-0 component).
    pub euler: i64,
}

impl Topology {
    /// Closed, 2-manifold along every edge and consistently oriented.
    pub fn is_closed_oriented(&self) -> bool {
        self.n_triangles > 0
            && self.boundary_edges == 0
            && self.nonmanifold_edges == 0
            && self.misoriented_edges == 0
    }
}

impl TriMesh {
    /// Wraps vertex (metres) and triangle (outward counter-clockwise) lists without checking
    /// them; use [`TriMesh::validate`] or [`TriMesh::check_closed`] on untrusted data.
    pub fn new(vertices: Vec<[f64; 3]>, triangles: Vec<[u32; 3]>) -> Self {
        Self {
            vertices,
            triangles,
        }
    }

    /// Signed enclosed volume by the divergence theorem (positive for an outward-oriented
    /// closed mesh). Meaningless for an open mesh.
    pub fn signed_volume(&self) -> f64 {
        let mut v6 = 0.0;
        for t in &self.triangles {
            let a = self.vertices[t[0] as usize];
            let b = self.vertices[t[1] as usize];
            let c = self.vertices[t[2] as usize];
            v6 += a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                + a[2] * (b[0] * c[1] - b[1] * c[0]);
        }
        v6 / 6.0
    }

    /// Surface area: the sum of triangle areas.
    pub fn area(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let a = self.vertices[t[0] as usize];
                let b = self.vertices[t[1] as usize];
                let c = self.vertices[t[2] as usize];
                let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
                let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
                let n = [
                    u[1] * v[2] - u[2] * v[1],
                    u[2] * v[0] - u[0] * v[2],
                    u[0] * v[1] - u[1] * v[0],
                ];
                0.5 * (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt()
            })
            .sum()
    }
}

impl TriMesh {
    /// Checks that there is at least one triangle, every index is in range and every
    /// coordinate is finite.
    pub fn validate(&self) -> Result<(), MeshError> {
        if self.triangles.is_empty() {
            return Err(MeshError::Empty);
        }
        if let Some(index) = self
            .vertices
            .iter()
            .position(|v| v.iter().any(|c| !c.is_finite()))
        {
            return Err(MeshError::NonFinite { index });
        }
        let n = self.vertices.len();
        for (ti, t) in self.triangles.iter().enumerate() {
            for &i in t {
                if i as usize >= n {
                    return Err(MeshError::BadIndex {
                        triangle: ti,
                        index: i,
                        n_vertices: n,
                    });
                }
            }
        }
        Ok(())
    }

    /// Undirected edges with, for each, the triangles using it and the direction in which each
    /// traverses it (`true` = from the smaller to the larger vertex index). Sorting rather than
    /// hashing keeps the result independent of hash seeds.
    fn edge_uses(&self) -> Vec<(u64, u32, bool)> {
        let mut e: Vec<(u64, u32, bool)> = Vec::with_capacity(self.triangles.len() * 3);
        for (ti, t) in self.triangles.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                let (lo, hi, fwd) = if a < b { (a, b, true) } else { (b, a, false) };
                e.push((((lo as u64) << 32) | hi as u64, ti as u32, fwd));
            }
        }
        e.sort_unstable();
        e
    }

    /// Edge topology: boundary, non-manifold and mis-oriented edge counts and the Euler
    /// characteristic. Indices must be valid ([`TriMesh::validate`]).
    pub fn topology(&self) -> Topology {
        let e = self.edge_uses();
        let (mut n_edges, mut boundary, mut nonmanifold, mut misoriented) = (0, 0, 0, 0);
        let mut i = 0;
        while i < e.len() {
            let mut j = i + 1;
            while j < e.len() && e[j].0 == e[i].0 {
                j += 1;
            }
            n_edges += 1;
            match j - i {
                1 => boundary += 1,
                2 => {
                    if e[i].2 == e[i + 1].2 {
                        misoriented += 1
                    }
                }
                _ => nonmanifold += 1,
            }
            i = j;
        }
        let mut used = vec![false; self.vertices.len()];
        for t in &self.triangles {
            for &v in t {
                used[v as usize] = true;
            }
        }
        let n_vertices = used.iter().filter(|u| **u).count();
        Topology {
            n_vertices,
            n_edges,
            n_triangles: self.triangles.len(),
            boundary_edges: boundary,
            nonmanifold_edges: nonmanifold,
            misoriented_edges: misoriented,
            euler: n_vertices as i64 - n_edges as i64 + self.triangles.len() as i64,
        }
    }

    /// Euler characteristic V - E + F of the referenced vertices, edges and triangles.
    pub fn euler_characteristic(&self) -> i64 {
        self.topology().euler
    }

    /// Succeeds when the mesh is valid, closed (every edge in exactly two triangles),
    /// consistently oriented and encloses a positive volume (outward normals). This is the
    /// precondition of [`crate::mass_properties`] and [`crate::mesh_to_voxels`].
    pub fn check_closed(&self) -> Result<(), MeshError> {
        self.validate()?;
        let t = self.topology();
        if t.boundary_edges > 0 {
            return Err(MeshError::Open {
                boundary_edges: t.boundary_edges,
            });
        }
        if t.nonmanifold_edges > 0 {
            return Err(MeshError::NonManifold {
                edges: t.nonmanifold_edges,
            });
        }
        if t.misoriented_edges > 0 {
            return Err(MeshError::Inconsistent {
                edges: t.misoriented_edges,
            });
        }
        let v = self.signed_volume();
        if !(v.abs() > 0.0) {
            return Err(MeshError::ZeroVolume);
        }
        if v < 0.0 {
            return Err(MeshError::Inconsistent { edges: 0 });
        }
        Ok(())
    }

    /// Merges vertices with bit-identical coordinates (how STL triangle soups encode shared
    /// corners), drops triangles that collapse onto a repeated vertex and vertices no triangle
    /// uses. Vertex order follows first use, so the result is deterministic.
    pub fn weld_exact(&self) -> TriMesh {
        let mut map =
            std::collections::HashMap::<[u64; 3], u32>::with_capacity(self.vertices.len());
        let mut remap = vec![u32::MAX; self.vertices.len()];
        let mut vertices = Vec::new();
        let mut triangles = Vec::with_capacity(self.triangles.len());
        for t in &self.triangles {
            let mut nt = [0u32; 3];
            for k in 0..3 {
                let old = t[k] as usize;
                if remap[old] == u32::MAX {
                    let p = self.vertices[old];
                    // +0.0 so that -0.0 and 0.0 weld together.
                    let key = [
                        (p[0] + 0.0).to_bits(),
                        (p[1] + 0.0).to_bits(),
                        (p[2] + 0.0).to_bits(),
                    ];
                    let id = *map.entry(key).or_insert_with(|| {
                        vertices.push(p);
                        (vertices.len() - 1) as u32
                    });
                    remap[old] = id;
                }
                nt[k] = remap[old];
            }
            if nt[0] != nt[1] && nt[1] != nt[2] && nt[0] != nt[2] {
                triangles.push(nt);
            }
        }
        TriMesh {
            vertices,
            triangles,
        }
    }

    /// The mesh's connected pieces (triangles joined through shared vertices), each with its
    /// own compact vertex list, in the order of their first triangle (deterministic).
    pub fn bodies(&self) -> Vec<TriMesh> {
        let nv = self.vertices.len();
        // Vertex -> triangles, as a CSR table.
        let mut start = vec![0usize; nv + 1];
        for t in &self.triangles {
            for &v in t {
                start[v as usize + 1] += 1;
            }
        }
        for i in 0..nv {
            start[i + 1] += start[i];
        }
        let mut fill = start.clone();
        let mut tri_of = vec![0usize; start[nv]];
        for (k, t) in self.triangles.iter().enumerate() {
            for &v in t {
                tri_of[fill[v as usize]] = k;
                fill[v as usize] += 1;
            }
        }
        let mut body = vec![usize::MAX; self.triangles.len()];
        let mut n = 0;
        let mut stack = Vec::new();
        for seed in 0..self.triangles.len() {
            if body[seed] != usize::MAX {
                continue;
            }
            body[seed] = n;
            stack.push(seed);
            while let Some(k) = stack.pop() {
                for &v in &self.triangles[k] {
                    for &j in &tri_of[start[v as usize]..start[v as usize + 1]] {
                        if body[j] == usize::MAX {
                            body[j] = n;
                            stack.push(j);
                        }
                    }
                }
            }
            n += 1;
        }
        let mut out = vec![TriMesh::default(); n];
        let mut remap = vec![u32::MAX; nv];
        for (k, t) in self.triangles.iter().enumerate() {
            let m = &mut out[body[k]];
            let mut nt = [0u32; 3];
            for (j, &v) in t.iter().enumerate() {
                if remap[v as usize] == u32::MAX {
                    remap[v as usize] = m.vertices.len() as u32;
                    m.vertices.push(self.vertices[v as usize]);
                }
                nt[j] = remap[v as usize];
            }
            m.triangles.push(nt);
        }
        out
    }

    /// Reverses every triangle (inside out).
    pub fn flip(&mut self) {
        for t in &mut self.triangles {
            t.swap(1, 2);
        }
    }

    /// Repairs what can be repaired without inventing geometry, then checks closedness:
    /// welds exactly coincident vertices, drops collapsed triangles, makes the winding
    /// consistent across each connected component (breadth-first propagation over shared
    /// edges) and turns each component outward (positive signed volume). Open or
    /// non-manifold meshes are rejected, not patched: filling holes would change V and A.
    /// Components are each made outward, so internal cavities are not supported here.
    pub fn repaired(&self) -> Result<TriMesh, MeshError> {
        self.validate()?;
        let mut m = self.weld_exact();
        m.validate()?;
        let topo = m.topology();
        if topo.boundary_edges > 0 {
            return Err(MeshError::Open {
                boundary_edges: topo.boundary_edges,
            });
        }
        if topo.nonmanifold_edges > 0 {
            return Err(MeshError::NonManifold {
                edges: topo.nonmanifold_edges,
            });
        }
        if topo.misoriented_edges > 0 || m.signed_volume() <= 0.0 {
            m.orient_components()?;
        }
        m.check_closed()?;
        Ok(m)
    }

    fn orient_components(&mut self) -> Result<(), MeshError> {
        let nt = self.triangles.len();
        let e = self.edge_uses();
        // neighbours[t][k]: triangle across edge k, with manifold edges only (checked before).
        let mut nb: Vec<Vec<(u32, u64)>> = vec![Vec::with_capacity(3); nt];
        let mut i = 0;
        while i + 1 < e.len() {
            if e[i].0 == e[i + 1].0 {
                nb[e[i].1 as usize].push((e[i + 1].1, e[i].0));
                nb[e[i + 1].1 as usize].push((e[i].1, e[i].0));
                i += 2;
            } else {
                i += 1;
            }
        }
        let dir = |t: &[u32; 3], key: u64| -> bool {
            let (lo, hi) = ((key >> 32) as u32, key as u32);
            (0..3).any(|k| t[k] == lo && t[(k + 1) % 3] == hi)
        };
        let mut comp = vec![u32::MAX; nt];
        let mut n_comp = 0u32;
        let mut bad = 0usize;
        for seed in 0..nt {
            if comp[seed] != u32::MAX {
                continue;
            }
            comp[seed] = n_comp;
            let mut queue = std::collections::VecDeque::from([seed]);
            while let Some(t) = queue.pop_front() {
                for &(n, key) in &nb[t] {
                    let n = n as usize;
                    let same = dir(&self.triangles[t], key) == dir(&self.triangles[n], key);
                    if comp[n] == u32::MAX {
                        if same {
                            self.triangles[n].swap(1, 2);
                        }
                        comp[n] = n_comp;
                        queue.push_back(n);
                    } else if same {
                        bad += 1;
                    }
                }
            }
            n_comp += 1;
        }
        if bad > 0 {
            // Non-orientable (Moebius-like) surface.
            return Err(MeshError::Inconsistent { edges: bad / 2 });
        }
        let mut vol = vec![0.0f64; n_comp as usize];
        for (ti, t) in self.triangles.iter().enumerate() {
            vol[comp[ti] as usize] += tet6(
                self.vertices[t[0] as usize],
                self.vertices[t[1] as usize],
                self.vertices[t[2] as usize],
            );
        }
        for (ti, t) in self.triangles.iter_mut().enumerate() {
            if vol[comp[ti] as usize] < 0.0 {
                t.swap(1, 2);
            }
        }
        Ok(())
    }

    /// Axis-aligned bounds (min, max) of all vertices.
    pub fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for v in &self.vertices {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
        (lo, hi)
    }

    /// The mesh with every vertex mapped to `rotation * (v - center) + translation`.
    pub fn transformed(
        &self,
        rotation: &[[f64; 3]; 3],
        center: [f64; 3],
        translation: [f64; 3],
    ) -> TriMesh {
        let vertices = self
            .vertices
            .iter()
            .map(|v| {
                let d = [v[0] - center[0], v[1] - center[1], v[2] - center[2]];
                let mut o = translation;
                for r in 0..3 {
                    o[r] += rotation[r][0] * d[0] + rotation[r][1] * d[1] + rotation[r][2] * d[2];
                }
                o
            })
            .collect();
        TriMesh {
            vertices,
            triangles: self.triangles.clone(),
        }
    }

    /// The mesh with every coordinate multiplied by `factor` (e.g. mm -> m).
    pub fn scaled(&self, factor: f64) -> TriMesh {
        TriMesh {
            vertices: self
                .vertices
                .iter()
                .map(|v| [v[0] * factor, v[1] * factor, v[2] * factor])
                .collect(),
            triangles: self.triangles.clone(),
        }
    }
}

/// Six times the signed volume of the tetrahedron (origin, a, b, c).
#[inline]
pub(crate) fn tet6(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> f64 {
    a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
        + a[2] * (b[0] * c[1] - b[1] * c[0])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_tetra() -> TriMesh {
        TriMesh::new(
            vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
            ],
            vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        )
    }

    #[test]
    fn tetra_topology_closed() {
        let m = unit_tetra();
        let t = m.topology();
        assert_eq!(
            (t.n_vertices, t.n_edges, t.n_triangles, t.euler),
            (4, 6, 4, 2)
        );
        assert!(m.check_closed().is_ok());
    }

    #[test]
    fn open_and_flipped_detected_and_repaired() {
        let mut m = unit_tetra();
        m.triangles.pop();
        assert!(matches!(
            m.check_closed(),
            Err(MeshError::Open { boundary_edges: 3 })
        ));
        assert!(matches!(m.repaired(), Err(MeshError::Open { .. })));
        let mut f = unit_tetra();
        f.triangles[1].swap(1, 2);
        assert!(matches!(
            f.check_closed(),
            Err(MeshError::Inconsistent { .. })
        ));
        let r = f.repaired().unwrap();
        assert!((r.signed_volume() - 1.0 / 6.0).abs() < 1e-15);
        let mut all = unit_tetra();
        all.flip();
        assert!(all.check_closed().is_err());
        assert!((all.repaired().unwrap().signed_volume() - 1.0 / 6.0).abs() < 1e-15);
    }

    #[test]
    fn weld_soup() {
        let m = unit_tetra();
        let mut v = Vec::new();
        let mut t = Vec::new();
        for tri in &m.triangles {
            let b = v.len() as u32;
            for &i in tri {
                v.push(m.vertices[i as usize]);
            }
            t.push([b, b + 1, b + 2]);
        }
        let soup = TriMesh::new(v, t);
        assert!(soup.check_closed().is_err());
        let w = soup.weld_exact();
        assert_eq!(w.vertices.len(), 4);
        assert!(w.check_closed().is_ok());
    }

    #[test]
    fn tetra_volume_and_area() {
        let m = unit_tetra();
        assert!((m.signed_volume() - 1.0 / 6.0).abs() < 1e-15);
        let exact = 1.5 + 3f64.sqrt() / 2.0;
        assert!((m.area() - exact).abs() < 1e-12);
    }
}
