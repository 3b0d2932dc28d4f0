//! Broad phase: sweep and prune on x of axis-aligned boxes inflated by a margin.
//!
//! Used to build a Verlet list: pairs whose boxes overlap are kept until some block has moved
//! more than half the margin, so the (rare) rebuild cost is amortised over many steps.

use glam::DVec3;

/// Pairs `(i, j)`, `i < j`, of boxes `[lo - margin/2, hi + margin/2]` that overlap, sorted.
pub fn sweep_and_prune(lo: &[DVec3], hi: &[DVec3], margin: f64) -> Vec<(u32, u32)> {
    let h = 0.5 * margin;
    let mut order: Vec<u32> = (0..lo.len() as u32).collect();
    order.sort_by(|&a, &b| {
        lo[a as usize]
            .x
            .total_cmp(&lo[b as usize].x)
            .then(a.cmp(&b))
    });
    let mut out = Vec::new();
    for (k, &i) in order.iter().enumerate() {
        let (li, hi_i) = (
            lo[i as usize] - DVec3::splat(h),
            hi[i as usize] + DVec3::splat(h),
        );
        for &j in &order[k + 1..] {
            let lj = lo[j as usize] - DVec3::splat(h);
            if lj.x > hi_i.x {
                break;
            }
            let hj = hi[j as usize] + DVec3::splat(h);
            if lj.y <= hi_i.y && hj.y >= li.y && lj.z <= hi_i.z && hj.z >= li.z {
                out.push((i.min(j), i.max(j)));
            }
        }
    }
    out.sort_unstable();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_brute_force() {
        let mut lo = Vec::new();
        let mut hi = Vec::new();
        let mut s = 12345u64;
        let mut r = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..200 {
            let c = DVec3::new(r(), r(), r()) * 10.0;
            let e = DVec3::new(r(), r(), r());
            lo.push(c - e);
            hi.push(c + e);
        }
        let got = sweep_and_prune(&lo, &hi, 0.2);
        let mut exp = Vec::new();
        for i in 0..200 {
            for j in i + 1..200 {
                let (a0, a1) = (lo[i] - DVec3::splat(0.1), hi[i] + DVec3::splat(0.1));
                let (b0, b1) = (lo[j] - DVec3::splat(0.1), hi[j] + DVec3::splat(0.1));
                if a0.cmple(b1).all() && b0.cmple(a1).all() {
                    exp.push((i as u32, j as u32));
                }
            }
        }
        assert_eq!(got, exp);
        assert!(!got.is_empty());
    }
}
