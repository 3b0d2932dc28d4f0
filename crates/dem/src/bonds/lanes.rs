//! Four bonds at a time: [`BondTable::eval4`] computes exactly what four calls of
//! [`BondTable::eval`] compute, with 256-bit AVX instructions when the CPU has AVX2.
//!
//! Why: the bond loop is most of a crush and is straight-line arithmetic (~300 flops per bond)
//! that the scalar code issued one double at a time. Here the bond constants sit in
//! structure-of-arrays form ([`BondSoa`]), the positions and orientations of the blocks are
//! gathered per lane from [`BodySoa`] (refreshed once per step; the rotation matrices are
//! formed in the lanes from the quaternions, with glam's formula), and the law itself is the
//! scalar path's own source: [`bond_local`](super::bond_local) (parallel bond and linear part)
//! and [`may_fail`](crate::law::parallel_bond::may_fail), generic over
//! [`Lane`](crate::law::lane::Lane), run here on `simd::F4` (four lanes that carry the
//! [`Avx2`] token). The kinematics around it are glam's operations written out term for term
//! (`crate::simd`: no fused multiply-add, the same association of every sum), so the results
//! are bit for bit those of [`BondTable::eval`]: `tests::lanes_match_scalar_bit_for_bit`
//! checks this on random bonds, and a whole crush writes byte-identical tables with either
//! path.
//!
//! The linear-part history and the outputs are kept by block of four bonds, field by field
//! ([`LANE_HIST`], [`LANE_OUT`]), so they move as whole vectors. The failure test of a face
//! section needs the extreme bending fibre, a maximum over the polygon vertices that does not
//! vectorise; it is needed only when a bond may fail, so the lanes first bound it
//! ([`may_fail`](crate::law::parallel_bond::may_fail)) and run the exact vertex loop
//! ([`bending_stress`](crate::law::parallel_bond::bending_stress), then
//! [`failure`](crate::law::parallel_bond::failure), as the scalar path) only on lanes that may
//! fail. The decision is therefore the exact one. Stresses are written only for failing bonds
//! (the break record); the end-of-run stresses come from [`BondTable::stress`]. The branches
//! that do not vectorise (the rotation logarithm of a large rotation, the exact fibre, the
//! release test of broken bonds) run per lane on the lane values. Without AVX2 (or on other
//! architectures) [`BondTable::eval4`] calls the scalar path four times.

use super::{
    event, hist_at, out_at, BondForces, BondHist, BondState, BondTable, HotBond, LANE_HIST,
    LANE_OUT,
};
use crate::cpu::Avx2;
use crate::law::parallel_bond::BreakMode;
use crate::motion::integrate::Body;
use glam::DMat3;

/// Columns of [`BondSoa::v`]: the bond frame, each vector as three consecutive columns
/// (x, y, z) and the inverse initial relative rotation as four (x, y, z, w).
mod vcol {
    pub const P_A: usize = 0;
    pub const P_B: usize = 3;
    pub const N: usize = 6;
    pub const E1: usize = 9;
    pub const E2: usize = 12;
    pub const Q_REL0_INV: usize = 15;
    pub const COUNT: usize = 19;
}

/// Columns of [`BondSoa::s`]: the section, stiffness and strength scalars.
mod scol {
    pub const AREA: usize = 0;
    pub const KN: usize = 1;
    pub const KS: usize = 2;
    pub const I1: usize = 3;
    pub const I2: usize = 4;
    pub const J: usize = 5;
    pub const R: usize = 6;
    pub const BETA: usize = 7;
    pub const KN_LIN: usize = 8;
    pub const KS_LIN: usize = 9;
    pub const TENSILE: usize = 10;
    pub const COHESION: usize = 11;
    pub const TAN_PHI: usize = 12;
    /// Bound radius of the extreme fibre.
    pub const R_BOUND: usize = 13;
    /// Disc section: all bits set; polygon: zero (a lane mask as it is).
    pub const DISC: usize = 14;
    /// 1 / area, the same IEEE value the law computes every step.
    pub const INV_AREA: usize = 15;
    pub const COUNT: usize = 16;
}

