//! Exact convex polytopes from half-spaces, and unions of a few of them: the analytic geometry
//! behind the phantom's ground truth (volume, surface area, second moments, extents).
//!
//! A polytope is kept in both representations: its planes (n . x <= d, n unit) and its faces as
//! convex polygons ordered counter-clockwise seen from outside.

/// A point or vector (x, y, z).
pub type V3 = [f64; 3];

/// `a - b`.
#[inline]
pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
/// `a + b`.
#[inline]
pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
/// `s a`.
#[inline]
pub fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
/// `a . b`.
#[inline]
pub fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
/// `a x b`.
#[inline]
pub fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
/// Euclidean length.
#[inline]
pub fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}

/// Half-space n . x <= d with |n| = 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plane {
    /// Unit outward normal.
    pub n: V3,
    /// Offset: the plane is n . x = d.
    pub d: f64,
}

impl Plane {
    /// Normalises `n`; `None` for a zero normal.
    pub fn new(n: V3, d: f64) -> Option<Plane> {
        let l = norm(n);
        (l > 0.0 && l.is_finite()).then(|| Plane {
            n: scale(n, 1.0 / l),
            d: d / l,
        })
    }
    /// Signed distance `n . p - d` (< 0 inside).
    #[inline]
    pub fn dist(&self, p: V3) -> f64 {
        dot(self.n, p) - self.d
    }
}

/// Relative tolerance of clipping, in units of the polytope's size.
const EPS: f64 = 1e-12;

/// Clip a convex polygon (ordered) to the half-space `pl` (Sutherland–Hodgman).
pub fn clip_polygon(poly: &[V3], pl: &Plane, eps: f64) -> Vec<V3> {
    let mut out = Vec::with_capacity(poly.len() + 1);
    if poly.is_empty() {
        return out;
    }
    for i in 0..poly.len() {
        let a = poly[i];
        let b = poly[(i + 1) % poly.len()];
        let (da, db) = (pl.dist(a), pl.dist(b));
        let (ina, inb) = (da <= eps, db <= eps);
        if ina {
            out.push(a);
        }
        if ina != inb {
            let t = da / (da - db);
            out.push(add(a, scale(sub(b, a), t)));
        }
    }
    out
}

/// Area of a planar polygon.
pub fn polygon_area(poly: &[V3]) -> f64 {
    if poly.len() < 3 {
        return 0.0;
    }
    let mut s = [0.0; 3];
    for i in 1..poly.len() - 1 {
        s = add(s, cross(sub(poly[i], poly[0]), sub(poly[i + 1], poly[0])));
    }
    0.5 * norm(s)
}

/// A bounded convex polytope.
#[derive(Clone, Debug)]
pub struct Polytope {
    /// Bounding half-spaces.
    pub planes: Vec<Plane>,
    /// One polygon per plane that bounds the polytope (same order as `face_plane`).
    pub faces: Vec<Vec<V3>>,
    /// Index into `planes` of each face.
    pub face_plane: Vec<usize>,
}

/// Second-order mass properties of a solid: volume, first and second moments about the origin.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Moments {
    /// Volume.
    pub volume: f64,
    /// Integral of x over the solid.
    pub first: V3,
    /// Integral of x x^T over the solid (row-major 3x3).
    pub second: [[f64; 3]; 3],
}

impl Moments {
    /// First moment over volume.
    pub fn centroid(&self) -> V3 {
        scale(self.first, 1.0 / self.volume)
    }
    /// Covariance integral about the centroid: integral of (x-c)(x-c)^T.
    pub fn central_second(&self) -> [[f64; 3]; 3] {
        let c = self.centroid();
        let mut m = self.second;
        for (i, row) in m.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v -= self.volume * c[i] * c[j];
            }
        }
        m
    }
    /// Moments of the union (`sign` 1) or difference (`sign` -1) of disjoint solids.
    pub fn add(&self, o: &Moments, sign: f64) -> Moments {
        let mut s = self.second;
        for (i, row) in s.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v += sign * o.second[i][j];
            }
        }
        Moments {
            volume: self.volume + sign * o.volume,
            first: add(self.first, scale(o.first, sign)),
            second: s,
        }
    }
}

