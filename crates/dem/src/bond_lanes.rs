//! Four bonds at a time: [`BondTable::eval4`] computes exactly what four calls of
//! [`BondTable::eval`] compute, with 256-bit AVX instructions when the CPU has AVX2.
//!
//! Why: the bond loop was 65 % of a crush and is straight-line arithmetic (~300 flops per
//! bond) that the scalar code issued one double at a time (~750 instructions per bond). Here
//! the bond constants sit in structure-of-arrays form ([`BondSoa`]), the poses of the blocks
//! are gathered per lane from [`BodySoa`] (refreshed once per step), and every lane performs
//! the same IEEE operations in the same order as the scalar path (no fused multiply-add, the
//! same association of every sum), so the results are bit for bit those of
//! [`BondTable::eval`]: `tests::lanes_match_scalar_bit_for_bit` checks this on random bonds,
//! and a whole crush writes byte-identical tables. The branches that do not vectorise (the
//! rotation logarithm of a large rotation, the extreme fibre of the section polygon, the
//! failure and release tests) run per lane on the lane values. Without AVX2 (or on other
//! architectures) [`BondTable::eval4`] calls the scalar path four times.

use crate::bond_kernel::{BondFlags, BondForces, BondState, BondTable, HotBond};
use crate::motion::integrate::Body;
use glam::DMat3;

/// Bond constants by field, padded to a multiple of 4 bonds.
#[derive(Default)]
pub(crate) struct BondSoa {
    ia: Vec<i32>,
    ib: Vec<i32>,
    /// p_a, p_b, n, e1, e2 (x, y, z each), q_rel0^-1 (x, y, z, w).
    v: [Vec<f64>; 19],
    /// area, kn, ks, i1, i2, j, r, beta, kn_lin, ks_lin.
    s: [Vec<f64>; 10],
}

impl BondSoa {
    pub fn new(hot: &[HotBond]) -> BondSoa {
        let n = hot.len().div_ceil(4) * 4;
        let mut soa = BondSoa::default();
        for k in 0..n {
            // Padding lanes repeat the last bond (evaluated, never written back).
            let h = &hot[k.min(hot.len() - 1)];
            soa.ia.push(h.a as i32);
            soa.ib.push(h.b as i32);
            let v = [
                h.p_a.x,
                h.p_a.y,
                h.p_a.z,
                h.p_b.x,
                h.p_b.y,
                h.p_b.z,
                h.n_a.x,
                h.n_a.y,
                h.n_a.z,
                h.e1_a.x,
                h.e1_a.y,
                h.e1_a.z,
                h.e2_a.x,
                h.e2_a.y,
                h.e2_a.z,
                h.q_rel0_inv.x,
                h.q_rel0_inv.y,
                h.q_rel0_inv.z,
                h.q_rel0_inv.w,
            ];
            for (c, x) in soa.v.iter_mut().zip(v) {
                c.push(x);
            }
            let s = &h.section;
            let sc = [
                s.area_m2,
                s.kn_pa_m,
                s.ks_pa_m,
                s.i1_m4,
                s.i2_m4,
                s.j_m4,
                s.r_m,
                h.strength.beta,
                h.kn_lin,
                h.ks_lin,
            ];
            for (c, x) in soa.s.iter_mut().zip(sc) {
                c.push(x);
            }
        }
        soa
    }
}

/// Block poses by field (x, q, rotation matrix by columns), refreshed every step.
#[derive(Default)]
pub(crate) struct BodySoa {
    /// x (3), q (x, y, z, w), rotation columns c0, c1, c2 (3 each).
    f: [Vec<f64>; 16],
}

impl BodySoa {
    pub fn refresh(&mut self, bodies: &[Body], rot: &[DMat3]) {
        for c in self.f.iter_mut() {
            c.resize(bodies.len(), 0.0);
        }
        for (i, (b, r)) in bodies.iter().zip(rot).enumerate() {
            let v = [
                b.x.x, b.x.y, b.x.z, b.q.x, b.q.y, b.q.z, b.q.w, r.x_axis.x, r.x_axis.y,
                r.x_axis.z, r.y_axis.x, r.y_axis.y, r.y_axis.z, r.z_axis.x, r.z_axis.y, r.z_axis.z,
            ];
            for (c, x) in self.f.iter_mut().zip(v) {
                c[i] = x;
            }
        }
    }
}