/// Bond constants by field, padded to a multiple of 4 bonds; column `f` of `v` or `s` holds
/// field `f` ([`vcol`], [`scol`]) of every bond.
#[derive(Default)]
pub(crate) struct BondSoa {
    ia: Vec<i32>,
    ib: Vec<i32>,
    v: [Vec<f64>; vcol::COUNT],
    s: [Vec<f64>; scol::COUNT],
}

impl BondSoa {
    pub fn new(hot: &[HotBond], r_bound: impl Fn(&HotBond) -> f64) -> BondSoa {
        let n = hot.len().div_ceil(4) * 4;
        let mut soa = BondSoa::default();
        for k in 0..n {
            // Padding lanes repeat the last bond (evaluated, never written back).
            let h = &hot[k.min(hot.len() - 1)];
            soa.ia.push(h.a as i32);
            soa.ib.push(h.b as i32);
            let mut v = [0.0; vcol::COUNT];
            for (col, d) in [
                (vcol::P_A, h.p_a),
                (vcol::P_B, h.p_b),
                (vcol::N, h.n_a),
                (vcol::E1, h.e1_a),
                (vcol::E2, h.e2_a),
            ] {
                v[col..col + 3].copy_from_slice(&d.to_array());
            }
            v[vcol::Q_REL0_INV..vcol::Q_REL0_INV + 4].copy_from_slice(&h.q_rel0_inv.to_array());
            for (c, x) in soa.v.iter_mut().zip(v) {
                c.push(x);
            }
            let s = &h.section;
            let mut sc = [0.0; scol::COUNT];
            sc[scol::AREA] = s.area_m2;
            sc[scol::KN] = s.kn_pa_m;
            sc[scol::KS] = s.ks_pa_m;
            sc[scol::I1] = s.i1_m4;
            sc[scol::I2] = s.i2_m4;
            sc[scol::J] = s.j_m4;
            sc[scol::R] = s.r_m;
            sc[scol::BETA] = h.strength.beta;
            sc[scol::KN_LIN] = h.kn_lin;
            sc[scol::KS_LIN] = h.ks_lin;
            sc[scol::TENSILE] = h.strength.tensile_pa;
            sc[scol::COHESION] = h.strength.cohesion_pa;
            sc[scol::TAN_PHI] = h.strength.tan_phi;
            sc[scol::R_BOUND] = r_bound(h);
            sc[scol::DISC] = if s.disc {
                f64::from_bits(u64::MAX)
            } else {
                0.0
            };
            sc[scol::INV_AREA] = 1.0 / s.area_m2;
            for (c, x) in soa.s.iter_mut().zip(sc) {
                c.push(x);
            }
        }
        soa
    }
}

/// Block positions and orientations, one 64-byte record per block (x, y, z, then q as x, y,
/// z, w, and a pad), refreshed every step: the lanes load two records' halves and transpose
/// them, cheaper than seven gathers per side.
#[derive(Default)]
pub(crate) struct BodySoa {
    rec: Vec<[f64; 8]>,
}

impl BodySoa {
    pub fn refresh(&mut self, bodies: &[Body]) {
        self.rec.clear();
        self.rec.extend(
            bodies
                .iter()
                .map(|b| [b.x.x, b.x.y, b.x.z, b.q.x, b.q.y, b.q.z, b.q.w, 0.0]),
        );
    }
}

/// What [`BondTable::eval4`] writes for one block of four bonds: the history block
/// ([`LANE_HIST`] values, read and updated), the output block ([`LANE_OUT`] values), the event
/// bits of the four bonds ([`event`]) and, for bonds that fail, their stresses
/// (`[sigma, tau]`, Pa; the other entries are left as they were).
pub(crate) struct Lanes<'a> {
    pub hist: &'a mut [f64],
    pub out: &'a mut [f64],
    pub events: &'a mut [u8],
    pub stress: &'a mut [[f64; 2]],
}