impl Polytope {
    /// Axis-aligned box [lo, hi].
    pub fn cuboid(lo: V3, hi: V3) -> Polytope {
        let mut planes = Vec::new();
        for k in 0..3 {
            let mut n = [0.0; 3];
            n[k] = 1.0;
            planes.push(Plane { n, d: hi[k] });
            n[k] = -1.0;
            planes.push(Plane { n, d: -lo[k] });
        }
        let c = |x: usize, y: usize, z: usize| {
            [[lo[0], hi[0]][x], [lo[1], hi[1]][y], [lo[2], hi[2]][z]]
        };
        // CCW seen from outside, order matching `planes`: +x, -x, +y, -y, +z, -z.
        let faces = vec![
            vec![c(1, 0, 0), c(1, 1, 0), c(1, 1, 1), c(1, 0, 1)],
            vec![c(0, 0, 0), c(0, 0, 1), c(0, 1, 1), c(0, 1, 0)],
            vec![c(0, 1, 0), c(0, 1, 1), c(1, 1, 1), c(1, 1, 0)],
            vec![c(0, 0, 0), c(1, 0, 0), c(1, 0, 1), c(0, 0, 1)],
            vec![c(0, 0, 1), c(1, 0, 1), c(1, 1, 1), c(0, 1, 1)],
            vec![c(0, 0, 0), c(0, 1, 0), c(1, 1, 0), c(1, 0, 0)],
        ];
        Polytope {
            planes,
            faces,
            face_plane: (0..6).collect(),
        }
    }

    /// Intersection of half-spaces, bounded by `bound` (a box known to contain the result).
    pub fn from_planes(planes: &[Plane], bound_lo: V3, bound_hi: V3) -> Polytope {
        let mut p = Polytope::cuboid(bound_lo, bound_hi);
        for pl in planes {
            p = p.clip(pl);
        }
        p
    }

    /// Fewer than four faces: no volume.
    pub fn is_empty(&self) -> bool {
        self.faces.len() < 4
    }

