//! Fixtures shared by the CLI tests.

#![allow(dead_code)]

/// A box of half-extents `h` (mm) centred at `c` as an outward-oriented ASCII STL.
pub fn box_stl(path: &std::path::Path, c: [f64; 3], h: [f64; 3], drop_last_face: bool) {
    let v = |sx: f64, sy: f64, sz: f64| [c[0] + sx * h[0], c[1] + sy * h[1], c[2] + sz * h[2]];
    // Each face as two triangles, counter-clockwise seen from outside.
    let quads = [
        [
            v(-1., -1., -1.),
            v(-1., 1., -1.),
            v(1., 1., -1.),
            v(1., -1., -1.),
        ], // z-
        [
            v(-1., -1., 1.),
            v(1., -1., 1.),
            v(1., 1., 1.),
            v(-1., 1., 1.),
        ], // z+
        [
            v(-1., -1., -1.),
            v(1., -1., -1.),
            v(1., -1., 1.),
            v(-1., -1., 1.),
        ], // y-
        [
            v(-1., 1., -1.),
            v(-1., 1., 1.),
            v(1., 1., 1.),
            v(1., 1., -1.),
        ], // y+
        [
            v(-1., -1., -1.),
            v(-1., -1., 1.),
            v(-1., 1., 1.),
            v(-1., 1., -1.),
        ], // x-
        [
            v(1., -1., -1.),
            v(1., 1., -1.),
            v(1., 1., 1.),
            v(1., -1., 1.),
        ], // x+
    ];
    let mut s = String::from("solid box\n");
    let n = if drop_last_face { 5 } else { 6 };
    for q in &quads[..n] {
        for t in [[q[0], q[1], q[2]], [q[0], q[2], q[3]]] {
            s.push_str("facet normal 0 0 0\nouter loop\n");
            for p in t {
                s.push_str(&format!("vertex {} {} {}\n", p[0], p[1], p[2]));
            }
            s.push_str("endloop\nendfacet\n");
        }
    }
    s.push_str("endsolid box\n");
    std::fs::write(path, s).unwrap();
}

/// An octahedron with semi-axes `r` (mm) centred at the origin as an outward-oriented ASCII
/// STL: a grain that the platens load at two opposite vertices (point loads, so it splits
/// by bond failure, unlike a box pressed on a whole face).
pub fn octahedron_stl(path: &std::path::Path, r: [f64; 3]) {
    let mut s = String::from("solid octahedron\n");
    for sx in [1.0, -1.0] {
        for sy in [1.0, -1.0] {
            for sz in [1.0f64, -1.0] {
                let mut t = [
                    [sx * r[0], 0.0, 0.0],
                    [0.0, sy * r[1], 0.0],
                    [0.0, 0.0, sz * r[2]],
                ];
                if sx * sy * sz < 0.0 {
                    t.swap(1, 2);
                }
                s.push_str("facet normal 0 0 0\nouter loop\n");
                for p in t {
                    s.push_str(&format!("vertex {} {} {}\n", p[0], p[1], p[2]));
                }
                s.push_str("endloop\nendfacet\n");
            }
        }
    }
    s.push_str("endsolid octahedron\n");
    std::fs::write(path, s).unwrap();
}