/// The event bits of a scalar evaluation.
fn events_of(brk: Option<BreakMode>, release: bool) -> u8 {
    let b = match brk {
        Some(BreakMode::Tension) => event::TENSION,
        Some(BreakMode::Shear) => event::SHEAR,
        None => 0,
    };
    b | if release { event::RELEASE } else { 0 }
}

impl BondTable {
    /// Evaluate the bonds of block `c` (bonds `4c..4c + 4`; `states` holds the states of
    /// those that exist, fewer than four in the last block). A bond released to the contact
    /// detection, a rigid link or a padding lane gives zero output and keeps its history.
    /// With an [`Avx2`] token the vector build runs, else the scalar one (bit for bit equal).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn eval4(
        &self,
        c: usize,
        states: &[BondState],
        bodies: &[Body],
        rot: &[DMat3],
        soa: &BodySoa,
        mu: f64,
        avx2: Option<Avx2>,
        lanes: Lanes,
    ) {
        let k0 = 4 * c;
        let (active, intact) = self.lane_masks(k0, states);
        #[cfg(target_arch = "x86_64")]
        if let Some(tok) = avx2 {
            // SAFETY: an Avx2 token exists only where the CPU has AVX2 (crate::cpu).
            unsafe { avx::eval4(tok, self, k0, active, intact, soa, mu, lanes) };
            return;
        }
        let _ = (avx2, soa);
        for j in 0..4 {
            lanes.events[j] = 0;
            if !active[j] {
                BondForces::default().set(lanes.out, j);
                continue;
            }
            let h = &self.hot[k0 + j];
            let (ia, ib) = (h.a as usize, h.b as usize);
            let mut hist = BondHist::get(lanes.hist, j);
            let (f, fl, sg) = self.eval(
                k0 + j,
                intact[j],
                &mut hist,
                &bodies[ia],
                &bodies[ib],
                &rot[ia],
                &rot[ib],
                mu,
            );
            hist.set(lanes.hist, j);
            f.set(lanes.out, j);
            lanes.events[j] = events_of(fl.brk, fl.release);
            if fl.brk.is_some() {
                lanes.stress[j] = sg;
            }
        }
    }
}

impl BondTable {
    /// Which of bonds `k0..k0 + 4` are evaluated (`states` holds those that exist; released
    /// bonds and rigid links are not) and which of those are intact.
    #[inline]
    fn lane_masks(&self, k0: usize, states: &[BondState]) -> ([bool; 4], [bool; 4]) {
        let active: [bool; 4] = std::array::from_fn(|j| {
            j < states.len() && !(states[j].released || self.hot[k0 + j].rigid)
        });
        let intact = std::array::from_fn(|j| active[j] && states[j].intact);
        (active, intact)
    }