    fn size(&self) -> f64 {
        let v = self.vertices();
        if v.is_empty() {
            return 1.0;
        }
        let mut lo = v[0];
        let mut hi = v[0];
        for p in &v {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        norm(sub(hi, lo)).max(f64::MIN_POSITIVE)
    }

    /// Cut by a half-space, keeping n . x <= d. The cap face is built from the clipped edges.
    pub fn clip(&self, pl: &Plane) -> Polytope {
        if self.is_empty() {
            return self.clone();
        }
        let eps = EPS * self.size();
        let dists: Vec<f64> = self
            .faces
            .iter()
            .flat_map(|f| f.iter().map(|&p| pl.dist(p)))
            .collect();
        if dists.iter().all(|&d| d <= eps) {
            return self.clone(); // plane does not cut
        }
        if dists.iter().all(|&d| d >= -eps) {
            return Polytope {
                planes: vec![],
                faces: vec![],
                face_plane: vec![],
            };
        }
        let mut planes = self.planes.clone();
        planes.push(*pl);
        let new_idx = planes.len() - 1;
        let mut faces = Vec::new();
        let mut face_plane = Vec::new();
        let mut cap: Vec<V3> = Vec::new();
        for (f, &pi) in self.faces.iter().zip(&self.face_plane) {
            let c = clip_polygon(f, pl, eps);
            for &p in &c {
                if pl.dist(p).abs() <= eps {
                    cap.push(p);
                }
            }
            if c.len() >= 3 && polygon_area(&c) > eps * eps {
                faces.push(c);
                face_plane.push(pi);
            }
        }
        // Order the cap's points around their mean, counter-clockwise about the outward normal.
        if cap.len() >= 3 {
            let m = scale(
                cap.iter().fold([0.0; 3], |a, &b| add(a, b)),
                1.0 / cap.len() as f64,
            );
            let n = pl.n;
            let u = {
                let t = if n[0].abs() < 0.9 {
                    [1.0, 0.0, 0.0]
                } else {
                    [0.0, 1.0, 0.0]
                };
                let u = cross(n, t);
                scale(u, 1.0 / norm(u))
            };
            let v = cross(n, u);
            let mut pts: Vec<(f64, V3)> = cap
                .iter()
                .map(|&p| (dot(sub(p, m), v).atan2(dot(sub(p, m), u)), p))
                .collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut ring: Vec<V3> = Vec::new();
            for (_, p) in pts {
                if ring.last().is_none_or(|q| norm(sub(*q, p)) > eps) {
                    ring.push(p);
                }
            }
            if ring.len() > 1 && norm(sub(ring[0], *ring.last().unwrap())) <= eps {
                ring.pop();
            }
            if ring.len() >= 3 {
                faces.push(ring);
                face_plane.push(new_idx);
            }
        }
        Polytope {
            planes,
            faces,
            face_plane,
        }
    }

    /// Intersection with another polytope.
    pub fn intersect(&self, other: &Polytope) -> Polytope {
        let mut p = self.clone();
        for pl in &other.planes {
            p = p.clip(pl);
            if p.is_empty() {
                break;
            }
        }
        p
    }

    /// Distinct vertices.
    pub fn vertices(&self) -> Vec<V3> {
        let mut v: Vec<V3> = Vec::new();
        for f in &self.faces {
            for &p in f {
                if !v.iter().any(|q| norm(sub(*q, p)) < 1e-12 * (1.0 + norm(p))) {
                    v.push(p);
                }
            }
        }
        v
    }

    /// Surface area.
    pub fn area(&self) -> f64 {
        self.faces.iter().map(|f| polygon_area(f)).sum()
    }

    /// Exact volume and moments by fan tetrahedra from a vertex-mean apex.
    /// Uses the canonical-tetrahedron covariance: integral of x x^T over a tetrahedron with
    /// vertices v0..v3 = |det| / 120 * (sum v_i v_i^T + s s^T), s = sum v_i.
    pub fn moments(&self) -> Moments {
        let mut m = Moments::default();
        if self.is_empty() {
            return m;
        }
        let verts = self.vertices();
        let o = scale(
            verts.iter().fold([0.0; 3], |a, &b| add(a, b)),
            1.0 / verts.len() as f64,
        );
        for f in &self.faces {
            for i in 1..f.len() - 1 {
                let t = [o, f[0], f[i], f[i + 1]];
                let det = dot(sub(t[1], o), cross(sub(t[2], o), sub(t[3], o)));
                let vol = det / 6.0;
                m.volume += vol;
                let s = t.iter().fold([0.0; 3], |a, &b| add(a, b));
                m.first = add(m.first, scale(s, vol / 4.0));
                for (r, row) in m.second.iter_mut().enumerate() {
                    for (c, x) in row.iter_mut().enumerate() {
                        let mut acc = s[r] * s[c];
                        for p in &t {
                            acc += p[r] * p[c];
                        }
                        *x += det / 120.0 * acc;
                    }
                }
            }
        }
        m
    }

    /// max over planes of the signed distance: < 0 inside, > 0 outside, a lower bound of the
    /// Euclidean distance outside and exact inside near a single face.
    #[inline]
    pub fn sdf_bound(&self, p: V3) -> f64 {
        self.planes
            .iter()
            .fold(f64::NEG_INFINITY, |a, pl| a.max(pl.dist(p)))
    }

    /// Whether `p` is inside or on the boundary.
    pub fn contains(&self, p: V3) -> bool {
        self.sdf_bound(p) <= 0.0
    }

    /// The polytope moved by `t`.
    pub fn translate(&self, t: V3) -> Polytope {
        Polytope {
            planes: self
                .planes
                .iter()
                .map(|pl| Plane {
                    n: pl.n,
                    d: pl.d + dot(pl.n, t),
                })
                .collect(),
            faces: self
                .faces
                .iter()
                .map(|f| f.iter().map(|&p| add(p, t)).collect())
                .collect(),
            face_plane: self.face_plane.clone(),
        }
    }

    /// The polytope scaled by `s` about the origin.
    pub fn scaled(&self, s: f64) -> Polytope {
        Polytope {
            planes: self
                .planes
                .iter()
                .map(|pl| Plane {
                    n: pl.n,
                    d: pl.d * s,
                })
                .collect(),
            faces: self
                .faces
                .iter()
                .map(|f| f.iter().map(|&p| scale(p, s)).collect())
                .collect(),
            face_plane: self.face_plane.clone(),
        }
    }
}

/// A solid made of overlapping convex parts (at most a few): grains that are mildly
/// non-convex. Parts must overlap pairwise in at most two-part unions; exact formulas below are
/// for one or two parts.
#[derive(Clone, Debug)]
pub struct Solid {
    /// The convex parts.
    pub parts: Vec<Polytope>,
}

impl Solid {
    /// Whether `p` is inside any part.
    pub fn contains(&self, p: V3) -> bool {
        self.parts.iter().any(|q| q.contains(p))
    }
    /// Lower bound of the signed distance (min over the parts').
    #[inline]
    pub fn sdf_bound(&self, p: V3) -> f64 {
        self.parts
            .iter()
            .fold(f64::INFINITY, |a, q| a.min(q.sdf_bound(p)))
    }

