//! Four bodies at a time: [`step4`] advances four bodies exactly as four calls of
//! [`Body::step`] do, with 256-bit AVX instructions when the CPU has AVX2.
//!
//! Why: the integrator is a chain of dependent operations per body (two rotation matrices, two
//! quaternion exponentials and products, two normalisations), and one body at a time left the
//! out-of-order core waiting on that chain (its share of a crush: docs/decisions.md, "Measurements behind code choices"). Each lane performs the
//! same IEEE operations in the same order as
//! [`Body::step`] and glam (no fused multiply-add, the same association of every sum), so the
//! result is bit for bit the scalar one (`tests::lanes_match_scalar_bit_for_bit`); the
//! quaternion exponential of a large rotation (beyond the series) runs per lane through the
//! scalar [`rot_exp`].

use crate::cpu::Avx2;
use crate::motion::integrate::{rot_exp, Body};
use glam::DVec3;

/// Advance the bodies of `bodies` (at most four) whose `mask` entry is set by one step under
/// `forces` and `torques` (same length as `bodies`). With an [`Avx2`] token the vector build
/// runs (bit for bit the scalar one).
pub fn step4(
    bodies: &mut [Body],
    forces: &[DVec3],
    torques: &[DVec3],
    mask: [bool; 4],
    dt: f64,
    alpha: f64,
    avx2: Option<Avx2>,
) {
    assert!(bodies.len() <= 4 && forces.len() == bodies.len() && torques.len() == bodies.len());
    #[cfg(target_arch = "x86_64")]
    if avx2.is_some() && bodies.len() == 4 {
        // SAFETY: an Avx2 token exists only where the CPU has AVX2 (crate::cpu).
        unsafe { avx::step4(bodies, forces, torques, mask, dt, alpha) };
        return;
    }
    let _ = avx2;
    for (j, b) in bodies.iter_mut().enumerate() {
        if mask[j] {
            b.step(forces[j], torques[j], dt, alpha);
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx {
    use super::*;
    use crate::simd::*;
    use core::arch::x86_64::*;
    use glam::DQuat;

    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn lanes(f: impl Fn(usize) -> f64) -> F {
        let a = [f(0), f(1), f(2), f(3)];
        _mm256_loadu_pd(a.as_ptr())
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn vlanes(f: impl Fn(usize) -> DVec3) -> V {
        V {
            x: lanes(|j| f(j).x),
            y: lanes(|j| f(j).y),
            z: lanes(|j| f(j).z),
        }
    }

    /// `local_damping`: `f - (alpha |f|) sign(v)` per component (sign 0 for 0 and NaN).
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn damp(f: F, v: F, alpha: F) -> F {
        let zero = splat(0.0);
        let s = sel(
            _mm256_cmp_pd::<_CMP_GT_OQ>(v, zero),
            splat(1.0),
            sel(_mm256_cmp_pd::<_CMP_LT_OQ>(v, zero), splat(-1.0), zero),
        );
        let abs = _mm256_andnot_pd(splat(-0.0), f);
        sub(f, mul(mul(alpha, abs), s))
    }

    /// `Body::omega`: `r (inv_inertia * (r^T l))` with glam's matrix products.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn omega(q: [F; 4], l: V, inv_i: V) -> V {
        let r = from_quat(q);
        let u = V {
            x: r[0].dot(l),
            y: r[1].dot(l),
            z: r[2].dot(l),
        };
        let u = inv_i.mul(u);
        r[0].scale_r(u.x)
            .add(r[1].scale_r(u.y))
            .add(r[2].scale_r(u.z))
    }

    /// glam's `DQuat::normalize`: times `1 / sqrt(((x x + y y) + z z) + w w)`.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn normalize(q: [F; 4]) -> [F; 4] {
        let d = add(
            add(add(mul(q[0], q[0]), mul(q[1], q[1])), mul(q[2], q[2])),
            mul(q[3], q[3]),
        );
        let r = div(splat(1.0), _mm256_sqrt_pd(d));
        [mul(q[0], r), mul(q[1], r), mul(q[2], r), mul(q[3], r)]
    }

    /// `rot_exp`: the series in lanes, a large rotation per lane by the scalar function.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn exp(r: V) -> [F; 4] {
        let a2 = r.dot(r);
        let w = add(
            sub(splat(1.0), div(a2, splat(8.0))),
            div(mul(a2, a2), splat(384.0)),
        );
        let s = add(
            sub(splat(0.5), div(a2, splat(48.0))),
            div(mul(a2, a2), splat(3840.0)),
        );
        let mut q = [mul(r.x, s), mul(r.y, s), mul(r.z, s), w];
        let big = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_NLT_UQ>(a2, splat(1e-6)));
        if big != 0 {
            let (x, y, z) = (arr(r.x), arr(r.y), arr(r.z));
            let mut o = [arr(q[0]), arr(q[1]), arr(q[2]), arr(q[3])];
            for j in 0..4 {
                if big & (1 << j) != 0 {
                    let e = rot_exp(DVec3::new(x[j], y[j], z[j]));
                    (o[0][j], o[1][j], o[2][j], o[3][j]) = (e.x, e.y, e.z, e.w);
                }
            }
            q = o.map(|c| _mm256_loadu_pd(c.as_ptr()));
        }
        q
    }

    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn step4(
        b: &mut [Body],
        f: &[DVec3],
        t: &[DVec3],
        mask: [bool; 4],
        dt: f64,
        alpha: f64,
    ) {
        let alpha = splat(alpha);
        let dtv = splat(dt);
        let v = vlanes(|j| b[j].v);
        let fv = vlanes(|j| f[j]);
        let fd = V {
            x: damp(fv.x, v.x, alpha),
            y: damp(fv.y, v.y, alpha),
            z: damp(fv.z, v.z, alpha),
        };
        let m = lanes(|j| b[j].mass_kg);
        let v = v.add(fd.scale_r(div(dtv, m)));
        let x = vlanes(|j| b[j].x).add(v.scale_r(dtv));
        let w = vlanes(|j| b[j].w);
        let tv = vlanes(|j| t[j]);
        let td = V {
            x: damp(tv.x, w.x, alpha),
            y: damp(tv.y, w.y, alpha),
            z: damp(tv.z, w.z, alpha),
        };
        let l = vlanes(|j| b[j].l).add(td.scale_r(dtv));
        let inv_i = vlanes(|j| b[j].inv_inertia);
        let q = [
            lanes(|j| b[j].q.x),
            lanes(|j| b[j].q.y),
            lanes(|j| b[j].q.z),
            lanes(|j| b[j].q.w),
        ];
        let w0 = omega(q, l, inv_i);
        let q_mid = normalize(qmul(exp(w0.scale_r(splat(0.5 * dt))), q));
        let w_mid = omega(q_mid, l, inv_i);
        let q = normalize(qmul(exp(w_mid.scale_r(dtv)), q));
        let out = |a: V| {
            let (x, y, z) = (arr(a.x), arr(a.y), arr(a.z));
            [0, 1, 2, 3].map(|j| DVec3::new(x[j], y[j], z[j]))
        };
        let (v, x, l, w) = (out(v), out(x), out(l), out(w_mid));
        let q = q.map(|c| arr(c));
        for j in 0..4 {
            if mask[j] {
                let bj = &mut b[j];
                bj.v = v[j];
                bj.x = x[j];
                bj.l = l[j];
                bj.q = DQuat::from_xyzw(q[0][j], q[1][j], q[2][j], q[3][j]);
                bj.w = w[j];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Random bodies, forces and torques, with rotations per step from tiny (series) to large
    /// (scalar exponential), zero and signed velocity components for the damping: the lanes
    /// equal `Body::step` bit for bit.
    #[test]
    fn lanes_match_scalar_bit_for_bit() {
        let Some(avx2) = Avx2::detect() else {
            return;
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut r = move |s: f64| rng.random_range(-1.0..1.0) * s;
        let mut large = 0;
        for trial in 0..400 {
            let spin = [1e-3, 1e2, 1e5][trial % 3];
            let mut bodies: Vec<Body> = (0..4)
                .map(|_| {
                    let q = DQuat::from_scaled_axis(DVec3::new(r(3.0), r(3.0), r(3.0)));
                    let i = DVec3::new(1.0 + r(0.5), 2.0 + r(0.5), 3.0 + r(0.5)) * 1e-15;
                    let mut b = Body::new(DVec3::new(r(1e-3), r(1e-3), r(1e-3)), q, 1e-8, i);
                    b.v = DVec3::new(r(1.0), 0.0, r(1.0));
                    b.l = DVec3::new(r(spin), r(spin), r(spin)) * 1e-15;
                    b.w = b.omega(b.q, b.l);
                    b
                })
                .collect();
            let f: Vec<DVec3> = (0..4).map(|_| DVec3::new(r(1.0), r(1.0), 0.0)).collect();
            let t: Vec<DVec3> = (0..4).map(|_| DVec3::new(r(1e-4), 0.0, r(1e-4))).collect();
            let mask = [true, trial % 5 != 0, true, trial % 7 != 0];
            let mut want = bodies.clone();
            for j in 0..4 {
                if mask[j] {
                    want[j].step(f[j], t[j], 4e-8, 0.5);
                }
            }
            large += (want[0].w.length() * 4e-8 > 1e-3) as usize;
            step4(&mut bodies, &f, &t, mask, 4e-8, 0.5, Some(avx2));
            for (a, b) in bodies.iter().zip(&want) {
                let bits = |v: [f64; 4]| v.map(f64::to_bits);
                assert_eq!(bits(a.q.to_array()), bits(b.q.to_array()), "trial {trial}");
                for (x, y) in [(a.x, b.x), (a.v, b.v), (a.l, b.l), (a.w, b.w)] {
                    assert_eq!(
                        bits(x.extend(0.0).to_array()),
                        bits(y.extend(0.0).to_array())
                    );
                }
            }
        }
        assert!(large > 10, "{large}");
    }
}