    /// [`BondTable::eval4`] on consecutive blocks `c0..c0 + n` with `states` the states of
    /// their bonds and the slices of those blocks (`hist`: `LANE_HIST * n` values, `out`:
    /// `LANE_OUT * n`, `events` and `stress`: `4 n`). One call per parallel task keeps the
    /// per-block dispatch out of the loop.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn eval_blocks(
        &self,
        c0: usize,
        states: &[BondState],
        bodies: &[Body],
        rot: &[DMat3],
        soa: &BodySoa,
        mu: f64,
        avx2: Option<Avx2>,
        lanes: Lanes,
    ) {
        let n = lanes.events.len() / 4;
        assert!(
            lanes.hist.len() == LANE_HIST * n
                && lanes.out.len() == LANE_OUT * n
                && lanes.stress.len() == 4 * n
                && states.len() <= 4 * n
                && states.len() + 4 > 4 * n
        );
        #[cfg(target_arch = "x86_64")]
        if let Some(tok) = avx2 {
            // SAFETY: an Avx2 token exists only where the CPU has AVX2 (crate::cpu).
            unsafe { avx::eval_blocks(tok, self, c0, states, soa, mu, lanes) };
            return;
        }
        for (i, (((hist, out), events), stress)) in lanes
            .hist
            .chunks_mut(LANE_HIST)
            .zip(lanes.out.chunks_mut(LANE_OUT))
            .zip(lanes.events.chunks_mut(4))
            .zip(lanes.stress.chunks_mut(4))
            .enumerate()
        {
            let st = &states[4 * i..(4 * i + 4).min(states.len())];
            let l = Lanes {
                hist,
                out,
                events,
                stress,
            };
            self.eval4(c0 + i, st, bodies, rot, soa, mu, avx2, l);
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx {
    use super::super::{bond_local, released};
    use super::*;
    use crate::law::lane::Lane;
    use crate::law::parallel_bond::{bending_stress, failure, may_fail, BondKinematics, PbConsts};
    use crate::simd::*;
    use core::arch::x86_64::*;

    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn ld(v: &[f64], k0: usize) -> F {
        debug_assert!(k0 + 4 <= v.len());
        _mm256_loadu_pd(v.as_ptr().add(k0))
    }
    /// Records `idx` of `body` in lanes: position and quaternion (x, y, z, w).
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn records(body: &BodySoa, idx: &[i32]) -> (V, [F; 4]) {
        let p = |j: usize| body.rec[idx[j] as usize].as_ptr();
        let (p0, p1, p2, p3) = (p(0), p(1), p(2), p(3));
        let half = |o: usize| {
            let (r0, r1) = (_mm256_loadu_pd(p0.add(o)), _mm256_loadu_pd(p1.add(o)));
            let (r2, r3) = (_mm256_loadu_pd(p2.add(o)), _mm256_loadu_pd(p3.add(o)));
            let (t0, t1) = (_mm256_unpacklo_pd(r0, r1), _mm256_unpackhi_pd(r0, r1));
            let (t2, t3) = (_mm256_unpacklo_pd(r2, r3), _mm256_unpackhi_pd(r2, r3));
            [
                _mm256_permute2f128_pd::<0x20>(t0, t2),
                _mm256_permute2f128_pd::<0x20>(t1, t3),
                _mm256_permute2f128_pd::<0x31>(t0, t2),
                _mm256_permute2f128_pd::<0x31>(t1, t3),
            ]
        };
        let [x, y, z, qx] = half(0);
        let [qy, qz, qw, _] = half(4);
        (V { x, y, z }, [qx, qy, qz, qw])
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn mask(m: [bool; 4]) -> F {
        let b = |x: bool| if x { -1i64 } else { 0 };
        _mm256_castsi256_pd(_mm256_set_epi64x(b(m[3]), b(m[2]), b(m[1]), b(m[0])))
    }

    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn eval_blocks(
        tok: Avx2,
        t: &BondTable,
        c0: usize,
        states: &[BondState],
        body: &BodySoa,
        mu: f64,
        lanes: Lanes,
    ) {
        for i in 0..lanes.events.len() / 4 {
            let k0 = 4 * (c0 + i);
            let st = &states[4 * i..(4 * i + 4).min(states.len())];
            let (active, intact) = t.lane_masks(k0, st);
            let l = Lanes {
                hist: &mut lanes.hist[LANE_HIST * i..LANE_HIST * (i + 1)],
                out: &mut lanes.out[LANE_OUT * i..LANE_OUT * (i + 1)],
                events: &mut lanes.events[4 * i..4 * i + 4],
                stress: &mut lanes.stress[4 * i..4 * i + 4],
            };
            eval4(tok, t, k0, active, intact, body, mu, l);
        }
    }

    #[inline]
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn eval4(
        tok: Avx2,
        t: &BondTable,
        k0: usize,
        active_m: [bool; 4],
        intact_m: [bool; 4],
        body: &BodySoa,
        mu: f64,
        lanes: Lanes,
    ) {
        // The unaligned vector loads and stores below stay inside these blocks.
        assert!(
            lanes.hist.len() >= LANE_HIST
                && lanes.out.len() >= LANE_OUT
                && lanes.events.len() >= 4
                && lanes.stress.len() >= 4
                && k0 + 4 <= t.soa.ia.len()
        );
        let s = &t.soa;
        let (xa, qa) = records(body, &s.ia[k0..k0 + 4]);
        let (xb, qb) = records(body, &s.ib[k0..k0 + 4]);
        let ra = from_quat(qa);
        let rb = from_quat(qb);
        let c = |f: usize| ld(&s.v[f], k0);
        let cv = |f: usize| V {
            x: c(f),
            y: c(f + 1),
            z: c(f + 2),
        };
        let (p_a, p_b, n, e1, e2) = (
            cv(vcol::P_A),
            cv(vcol::P_B),
            cv(vcol::N),
            cv(vcol::E1),
            cv(vcol::E2),
        );
        let pa = xa.add(mat_vec(&ra, p_a));
        let pb = xb.add(mat_vec(&rb, p_b));
        let d = mat_t_vec(&ra, pb.sub(pa));
        let dn = d.dot(n);
        let ds0 = d.dot(e1);
        let ds1 = d.dot(e2);
        // dq = qa^-1 qb q0^-1 (glam's inverse of a unit quaternion is its conjugate).
        let qa_inv = [neg(qa[0]), neg(qa[1]), neg(qa[2]), qa[3]];
        let q = vcol::Q_REL0_INV;
        let q0 = [c(q), c(q + 1), c(q + 2), c(q + 3)];
        let th = rot_log(qmul(qmul(qa_inv, qb), q0));
        let point = pa.add(pb).scale(splat(0.5));
        let intact = mask(intact_m);
        let active = mask(active_m);

        // The law, from the scalar path's own source (`bond_local`).
        let w = |x: F| F4::new(tok, x);
        let sc = |f: usize| w(ld(&s.s[f], k0));
        let cs = PbConsts {
            area: sc(scol::AREA),
            inv_area: sc(scol::INV_AREA),
            kn: sc(scol::KN),
            ks: sc(scol::KS),
            i1: sc(scol::I1),
            i2: sc(scol::I2),
            j: sc(scol::J),
            r: sc(scol::R),
            beta: sc(scol::BETA),
            tensile: sc(scol::TENSILE),
            cohesion: sc(scol::COHESION),
            tan_phi: sc(scol::TAN_PHI),
            disc: M4::new(tok, ld(&s.s[scol::DISC], k0)),
        };
        let (n, e1, e2, thl) = (
            n.lanes_of(tok),
            e1.lanes_of(tok),
            e2.lanes_of(tok),
            th.lanes_of(tok),
        );
        let kin = BondKinematics {
            delta_n: w(dn),
            delta_s: [w(ds0), w(ds1)],
            theta_t: thl.dot(n),
            theta_b: [thl.dot(e1), thl.dot(e2)],
        };
        let hist = lanes.hist;
        let hp = hist.as_mut_ptr();
        let hl = |at: usize| _mm256_loadu_pd(hp.add(at));
        let (fsp0, fsp1, prev0, prev1) = (
            hl(hist_at::FS0),
            hl(hist_at::FS1),
            hl(hist_at::DP0),
            hl(hist_at::DP1),
        );
        let hist0 = BondHist {
            fs: [w(fsp0), w(fsp1)],
            dp: [w(prev0), w(prev1)],
        };
        let lin = [sc(scol::KN_LIN), sc(scol::KS_LIN), F4::splat(tok, mu)];
        let l = bond_local(
            tok,
            M4::new(tok, intact),
            &kin,
            &cs,
            hist0,
            lin,
            [n, e1, e2],
        );
        let e = &l.pb;
        let may_fail = may_fail(tok, e, &cs, sc(scol::R_BOUND)).raw();
        let slow = _mm256_movemask_pd(_mm256_and_pd(intact, may_fail));

        let events = lanes.events;
        events[..4].fill(0);
        if slow != 0 {
            // The exact failure test on the lanes that may fail.
            let (k1, k2, disc_bend) =
                (arr(e.k[0].raw()), arr(e.k[1].raw()), arr(e.disc_bend.raw()));
            let (sigma_n, tau, tau_c) =
                (arr(e.sigma_n.raw()), arr(e.tau.raw()), arr(e.tau_c.raw()));
            for j in 0..4 {
                if slow & (1 << j) == 0 {
                    continue;
                }
                let h = &t.hot[k0 + j];
                let bend = bending_stress(h.section.disc, disc_bend[j], [k1[j], k2[j]], t.pts(h));
                let sigma = sigma_n[j] + h.strength.beta * bend;
                let brk = failure(sigma, tau[j], tau_c[j], h.strength.tensile_pa);
                if brk.is_some() {
                    events[j] = events_of(brk, false);
                    lanes.stress[j] = [sigma, tau[j]];
                }
            }
        }
        let broken = _mm256_movemask_pd(_mm256_andnot_pd(intact, active));
        if broken != 0 {
            // Release test of broken bonds (rare).
            let (dn_l, ds0_l, ds1_l, th_l) = (arr(dn), arr(ds0), arr(ds1), th.lanes());
            for j in 0..4 {
                if broken & (1 << j) != 0
                    && released(
                        dn_l[j],
                        [ds0_l[j], ds1_l[j]],
                        th_l[j],
                        t.hot[k0 + j].release_m,
                    )
                {
                    events[j] |= event::RELEASE;
                }
            }
        }
        let zero = splat(0.0);
        let (f_loc, m_loc, energy) = (V::of_lanes(l.f_loc), V::of_lanes(l.m_loc), l.energy.raw());
        _mm256_storeu_pd(hp.add(hist_at::FS0), sel(active, l.fs.x.raw(), fsp0));
        _mm256_storeu_pd(hp.add(hist_at::FS1), sel(active, l.fs.y.raw(), fsp1));
        _mm256_storeu_pd(hp.add(hist_at::DP0), sel(active, ds0, prev0));
        _mm256_storeu_pd(hp.add(hist_at::DP1), sel(active, ds1, prev1));

        let fw = mat_vec(&ra, f_loc);
        let mw = mat_vec(&ra, m_loc);
        let ta = point.sub(xa).cross(fw).neg().sub(mw);
        let tb = point.sub(xb).cross(fw).add(mw);
        let op = lanes.out.as_mut_ptr();
        for (at, v) in [(out_at::FB, fw), (out_at::TA, ta), (out_at::TB, tb)] {
            _mm256_storeu_pd(op.add(at), sel(active, v.x, zero));
            _mm256_storeu_pd(op.add(at + 4), sel(active, v.y, zero));
            _mm256_storeu_pd(op.add(at + 8), sel(active, v.z, zero));
        }
        _mm256_storeu_pd(op.add(out_at::ENERGY), sel(active, energy, zero));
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

    /// Random poses, histories, states and masks on real block models (face polygons and pfc
    /// discs): the four-lane evaluation must equal the scalar one bit for bit, in every output,
    /// event and stress of a failing bond, and in the histories it updates.
    fn check(section: BondSection) {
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
        let nb = model.bonds.len();
        let nc = nb.div_ceil(4);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut compared = [0usize; 5];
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
            soa.refresh(&bodies);
            let states: Vec<BondState> = (0..nb)
                .map(|_| BondState {
                    intact: rng.random_range(0..5) != 0,
                    released: rng.random_range(0..8) == 0,
                })
                .collect();
            let hist0: Vec<f64> = (0..LANE_HIST * nc)
                .map(|i| rng.random_range(-1.0..1.0) * if i % 16 < 8 { 1e-2 } else { dx })
                .collect();
            let mut out = [vec![f64::NAN; LANE_OUT * nc], vec![f64::NAN; LANE_OUT * nc]];
            let mut hist = [hist0.clone(), hist0.clone()];
            let mut ev = [vec![9u8; 4 * nc], vec![9u8; 4 * nc]];
            let mut sg = [vec![[-1.0; 2]; 4 * nc], vec![[-1.0; 2]; 4 * nc]];
            let paths = [None, Avx2::detect()];
            for (w, &avx2) in paths.iter().enumerate() {
                for c in 0..nc {
                    let st = &states[4 * c..(4 * c + 4).min(nb)];
                    table.eval4(
                        c,
                        st,
                        &bodies,
                        &rot,
                        &soa,
                        p.friction,
                        avx2,
                        Lanes {
                            hist: &mut hist[w][LANE_HIST * c..LANE_HIST * (c + 1)],
                            out: &mut out[w][LANE_OUT * c..LANE_OUT * (c + 1)],
                            events: &mut ev[w][4 * c..4 * c + 4],
                            stress: &mut sg[w][4 * c..4 * c + 4],
                        },
                    );
                }
            }
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&out[0]), bits(&out[1]), "trial {trial}");
            assert_eq!(bits(&hist[0]), bits(&hist[1]), "trial {trial}");
            assert_eq!(ev[0], ev[1], "trial {trial}");
            for k in 0..nb {
                assert_eq!(
                    sg[0][k].map(f64::to_bits),
                    sg[1][k].map(f64::to_bits),
                    "bond {k}"
                );
            }
            // The scalar block path against `eval` itself and the padding / inactive rules.
            for k in 0..4 * nc {
                let (c, j) = (k / 4, k % 4);
                let ob = &out[0][LANE_OUT * c..LANE_OUT * (c + 1)];
                let hb = &hist[0][LANE_HIST * c..LANE_HIST * (c + 1)];
                let hb0 = &hist0[LANE_HIST * c..LANE_HIST * (c + 1)];
                let f = BondForces::get(ob, j);
                if k >= nb || states[k].released || table.hot[k].rigid {
                    assert_eq!(f.fb, DVec3::ZERO);
                    assert_eq!(f.energy, 0.0);
                    assert_eq!(BondHist::get(hb, j), BondHist::get(hb0, j));
                    assert_eq!(ev[0][k], 0);
                    continue;
                }
                let h = &table.hot[k];
                let (a, b) = (h.a as usize, h.b as usize);
                let mut st = BondHist::get(hb0, j);
                let (g, fl, s) = table.eval(
                    k,
                    states[k].intact,
                    &mut st,
                    &bodies[a],
                    &bodies[b],
                    &rot[a],
                    &rot[b],
                    p.friction,
                );
                assert_eq!(st, BondHist::get(hb, j));
                assert_eq!(g.fb, f.fb);
                assert_eq!(g.ta, f.ta);
                assert_eq!(g.tb, f.tb);
                assert_eq!(g.energy, f.energy);
                assert_eq!(events_of(fl.brk, fl.release), ev[0][k], "bond {k}");
                if fl.brk.is_some() {
                    assert_eq!(s, sg[0][k]);
                    // The pure stress of the end-of-run tables is the failure test's.
                    assert_eq!(table.stress(k, &bodies[a], &bodies[b], &rot[a], &rot[b]), s);
                } else {
                    assert_eq!(sg[0][k], [-1.0; 2]);
                }
                compared[0] += 1;
                compared[1] += (ev[0][k] & event::TENSION != 0) as usize;
                compared[2] += (ev[0][k] & event::SHEAR != 0) as usize;
                compared[3] += fl.release as usize;
                compared[4] += (g.energy > 0.0 && !states[k].intact) as usize;
            }
        }
        // The random states reach every branch: both failure modes, releases, contact-only
        // bonds.
        assert!(compared[0] > 1000, "{compared:?}");
        assert!(
            compared[1] > 10 && compared[2] > 10 && compared[3] > 10 && compared[4] > 10,
            "{compared:?}"
        );
    }

    #[test]
    fn lanes_match_scalar_bit_for_bit() {
        for section in [BondSection::Face, BondSection::Pfc] {
            check(section);
        }
    }
}