    /// Exact moments by inclusion–exclusion (two parts at most).
    pub fn moments(&self) -> Moments {
        match self.parts.as_slice() {
            [] => Moments::default(),
            [a] => a.moments(),
            [a, b] => a
                .moments()
                .add(&b.moments(), 1.0)
                .add(&a.intersect(b).moments(), -1.0),
            _ => panic!("Solid::moments supports at most two parts"),
        }
    }

    /// Exact surface area of the union (two parts at most). Faces of one part inside the other
    /// are removed; coplanar faces (both parts cut by the same plane) are counted once.
    pub fn area(&self) -> f64 {
        match self.parts.as_slice() {
            [] => 0.0,
            [a] => a.area(),
            [a, b] => {
                let (inside_ab, coplanar) = inside_area(a, b);
                let (inside_ba, _) = inside_area(b, a);
                a.area() + b.area() - inside_ab - inside_ba - coplanar
            }
            _ => panic!("Solid::area supports at most two parts"),
        }
    }

    /// Vertices of every part.
    pub fn vertices(&self) -> Vec<V3> {
        self.parts.iter().flat_map(|p| p.vertices()).collect()
    }

    /// Whether no part has volume.
    pub fn is_empty(&self) -> bool {
        self.parts.iter().all(|p| p.is_empty())
    }
}

/// Area of `a`'s faces lying inside `b`, split into (faces not coplanar with a face of `b`,
/// coplanar overlap).
fn inside_area(a: &Polytope, b: &Polytope) -> (f64, f64) {
    let size = a.size();
    let mut inside = 0.0;
    let mut coplanar = 0.0;
    for (f, &pi) in a.faces.iter().zip(&a.face_plane) {
        let pa = a.planes[pi];
        let mut c = f.clone();
        for pl in &b.planes {
            c = clip_polygon(&c, pl, EPS * size);
            if c.len() < 3 {
                break;
            }
        }
        let ar = polygon_area(&c);
        if ar == 0.0 {
            continue;
        }
        let same = b
            .planes
            .iter()
            .any(|q| dot(q.n, pa.n) > 1.0 - 1e-9 && (q.d - pa.d).abs() <= 1e-9 * size);
        if same {
            coplanar += ar;
        } else {
            inside += ar;
        }
    }
    (inside, coplanar)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * (1.0 + b.abs())
    }

    #[test]
    fn cuboid_moments_are_exact() {
        let p = Polytope::cuboid([0.0, 0.0, 0.0], [2.0, 3.0, 4.0]);
        let m = p.moments();
        assert!(close(m.volume, 24.0, 1e-12));
        assert!(close(p.area(), 2.0 * (6.0 + 8.0 + 12.0), 1e-12));
        let c = m.centroid();
        assert!(close(c[0], 1.0, 1e-12) && close(c[1], 1.5, 1e-12) && close(c[2], 2.0, 1e-12));
        // integral (x-cx)^2 over a box = V * Lx^2 / 12
        let s = m.central_second();
        assert!(close(s[0][0], 24.0 * 4.0 / 12.0, 1e-12));
        assert!(close(s[2][2], 24.0 * 16.0 / 12.0, 1e-12));
        assert!(s[0][1].abs() < 1e-10);
    }

