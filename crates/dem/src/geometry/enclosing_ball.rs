//! Minimum enclosing ball of a point set (Welzl's algorithm), the radius PFC 7 hands to the
//! contact models of an rblock.
//!
//! Reference: E. Welzl, "Smallest enclosing disks (balls and ellipsoids)", LNCS 555 (1991);
//! the move-to-front form of B. Gärtner, "Fast and robust smallest enclosing balls", ESA 1999.
//! Invariant: every input point lies in the returned ball (within 1e-12 of its radius), and
//! the ball is spanned by at most four of the points, so it is the smallest one. The
//! move-to-front order makes the result deterministic for a given input order.

use glam::{DMat3, DVec3};

/// Centre and radius of the smallest ball containing `points` (radius 0 for one point; a
/// zero ball at the origin for none).
///
/// # Examples
///
/// ```
/// use glam::DVec3;
/// use grainbreak_dem::geometry::enclosing_ball::min_enclosing_ball;
/// // A unit cube: the ball through its corners, radius sqrt(3)/2 about its centre.
/// let pts: Vec<DVec3> = (0..8)
///     .map(|i| DVec3::new((i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64))
///     .collect();
/// let (c, r) = min_enclosing_ball(&pts);
/// assert!((r - 3f64.sqrt() / 2.0).abs() < 1e-12);
/// assert!((c - DVec3::splat(0.5)).length() < 1e-12);
/// ```
pub fn min_enclosing_ball(points: &[DVec3]) -> (DVec3, f64) {
    if points.is_empty() {
        return (DVec3::ZERO, 0.0);
    }
    let scale = points
        .iter()
        .map(|p| (*p - points[0]).length())
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let mut pts = points.to_vec();
    let mut support = Vec::with_capacity(4);
    let b = mtf(&mut pts, points.len(), &mut support, 1e-12 * scale);
    (b.0, b.1.sqrt())
}

/// Ball (centre, squared radius) of the first `n` points of `pts` with `support` on its
/// boundary; points found outside are moved to the front (Gärtner's move-to-front Welzl).
fn mtf(pts: &mut Vec<DVec3>, n: usize, support: &mut Vec<DVec3>, tol: f64) -> (DVec3, f64) {
    let mut ball = ball_through(support);
    if support.len() == 4 {
        return ball;
    }
    let mut i = 0;
    while i < n {
        let p = pts[i];
        if !inside(ball, p, tol) {
            support.push(p);
            ball = mtf(pts, i, support, tol);
            support.pop();
            // Move p to the front: later calls test it first.
            let q = pts.remove(i);
            pts.insert(0, q);
        }
        i += 1;
    }
    ball
}

/// Whether `p` lies in `ball` (the empty ball, squared radius < 0, contains nothing).
fn inside(ball: (DVec3, f64), p: DVec3, tol: f64) -> bool {
    ball.1 >= 0.0 && (p - ball.0).length() <= ball.1.sqrt() + tol
}

/// Smallest ball with all of `s` (0 to 4 points) on its boundary. Degenerate supports
/// (coincident, collinear or coplanar points where a unique sphere does not exist) fall back
/// to the smallest ball over the pairs, which then contains them.
fn ball_through(s: &[DVec3]) -> (DVec3, f64) {
    match s.len() {
        0 => (DVec3::ZERO, -1.0),
        1 => (s[0], 0.0),
        2 => {
            let c = 0.5 * (s[0] + s[1]);
            (c, (s[0] - c).length_squared())
        }
        3 => {
            let (a, b) = (s[1] - s[0], s[2] - s[0]);
            let axb = a.cross(b);
            let d = 2.0 * axb.length_squared();
            if d <= 1e-24 * a.length_squared() * b.length_squared() {
                return widest_pair(s);
            }
            let o = (a.length_squared() * b.cross(axb) + b.length_squared() * axb.cross(a)) / d;
            (s[0] + o, o.length_squared())
        }
        _ => {
            let (a, b, c) = (s[1] - s[0], s[2] - s[0], s[3] - s[0]);
            let m = DMat3::from_cols(a, b, c).transpose();
            let det = m.determinant();
            if det.abs() <= 1e-12 * a.length() * b.length() * c.length() {
                return widest_pair(s);
            }
            let rhs = 0.5 * DVec3::new(a.length_squared(), b.length_squared(), c.length_squared());
            let o = m.inverse() * rhs;
            (s[0] + o, o.length_squared())
        }
    }
}