/// Whether this CPU runs the AVX2 build of [`BondTable::eval4`].
pub(crate) fn avx2_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Output slots of four bonds (forces, flags, stresses), each of length 4.
pub(crate) type Out4Mut<'a> = (
    &'a mut [BondForces],
    &'a mut [BondFlags],
    &'a mut [[f64; 2]],
);

impl BondTable {
    /// Evaluate bonds `k0..k0 + 4` (see the module docs); `active[j]` false leaves bond
    /// `k0 + j` untouched with zero output (released bonds and rigid links). `avx2` selects
    /// the vector build (pass true only when [`avx2_available`]).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn eval4(
        &self,
        k0: usize,
        active: [bool; 4],
        st: &mut [BondState],
        bodies: &[Body],
        rot: &[DMat3],
        soa: &BodySoa,
        mu: f64,
        avx2: bool,
        out: Out4Mut,
    ) {
        #[cfg(target_arch = "x86_64")]
        if avx2 {
            // SAFETY: the caller has checked that the CPU supports AVX2.
            unsafe { avx::eval4(self, k0, active, st, soa, mu, out) };
            return;
        }
        let _ = (avx2, soa);
        for j in 0..4 {
            (out.0[j], out.1[j], out.2[j]) = Default::default();
            if active[j] {
                let h = &self.hot[k0 + j];
                let (ia, ib) = (h.a as usize, h.b as usize);
                (out.0[j], out.1[j], out.2[j]) = self.eval(
                    k0 + j,
                    &mut st[j],
                    &bodies[ia],
                    &bodies[ib],
                    &rot[ia],
                    &rot[ib],
                    mu,
                );
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx {
    use super::*;
    use crate::law::parallel_bond::BreakMode;
    use core::arch::x86_64::*;
    use glam::DVec3;

    type F = __m256d;

    /// `[e(0), e(1), e(2), e(3)]` with `j` bound to each lane index, written out (closures
    /// do not inherit the target features of the function they are defined in).
    macro_rules! per_lane {
        ($j:ident => $e:expr) => {
            [
                {
                    let $j = 0usize;
                    $e
                },
                {
                    let $j = 1usize;
                    $e
                },
                {
                    let $j = 2usize;
                    $e
                },
                {
                    let $j = 3usize;
                    $e
                },
            ]
        };
    }

    #[derive(Clone, Copy)]
    struct V {
        x: F,
        y: F,
        z: F,
    }

    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn add(a: F, b: F) -> F {
        _mm256_add_pd(a, b)
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn sub(a: F, b: F) -> F {
        _mm256_sub_pd(a, b)
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn mul(a: F, b: F) -> F {
        _mm256_mul_pd(a, b)
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn div(a: F, b: F) -> F {
        _mm256_div_pd(a, b)
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn neg(a: F) -> F {
        _mm256_xor_pd(a, _mm256_set1_pd(-0.0))
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn abs(a: F) -> F {
        _mm256_andnot_pd(_mm256_set1_pd(-0.0), a)
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn splat(x: f64) -> F {
        _mm256_set1_pd(x)
    }
    /// `c ? a : b` per lane (c all ones or zeros).
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn sel(c: F, a: F, b: F) -> F {
        _mm256_blendv_pd(b, a, c)
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn ld(v: &[f64], k0: usize) -> F {
        debug_assert!(k0 + 4 <= v.len());
        _mm256_loadu_pd(v.as_ptr().add(k0))
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn gather(v: &[f64], idx: __m128i) -> F {
        _mm256_i32gather_pd::<8>(v.as_ptr(), idx)
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn arr(a: F) -> [f64; 4] {
        let mut o = [0.0; 4];
        _mm256_storeu_pd(o.as_mut_ptr(), a);
        o
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn from(a: [f64; 4]) -> F {
        _mm256_loadu_pd(a.as_ptr())
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn mask(m: [bool; 4]) -> F {
        let b = |x: bool| if x { -1i64 } else { 0 };
        _mm256_castsi256_pd(_mm256_set_epi64x(b(m[3]), b(m[2]), b(m[1]), b(m[0])))
    }

    impl V {
        #[inline]
        #[target_feature(enable = "avx2")]
        unsafe fn add(self, o: V) -> V {
            V {
                x: add(self.x, o.x),
                y: add(self.y, o.y),
                z: add(self.z, o.z),
            }
        }
        #[inline]
        #[target_feature(enable = "avx2")]
        unsafe fn sub(self, o: V) -> V {
            V {
                x: sub(self.x, o.x),
                y: sub(self.y, o.y),
                z: sub(self.z, o.z),
            }
        }
        #[inline]
        #[target_feature(enable = "avx2")]
        unsafe fn neg(self) -> V {
            V {
                x: neg(self.x),
                y: neg(self.y),
                z: neg(self.z),
            }
        }
        /// glam's `f64 * DVec3`.
        #[inline]
        #[target_feature(enable = "avx2")]
        unsafe fn scale(self, s: F) -> V {
            V {
                x: mul(s, self.x),
                y: mul(s, self.y),
                z: mul(s, self.z),
            }
        }
        /// glam's `dot`: `(x x' + y y') + z z'`.
        #[inline]
        #[target_feature(enable = "avx2")]
        unsafe fn dot(self, o: V) -> F {
            add(add(mul(self.x, o.x), mul(self.y, o.y)), mul(self.z, o.z))
        }
        /// glam's `cross`.
        #[inline]
        #[target_feature(enable = "avx2")]
        unsafe fn cross(self, o: V) -> V {
            V {
                x: sub(mul(self.y, o.z), mul(o.y, self.z)),
                y: sub(mul(self.z, o.x), mul(o.z, self.x)),
                z: sub(mul(self.x, o.y), mul(o.x, self.y)),
            }
        }
        #[inline]
        #[target_feature(enable = "avx2")]
        unsafe fn sel(c: F, a: V, b: V) -> V {
            V {
                x: sel(c, a.x, b.x),
                y: sel(c, a.y, b.y),
                z: sel(c, a.z, b.z),
            }
        }
        #[inline]
        #[target_feature(enable = "avx2")]
        unsafe fn lanes(self) -> [DVec3; 4] {
            let (x, y, z) = (arr(self.x), arr(self.y), arr(self.z));
            per_lane!(j => DVec3::new(x[j], y[j], z[j]))
        }
    }

    /// glam's `DMat3 * DVec3` with columns `c`: `(c0 v.x + c1 v.y) + c2 v.z`.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn mat_vec(c: &[V; 3], v: V) -> V {
        c[0].scale(v.x).add(c[1].scale(v.y)).add(c[2].scale(v.z))
    }

    /// glam's `m.transpose() * v`: component i is `column_i . v`.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn mat_t_vec(c: &[V; 3], v: V) -> V {
        V {
            x: c[0].dot(v),
            y: c[1].dot(v),
            z: c[2].dot(v),
        }
    }

    /// glam's `mul_quat`, term for term.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn qmul(a: [F; 4], b: [F; 4]) -> [F; 4] {
        let [x0, y0, z0, w0] = a;
        let [x1, y1, z1, w1] = b;
        [
            sub(add(add(mul(w0, x1), mul(x0, w1)), mul(y0, z1)), mul(z0, y1)),
            add(add(sub(mul(w0, y1), mul(x0, z1)), mul(y0, w1)), mul(z0, x1)),
            add(sub(add(mul(w0, z1), mul(x0, y1)), mul(y0, x1)), mul(z0, w1)),
            sub(sub(sub(mul(w0, w1), mul(x0, x1)), mul(y0, y1)), mul(z0, z1)),
        ]
    }

    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn eval4(
        t: &BondTable,
        k0: usize,
        active: [bool; 4],
        st: &mut [BondState],
        body: &BodySoa,
        mu: f64,
        out: Out4Mut,
    ) {
        let s = &t.soa;
        let ia = _mm_loadu_si128(s.ia.as_ptr().add(k0) as *const __m128i);
        let ib = _mm_loadu_si128(s.ib.as_ptr().add(k0) as *const __m128i);
        let g = |f: usize, idx: __m128i| gather(&body.f[f], idx);
        let gv = |f: usize, idx: __m128i| V {
            x: g(f, idx),
            y: g(f + 1, idx),
            z: g(f + 2, idx),
        };
        let xa = gv(0, ia);
        let xb = gv(0, ib);
        let ra = [gv(7, ia), gv(10, ia), gv(13, ia)];
        let rb = [gv(7, ib), gv(10, ib), gv(13, ib)];
        let c = |f: usize| ld(&s.v[f], k0);
        let cv = |f: usize| V {
            x: c(f),
            y: c(f + 1),
            z: c(f + 2),
        };
        let (p_a, p_b, n, e1, e2) = (cv(0), cv(3), cv(6), cv(9), cv(12));
        let pa = xa.add(mat_vec(&ra, p_a));
        let pb = xb.add(mat_vec(&rb, p_b));
        let d = mat_t_vec(&ra, pb.sub(pa));
        let dn = d.dot(n);
        let ds0 = d.dot(e1);
        let ds1 = d.dot(e2);
        // dq = qa^-1 qb q0^-1 (glam's inverse of a unit quaternion is its conjugate).
        let qa = [neg(g(3, ia)), neg(g(4, ia)), neg(g(5, ia)), g(6, ia)];
        let qb = [g(3, ib), g(4, ib), g(5, ib), g(6, ib)];
        let q0 = [c(15), c(16), c(17), c(18)];
        let th = rot_log(qmul(qmul(qa, qb), q0));
        let point = pa.add(pb).scale(splat(0.5));
        let intact_m = per_lane!(j => st[j].intact);
        let intact = mask(intact_m);

        // Parallel bond (as `parallel_bond_consts`).
        let sc = |f: usize| ld(&s.s[f], k0);
        let (area, kn, ks, i1, i2, jp, r, beta) =
            (sc(0), sc(1), sc(2), sc(3), sc(4), sc(5), sc(6), sc(7));
        let tt = th.dot(n);
        let tb0 = th.dot(e1);
        let tb1 = th.dot(e2);
        let kn_a = mul(kn, area);
        let ks_a = mul(ks, area);
        let f_n = mul(kn_a, dn);
        let fs0 = mul(neg(ks_a), ds0);
        let fs1 = mul(neg(ks_a), ds1);
        let m_t = mul(mul(neg(ks), jp), tt);
        let m_b0 = mul(mul(neg(kn), i1), tb0);
        let m_b1 = mul(mul(neg(kn), i2), tb1);
        let tau_twist = div(mul(abs(m_t), r), jp);
        let disc_bend = arr(div(
            mul(_mm256_sqrt_pd(add(mul(m_b0, m_b0), mul(m_b1, m_b1))), r),
            i1,
        ));
        let (k1, k2) = (arr(div(m_b0, i1)), arr(div(m_b1, i2)));
        let mut bend = [0.0; 4];
        for j in 0..4 {
            let h = &t.hot[k0 + j];
            bend[j] = if h.section.disc {
                disc_bend[j]
            } else {
                let mut sb: f64 = 0.0;
                for p in t.pts(h) {
                    sb = sb.max((k1[j] * p[1] - k2[j] * p[0]).abs());
                }
                sb
            };
        }
        let fs_mag = _mm256_sqrt_pd(add(mul(fs0, fs0), mul(fs1, fs1)));
        let inv_a = div(splat(1.0), area);
        let sigma_n = mul(f_n, inv_a);
        let sigma = arr(add(sigma_n, mul(beta, from(bend))));
        let tau = arr(add(mul(fs_mag, inv_a), mul(beta, tau_twist)));
        let e_pb = mul(
            splat(0.5),
            add(
                add(
                    add(
                        mul(mul(kn_a, dn), dn),
                        mul(ks_a, add(mul(ds0, ds0), mul(ds1, ds1))),
                    ),
                    mul(mul(mul(ks, jp), tt), tt),
                ),
                mul(kn, add(mul(mul(i1, tb0), tb0), mul(mul(i2, tb1), tb1))),
            ),
        );
        let zero = splat(0.0);
        let zv = V {
            x: zero,
            y: zero,
            z: zero,
        };
        // f_loc = 0 + (-f_n n + f_s0 e1 + f_s1 e2) on intact lanes, else 0.
        let fpb = n.scale(neg(f_n)).add(e1.scale(fs0)).add(e2.scale(fs1));
        let mpb = n.scale(m_t).add(e1.scale(m_b0)).add(e2.scale(m_b1));
        let f_loc = V::sel(intact, zv.add(fpb), zv);
        let m_loc = V::sel(intact, zv.add(mpb), zv);
        let energy = sel(intact, add(zero, e_pb), zero);

        let sigma_n = arr(sigma_n);
        let (dn_l, ds0_l, ds1_l) = (arr(dn), arr(ds0), arr(ds1));
        // The rotation per lane only for the release test of broken bonds (rare).
        let th_l = if intact_m.iter().all(|&i| i) {
            [DVec3::ZERO; 4]
        } else {
            th.lanes()
        };
        let (forces, flags, stress) = out;
        for j in 0..4 {
            flags[j] = BondFlags::default();
            stress[j] = [0.0; 2];
            let h = &t.hot[k0 + j];
            if intact_m[j] {
                let tensile = h.strength.tensile_pa;
                flags[j].brk = if sigma[j] >= tensile {
                    Some(BreakMode::Tension)
                } else {
                    let sigma_avg = sigma_n[j].min(tensile);
                    let tau_c = h.strength.cohesion_pa - sigma_avg * h.strength.tan_phi;
                    if tau[j] >= tau_c {
                        Some(BreakMode::Shear)
                    } else {
                        None
                    }
                };
                stress[j] = [sigma[j], tau[j]];
            } else {
                let lim = h.release_m;
                let (a, b) = (ds0_l[j], ds1_l[j]);
                if dn_l[j] > lim || (a * a + b * b).sqrt() > lim || th_l[j].length() > 0.05 {
                    flags[j].release = true;
                }
            }
        }

        // Linear part (as `linear_contact`; zero output without overlap).
        let overlap = neg(dn);
        let prev0 = from(per_lane!(j => st[j].ds_prev[0]));
        let prev1 = from(per_lane!(j => st[j].ds_prev[1]));
        let fsp0 = from(per_lane!(j => st[j].fs_lin[0]));
        let fsp1 = from(per_lane!(j => st[j].fs_lin[1]));
        let (kn_lin, ks_lin) = (sc(8), sc(9));
        // `linear_contact` returns early on `overlap <= 0` (NaN goes on).
        let on = _mm256_cmp_pd::<_CMP_NLE_UQ>(overlap, zero);
        let lf_n = mul(kn_lin, overlap);
        let lfs = V {
            x: sub(fsp0, mul(ks_lin, sub(ds0, prev0))),
            y: sub(fsp1, mul(ks_lin, sub(ds1, prev1))),
            z: sub(zero, mul(ks_lin, zero)),
        };
        let lim = mul(splat(mu), lf_n);
        let mag = _mm256_sqrt_pd(lfs.dot(lfs));
        let slide = _mm256_cmp_pd::<_CMP_GT_OQ>(mag, lim);
        let scale = sel(_mm256_cmp_pd::<_CMP_GT_OQ>(mag, zero), div(lim, mag), zero);
        let lfs = V::sel(slide, lfs.scale_r(scale), lfs);
        let le_s = sel(
            _mm256_cmp_pd::<_CMP_GT_OQ>(ks_lin, zero),
            div(mul(splat(0.5), lfs.dot(lfs)), ks_lin),
            zero,
        );
        let le = add(mul(mul(splat(0.5), lf_n), overlap), le_s);
        let lf_n = sel(on, lf_n, zero);
        let lfs = V::sel(on, lfs, zv);
        let le = sel(on, le, zero);
        let push = _mm256_cmp_pd::<_CMP_GT_OQ>(lf_n, zero);
        let f_loc = V::sel(push, f_loc.add(n.scale(lf_n)), f_loc);
        let f_loc = f_loc.add(e1.scale(lfs.x).add(e2.scale(lfs.y)));
        let energy = arr(add(energy, le));
        let fw = mat_vec(&ra, f_loc);
        let mw = mat_vec(&ra, m_loc);
        let ta = point.sub(xa).cross(fw).neg().sub(mw).lanes();
        let tb = point.sub(xb).cross(fw).add(mw).lanes();
        let fa = fw.neg().lanes();
        let fb = fw.lanes();
        let (lx, ly) = (arr(lfs.x), arr(lfs.y));

        for j in 0..4 {
            if !active[j] {
                flags[j] = BondFlags::default();
                stress[j] = [0.0; 2];
                forces[j] = BondForces::default();
                continue;
            }
            st[j].ds_prev = [ds0_l[j], ds1_l[j]];
            st[j].fs_lin = [lx[j], ly[j]];
            forces[j] = BondForces {
                fa: fa[j],
                ta: ta[j],
                fb: fb[j],
                tb: tb[j],
                energy: energy[j],
            };
        }
    }

    impl V {
        /// glam's `DVec3 * f64` (`f_s *= s`): each component `c * s`.
        #[inline]
        #[target_feature(enable = "avx2")]
        unsafe fn scale_r(self, s: F) -> V {
            V {
                x: mul(self.x, s),
                y: mul(self.y, s),
                z: mul(self.z, s),
            }
        }
    }

    /// `rot_log` per lane: the series in lanes, a large rotation per lane.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn rot_log(q: [F; 4]) -> V {
        let flip = _mm256_cmp_pd::<_CMP_LT_OQ>(q[3], splat(0.0));
        let v = V {
            x: sel(flip, neg(q[0]), q[0]),
            y: sel(flip, neg(q[1]), q[1]),
            z: sel(flip, neg(q[2]), q[2]),
        };
        let w = sel(flip, neg(q[3]), q[3]);
        let s2 = v.dot(v);
        let inv_w = div(splat(1.0), w);
        let x2 = mul(mul(s2, inv_w), inv_w);
        let series = mul(
            mul(splat(2.0), inv_w),
            add(
                sub(splat(1.0), div(x2, splat(3.0))),
                div(mul(x2, x2), splat(5.0)),
            ),
        );
        let big = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_NLT_UQ>(x2, splat(1e-4)));
        let f = if big == 0 {
            series
        } else {
            let (mut f, s2, w) = (arr(series), arr(s2), arr(w));
            for j in 0..4 {
                if big & (1 << j) != 0 {
                    let s = s2[j].sqrt();
                    f[j] = 2.0 * s.atan2(w[j]) / s;
                }
            }
            from(f)
        };
        // glam's `DVec3 * f64`.
        v.scale_r(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::pose::tests::box_mesh;
    use crate::model::build_block_model;
    use crate::model::params::{BondSection, Params};
    use glam::{DQuat, DVec3};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn bits(v: DVec3) -> [u64; 3] {
        [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()]
    }

    /// Random poses, states and active masks on real block models (face polygons and pfc
    /// discs): the four-lane evaluation must equal the scalar one bit for bit, in every
    /// output and in the bond states it updates.
    fn check(section: BondSection, avx2: bool) {
        let m = box_mesh(
            DVec3::new(1e-3, 0.7e-3, 0.5e-3),
            DMat3::IDENTITY,
            DVec3::ZERO,
        );
        let p = Params {
            n_blocks: 40,
            bond_section: section,
            ..Params::default()
        };
        let model = build_block_model(&m, &p).unwrap();
        let table = BondTable::new(&model.bonds);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut compared = [0usize; 4];
        for trial in 0..40 {
            // Strains around the bond strength (sigma_c / E ~ 1.5 %), some rotations large
            // enough for the rotation logarithm's exact branch.
            let (dx, da) = match trial % 4 {
                0 => (1e-9, 1e-4),
                1 => (2e-7, 3e-3),
                2 => (5e-6, 0.05),
                _ => (1e-5, 0.6),
            };
            let bodies: Vec<Body> = model
                .blocks
                .iter()
                .map(|b| {
                    let mut body = Body::new(b.x0_m, b.q0, b.mass_kg, b.inertia_kg_m2);
                    let r = |rng: &mut ChaCha8Rng| rng.random_range(-1.0..1.0);
                    body.x += DVec3::new(r(&mut rng), r(&mut rng), r(&mut rng)) * dx;
                    let axis = DVec3::new(r(&mut rng), r(&mut rng), r(&mut rng));
                    let ang = r(&mut rng) * da;
                    body.q = (DQuat::from_scaled_axis(axis.normalize() * ang) * b.q0).normalize();
                    if rng.random_range(0..10) == 0 {
                        // A quaternion with w < 0 (same rotation).
                        body.q = -body.q;
                    }
                    body
                })
                .collect();
            let rot: Vec<DMat3> = bodies.iter().map(|b| DMat3::from_quat(b.q)).collect();
            let mut soa = BodySoa::default();
            soa.refresh(&bodies, &rot);
            let nb = model.bonds.len();
            let states: Vec<BondState> = (0..nb)
                .map(|_| {
                    let r = |rng: &mut ChaCha8Rng| rng.random_range(-1.0..1.0);
                    BondState {
                        intact: rng.random_range(0..5) != 0,
                        released: false,
                        fs_lin: [r(&mut rng) * 1e-2, r(&mut rng) * 1e-2],
                        ds_prev: [r(&mut rng) * dx, r(&mut rng) * dx],
                    }
                })
                .collect();
            for k0 in (0..nb - nb % 4).step_by(4) {
                let active = [0, 1, 2, 3].map(|_| rng.random_range(0..8) != 0);
                let mut st4: Vec<BondState> = states[k0..k0 + 4].to_vec();
                let mut f4 = [BondForces::default(); 4];
                let mut fl4 = [BondFlags::default(); 4];
                let mut sg4 = [[0.0; 2]; 4];
                table.eval4(
                    k0,
                    active,
                    &mut st4,
                    &bodies,
                    &rot,
                    &soa,
                    p.friction,
                    avx2,
                    (&mut f4, &mut fl4, &mut sg4),
                );
                for j in 0..4 {
                    let k = k0 + j;
                    let mut st = states[k];
                    if !active[j] {
                        assert_eq!(bits(f4[j].fb), [0; 3]);
                        assert_eq!(st4[j].ds_prev, st.ds_prev);
                        continue;
                    }
                    let h = &table.hot[k];
                    let (a, b) = (h.a as usize, h.b as usize);
                    let (f, fl, sg) = table.eval(
                        k, &mut st, &bodies[a], &bodies[b], &rot[a], &rot[b], p.friction,
                    );
                    let g = &f4[j];
                    for (x, y) in [(f.fa, g.fa), (f.ta, g.ta), (f.fb, g.fb), (f.tb, g.tb)] {
                        assert_eq!(bits(x), bits(y), "bond {k} trial {trial}: {x} vs {y}");
                    }
                    assert_eq!(f.energy.to_bits(), g.energy.to_bits(), "bond {k}");
                    assert_eq!(sg.map(f64::to_bits), sg4[j].map(f64::to_bits), "bond {k}");
                    assert_eq!(fl.brk, fl4[j].brk, "bond {k}");
                    assert_eq!(fl.release, fl4[j].release, "bond {k}");
                    assert_eq!(
                        st.ds_prev.map(f64::to_bits),
                        st4[j].ds_prev.map(f64::to_bits)
                    );
                    assert_eq!(st.fs_lin.map(f64::to_bits), st4[j].fs_lin.map(f64::to_bits));
                    compared[0] += 1;
                    compared[1] += fl.brk.is_some() as usize;
                    compared[2] += fl.release as usize;
                    compared[3] += (f.energy > 0.0 && !st.intact) as usize;
                }
            }
        }
        // The random states reach every branch: breaks, releases, contact-only bonds.
        assert!(compared[0] > 1000, "{compared:?}");
        assert!(
            compared[1] > 10 && compared[2] > 10 && compared[3] > 10,
            "{compared:?}"
        );
    }

    #[test]
    fn lanes_match_scalar_bit_for_bit() {
        for section in [BondSection::Face, BondSection::Pfc] {
            check(section, false);
            if avx2_available() {
                check(section, true);
            }
        }
    }
}