    #[test]
    fn diagonal_cut_halves_a_cube() {
        let p =
            Polytope::cuboid([0.0; 3], [1.0; 3]).clip(&Plane::new([1.0, 1.0, 1.0], 1.5).unwrap());
        assert!(close(p.moments().volume, 0.5, 1e-12));
        // 6 half squares (3 trapezoid pairs = 3) + hexagon of side sqrt(2)/2
        let hex = 3.0 * 3f64.sqrt() / 2.0 * 0.5;
        assert!(close(p.area(), 3.0 + hex, 1e-12), "{}", p.area());
        let t = Polytope::cuboid([0.0; 3], [1.0; 3])
            .clip(&Plane::new([-1.0, -1.0, -1.0], -1.0 + 1e-300).unwrap());
        // corner tetrahedron removed: volume 1 - 1/6
        assert!(close(t.moments().volume, 5.0 / 6.0, 1e-9));
    }

    #[test]
    fn union_of_offset_cubes_is_a_box() {
        let a = Polytope::cuboid([0.0; 3], [1.0; 3]);
        let b = Polytope::cuboid([0.5, 0.0, 0.0], [1.5, 1.0, 1.0]);
        let s = Solid { parts: vec![a, b] };
        let m = s.moments();
        assert!(close(m.volume, 1.5, 1e-12));
        assert!(close(s.area(), 8.0, 1e-12), "{}", s.area());
        assert!(close(m.centroid()[0], 0.75, 1e-12));
        assert!(close(
            m.central_second()[0][0],
            1.5 * 1.5 * 1.5 / 12.0,
            1e-12
        ));
    }

    #[test]
    fn union_of_crossing_cubes() {
        // A 3x1x1 bar along x and a 1x3x1 bar along y crossing at the centre: a plus sign.
        let a = Polytope::cuboid([-1.5, -0.5, -0.5], [1.5, 0.5, 0.5]);
        let b = Polytope::cuboid([-0.5, -1.5, -0.5], [0.5, 1.5, 0.5]);
        let s = Solid { parts: vec![a, b] };
        assert!(close(s.moments().volume, 5.0, 1e-12));
        // 5 unit cubes in a plus: top+bottom 5+5, sides: 4 arms * 3 faces = 12
        assert!(close(s.area(), 22.0, 1e-12), "{}", s.area());
    }

    #[test]
    fn moments_match_monte_carlo_for_random_polytope() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let planes: Vec<Plane> = (0..12)
            .map(|_| {
                let n = [
                    rng.random::<f64>() - 0.5,
                    rng.random::<f64>() - 0.5,
                    rng.random::<f64>() - 0.5,
                ];
                Plane::new(n, 0.3 + 0.2 * rng.random::<f64>()).unwrap()
            })
            .collect();
        let p = Polytope::from_planes(&planes, [-2.0; 3], [2.0; 3]);
        let m = p.moments();
        let (n, mut hit, mut sx) = (400_000, 0usize, 0.0);
        for _ in 0..n {
            let q = [
                rng.random::<f64>() * 4.0 - 2.0,
                rng.random::<f64>() * 4.0 - 2.0,
                rng.random::<f64>() * 4.0 - 2.0,
            ];
            if p.contains(q) {
                hit += 1;
                sx += q[0];
            }
        }
        let v_mc = 64.0 * hit as f64 / n as f64;
        assert!(
            (m.volume - v_mc).abs() < 0.02 * m.volume + 0.002,
            "{} vs {}",
            m.volume,
            v_mc
        );
        assert!((m.first[0] - 64.0 * sx / n as f64).abs() < 0.01);
    }
}