fn widest_pair(s: &[DVec3]) -> (DVec3, f64) {
    let mut best = (s[0], 0.0);
    for i in 0..s.len() {
        for j in i + 1..s.len() {
            let c = 0.5 * (s[i] + s[j]);
            let r2 = (s[i] - c).length_squared();
            if r2 > best.1 {
                best = (c, r2);
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn analytic_balls() {
        // Regular tetrahedron of edge a: circumradius a sqrt(6) / 4.
        let a = 2.0;
        let t = [
            DVec3::new(1.0, 1.0, 1.0),
            DVec3::new(1.0, -1.0, -1.0),
            DVec3::new(-1.0, 1.0, -1.0),
            DVec3::new(-1.0, -1.0, 1.0),
        ]
        .map(|p| p * (a / 8f64.sqrt()));
        let (c, r) = min_enclosing_ball(&t);
        assert!((r - a * 6f64.sqrt() / 4.0).abs() < 1e-12, "{r}");
        assert!(c.length() < 1e-12);
        // An obtuse triangle: the ball on its longest side, not its circumcircle.
        let tri = [
            DVec3::ZERO,
            DVec3::new(4.0, 0.0, 0.0),
            DVec3::new(2.0, 0.5, 0.0),
        ];
        let (c, r) = min_enclosing_ball(&tri);
        assert!((r - 2.0).abs() < 1e-12 && (c - DVec3::new(2.0, 0.0, 0.0)).length() < 1e-12);
        // A 2 x 1 x 0.5 box: half its diagonal. The centroid-to-farthest-vertex radius of a
        // box with an extra vertex off-centre is larger; the minimum ball is not fooled.
        let mut b: Vec<DVec3> = (0..8)
            .map(|i| {
                DVec3::new(
                    (i & 1) as f64 * 2.0,
                    ((i >> 1) & 1) as f64,
                    ((i >> 2) & 1) as f64 * 0.5,
                )
            })
            .collect();
        let (_, r) = min_enclosing_ball(&b);
        assert!((r - 0.5 * (4.0f64 + 1.0 + 0.25).sqrt()).abs() < 1e-12);
        b.push(DVec3::new(1.0, 0.5, 0.25));
        assert!((min_enclosing_ball(&b).1 - r).abs() < 1e-12);
        // Degenerate inputs.
        assert_eq!(min_enclosing_ball(&[DVec3::ONE]).1, 0.0);
        let line = [DVec3::ZERO, DVec3::X, DVec3::X * 3.0, DVec3::X * 2.0];
        assert!((min_enclosing_ball(&line).1 - 1.5).abs() < 1e-12);
    }

    /// Against brute force over every ball spanned by 2, 3 or 4 of the points: the smallest
    /// of those that contains all points.
    #[test]
    fn matches_brute_force_on_random_sets() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        for case in 0..200 {
            let n = 4 + case % 9;
            let pts: Vec<DVec3> = (0..n)
                .map(|_| {
                    DVec3::new(
                        rng.random(),
                        rng.random::<f64>() * 0.6,
                        rng.random::<f64>() * 0.3,
                    )
                })
                .collect();
            let (c, r) = min_enclosing_ball(&pts);
            for p in &pts {
                assert!((*p - c).length() <= r * (1.0 + 1e-9), "case {case}");
            }
            let mut best = f64::INFINITY;
            let contains = |b: (DVec3, f64)| {
                b.1 >= 0.0
                    && pts
                        .iter()
                        .all(|p| (*p - b.0).length() <= b.1.sqrt() * (1.0 + 1e-9))
            };
            for i in 0..n {
                for j in i + 1..n {
                    let b = ball_through(&[pts[i], pts[j]]);
                    if contains(b) {
                        best = best.min(b.1.sqrt());
                    }
                    for k in j + 1..n {
                        let b = ball_through(&[pts[i], pts[j], pts[k]]);
                        if contains(b) {
                            best = best.min(b.1.sqrt());
                        }
                        for l in k + 1..n {
                            let b = ball_through(&[pts[i], pts[j], pts[k], pts[l]]);
                            if contains(b) {
                                best = best.min(b.1.sqrt());
                            }
                        }
                    }
                }
            }
            assert!(
                (r - best).abs() <= 1e-9 * best,
                "case {case}: {r} vs {best}"
            );
        }
    }
}
