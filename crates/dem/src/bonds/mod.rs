//! The per-bond work of the force loop (step 1 of [`crate::run::Crusher::step`]) on a packed
//! copy of the bond constants.
//!
//! Why a copy: [`Bond`] carries what the outputs need (face polygon in the world, its area and
//! normal at the start) and keeps its section polygon in a heap vector of its own, so a loop
//! over bonds would visit one scattered allocation per bond per step and call the law through
//! a by-value struct return. Here the constants the loop reads sit in one array in bond order
//! and the section polygons of all bonds in one flat table, and the evaluation writes only
//! what the rest of the step reads (forces and torques; stresses and the break/release flags
//! in separate small arrays). The law itself is [`bond_local`], written once over
//! [`Lane`] from the law's functions
//! ([`parallel_bond_elastic`], [`linear_contact_lanes`]) for this scalar path and the AVX2
//! lanes of [`lanes`], so the two agree bit for bit and a change to the law is made once.

use crate::law::lane::{Lane, Vec3};
use crate::law::linear::linear_contact_lanes;
use crate::law::parallel_bond::{
    bending_stress, failure, parallel_bond_consts, parallel_bond_elastic, BondKinematics,
    BondStrength, BreakMode, PbConsts, PbElastic, SectionConsts,
};
use crate::model::bond::Bond;
use crate::motion::integrate::{rot_log, Body};
use glam::{DMat3, DQuat, DVec3};

pub(crate) mod lanes;

/// State of one bond that the rest of the step reads.
#[derive(Clone, Copy, Debug, Default)]
pub struct BondState {
    /// The bond holds (not broken).
    pub intact: bool,
    /// Broken and handed over to geometric contact detection.
    pub released: bool,
}

/// Linear-part history of one bond: the shear force on B (components along e1, e2; the frame
/// turns with A) and the shear displacement of the last step. Kept by lane block (see
/// [`LANE_HIST`]) so that the force loop loads and stores it as whole vectors.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct BondHist<L = f64> {
    pub fs: [L; 2],
    pub dp: [L; 2],
}

/// Values of history per block of four bonds: `fs[0]`, `fs[1]`, `dp[0]`, `dp[1]` of the four
/// bonds, field by field (bond `4c + j` at `LANE_HIST * c + 4 * field + j`).
pub(crate) const LANE_HIST: usize = 16;
/// Values of output per block of four bonds: force on B (x, y, z), torque on A (x, y, z),
/// torque on B (x, y, z) and stored energy, field by field like [`LANE_HIST`]. The force on A
/// is minus the force on B and is not stored.
pub(crate) const LANE_OUT: usize = 40;

/// Where each field of a history block starts (four lanes per field, see [`LANE_HIST`]):
/// the linear part's shear force (two components) and the previous shear displacement.
pub(crate) mod hist_at {
    pub const FS0: usize = 0;
    pub const FS1: usize = 4;
    pub const DP0: usize = 8;
    pub const DP1: usize = 12;
}

/// Where each field of an output block starts (see [`LANE_OUT`]): a vector field holds x at
/// the offset, y four values later and z eight values later.
pub(crate) mod out_at {
    pub const FB: usize = 0;
    pub const TA: usize = 12;
    pub const TB: usize = 24;
    pub const ENERGY: usize = 36;
}

/// Event bits of a bond in a step (`bond_flags`).
pub(crate) mod event {
    pub const TENSION: u8 = 1;
    pub const SHEAR: u8 = 2;
    pub const RELEASE: u8 = 4;
}

impl BondHist {
    pub(crate) fn get(block: &[f64], j: usize) -> BondHist {
        BondHist {
            fs: [block[hist_at::FS0 + j], block[hist_at::FS1 + j]],
            dp: [block[hist_at::DP0 + j], block[hist_at::DP1 + j]],
        }
    }
    pub(crate) fn set(self, block: &mut [f64], j: usize) {
        block[hist_at::FS0 + j] = self.fs[0];
        block[hist_at::FS1 + j] = self.fs[1];
        block[hist_at::DP0 + j] = self.dp[0];
        block[hist_at::DP1 + j] = self.dp[1];
    }
}

impl BondForces {
    /// Lane `j` of an output block (see [`LANE_OUT`]).
    #[inline]
    pub(crate) fn get(block: &[f64], j: usize) -> BondForces {
        let v = |at: usize| DVec3::new(block[at + j], block[at + 4 + j], block[at + 8 + j]);
        BondForces {
            ta: v(out_at::TA),
            fb: v(out_at::FB),
            tb: v(out_at::TB),
            energy: block[out_at::ENERGY + j],
        }
    }
    pub(crate) fn set(&self, block: &mut [f64], j: usize) {
        for (at, v) in [
            (out_at::FB, self.fb),
            (out_at::TA, self.ta),
            (out_at::TB, self.tb),
        ] {
            block[at + j] = v.x;
            block[at + 4 + j] = v.y;
            block[at + 8 + j] = v.z;
        }
        block[out_at::ENERGY + j] = self.energy;
    }
}

/// The constants of one bond that the force loop reads (see the module docs).
#[derive(Clone, Copy, Debug)]
pub(crate) struct HotBond {
    pub a: u32,
    pub b: u32,
    /// Section polygon: offset and length in the fibre table.
    pts_at: u32,
    pts_len: u32,
    pub p_a: DVec3,
    pub p_b: DVec3,
    pub n_a: DVec3,
    pub e1_a: DVec3,
    pub e2_a: DVec3,
    pub q_rel0_inv: DQuat,
    pub section: SectionConsts,
    pub strength: BondStrength,
    pub kn_lin: f64,
    pub ks_lin: f64,
    /// A broken bond is released to the contact detection beyond this opening or slip (m).
    pub release_m: f64,
    /// Rigid link (never evaluated).
    pub rigid: bool,
}

/// Packed constants of all bonds and their section polygons.
pub(crate) struct BondTable {
    pub hot: Vec<HotBond>,
    fibres: Vec<[f64; 2]>,
    /// The same constants by field, for the four-lane evaluation (`bonds::lanes`).
    pub soa: lanes::BondSoa,
}

impl BondTable {
    pub fn new(bonds: &[Bond]) -> BondTable {
        let mut fibres = Vec::new();
        let hot = bonds
            .iter()
            .map(|b| {
                let (section, pts) = SectionConsts::of(&b.section);
                let pts_at = fibres.len() as u32;
                fibres.extend_from_slice(pts);
                HotBond {
                    a: b.a,
                    b: b.b,
                    pts_at,
                    pts_len: pts.len() as u32,
                    p_a: b.p_a,
                    p_b: b.p_b,
                    n_a: b.n_a,
                    e1_a: b.e1_a,
                    e2_a: b.e2_a,
                    q_rel0_inv: b.q_rel0.inverse(),
                    section,
                    strength: b.strength,
                    kn_lin: b.kn_lin,
                    ks_lin: b.ks_lin,
                    release_m: 0.05 * b.length_m,
                    rigid: b.rigid,
                }
            })
            .collect::<Vec<_>>();
        // Radius bounding every vertex of a polygon section (the lanes' fibre bound).
        let r_bound = |h: &HotBond| {
            let pts = &fibres[h.pts_at as usize..(h.pts_at + h.pts_len) as usize];
            pts.iter()
                .map(|p| (p[0] * p[0] + p[1] * p[1]).sqrt())
                .fold(0.0, f64::max)
                * (1.0 + 1e-12)
        };
        let soa = lanes::BondSoa::new(&hot, r_bound);
        BondTable { hot, fibres, soa }
    }

    pub(crate) fn pts(&self, h: &HotBond) -> &[[f64; 2]] {
        &self.fibres[h.pts_at as usize..(h.pts_at + h.pts_len) as usize]
    }

    /// Bond contact point (midpoint of the two glued points), as in [`BondTable::eval`].
    pub fn point(&self, k: usize, ba: &Body, bb: &Body, ra: &DMat3, rb: &DMat3) -> DVec3 {
        self.kinematics(&self.hot[k], ba, bb, ra, rb).2
    }

    /// Evaluate bond `k` (pure: reads the bodies, updates only its own state). `ra`, `rb` are
    /// the rotation matrices of the two blocks.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub fn eval(
        &self,
        k: usize,
        intact: bool,
        st: &mut BondHist,
        ba: &Body,
        bb: &Body,
        ra: &DMat3,
        rb: &DMat3,
        mu: f64,
    ) -> (BondForces, BondFlags, [f64; 2]) {
        let b = &self.hot[k];
        let ra = *ra;
        let (kin, th, point) = self.kinematics(b, ba, bb, &ra, rb);
        let c = PbConsts::of(&b.section, &b.strength);
        let l = bond_local(
            (),
            intact,
            &kin,
            &c,
            *st,
            [b.kn_lin, b.ks_lin, mu],
            [b.n_a.into(), b.e1_a.into(), b.e2_a.into()],
        );
        let mut flags = BondFlags::default();
        let mut stress = [0.0; 2];
        if intact {
            let e = &l.pb;
            let bend = bending_stress(b.section.disc, e.disc_bend, e.k, self.pts(b));
            let sigma = e.sigma_n + b.strength.beta * bend;
            flags.brk = failure(sigma, e.tau, e.tau_c, b.strength.tensile_pa);
            stress = [sigma, e.tau];
        } else {
            flags.release = released(kin.delta_n, kin.delta_s, th, b.release_m);
        }
        *st = BondHist {
            fs: [l.fs.x, l.fs.y],
            dp: kin.delta_s,
        };
        let fw = ra * DVec3::from(l.f_loc);
        let mw = ra * DVec3::from(l.m_loc);
        let out = BondForces {
            ta: -(point - ba.x).cross(fw) - mw,
            fb: fw,
            tb: (point - bb.x).cross(fw) + mw,
            energy: l.energy,
        };
        (out, flags, stress)
    }
}

/// A broken bond leaves its glued frame (and is handed to the contact detection) once the
/// opening, the slip or the relative rotation exceeds its limits.
#[inline]
pub(crate) fn released(dn: f64, ds: [f64; 2], th: DVec3, lim: f64) -> bool {
    dn > lim || (ds[0] * ds[0] + ds[1] * ds[1]).sqrt() > lim || th.length() > 0.05
}

/// What the law gives for one bond (or four lanes) in A's frame.
#[derive(Clone, Copy)]
pub(crate) struct BondLocal<L: Lane> {
    /// The parallel bond's forces and stresses (used only where the bond is intact).
    pub pb: PbElastic<L>,
    /// The linear part's new shear force (components along e1, e2 and a zero third).
    pub fs: Vec3<L>,
    /// Force on B (n, e1, e2 frame expressed in A's axes).
    pub f_loc: Vec3<L>,
    /// Moment on B.
    pub m_loc: Vec3<L>,
    /// Stored energy (J).
    pub energy: L,
}

/// The bond law in A's frame, written once for the scalar path ([`BondTable::eval`]) and the
/// AVX2 lanes (`lanes::avx`): the parallel bond where `intact`, plus the linear part present
/// bonded or not (compression along n, Coulomb-capped shear from the history `hist`).
/// `lin` is `[kn, ks, mu]` of the linear part, `frame` the bond's `[n, e1, e2]`.
#[inline(always)]
pub(crate) fn bond_local<L: Lane>(
    t: L::Token,
    intact: L::Mask,
    kin: &BondKinematics<L>,
    c: &PbConsts<L>,
    hist: BondHist<L>,
    lin: [L; 3],
    frame: [Vec3<L>; 3],
) -> BondLocal<L> {
    let [n, e1, e2] = frame;
    let zero = L::splat(t, 0.0);
    let zv = Vec3::zero(t);
    let pb = parallel_bond_elastic(t, kin, c);
    let fpb = n
        .scale(-pb.f_n)
        .add(e1.scale(pb.f_s[0]))
        .add(e2.scale(pb.f_s[1]));
    let mpb = n
        .scale(pb.m_t)
        .add(e1.scale(pb.m_b[0]))
        .add(e2.scale(pb.m_b[1]));
    let f_loc = Vec3::select(intact, zv.add(fpb), zv);
    let m_loc = Vec3::select(intact, zv.add(mpb), zv);
    let energy = L::select(intact, zero + pb.energy, zero);
    let dus = Vec3 {
        x: kin.delta_s[0] - hist.dp[0],
        y: kin.delta_s[1] - hist.dp[1],
        z: zero,
    };
    let fs_prev = Vec3 {
        x: hist.fs[0],
        y: hist.fs[1],
        z: zero,
    };
    let o = linear_contact_lanes(t, -kin.delta_n, dus, fs_prev, lin[0], lin[1], lin[2]);
    let f_loc = Vec3::select(o.f_n.gt(zero), f_loc.add(n.scale(o.f_n)), f_loc);
    let f_loc = f_loc.add(e1.scale(o.f_s.x).add(e2.scale(o.f_s.y)));
    BondLocal {
        pb,
        fs: o.f_s,
        f_loc,
        m_loc,
        energy: energy + o.energy_j,
    }
}

impl BondTable {
    /// Normal and shear stress of intact bond `k` in the current poses (Pa), as
    /// [`BondTable::eval`] computes them for its failure test (pure).
    pub fn stress(&self, k: usize, ba: &Body, bb: &Body, ra: &DMat3, rb: &DMat3) -> [f64; 2] {
        let b = &self.hot[k];
        let (kin, _, _) = self.kinematics(b, ba, bb, ra, rb);
        let o = parallel_bond_consts(&kin, &b.section, self.pts(b), &b.strength);
        [o.sigma_pa, o.tau_pa]
    }

    /// Relative kinematics of bond `b` in A's frame, the rotation vector of B relative to A
    /// (from the glued orientation) and the bond point (midpoint of the two glued points).
    #[inline]
    fn kinematics(
        &self,
        b: &HotBond,
        ba: &Body,
        bb: &Body,
        ra: &DMat3,
        rb: &DMat3,
    ) -> (BondKinematics, DVec3, DVec3) {
        let pa = ba.x + *ra * b.p_a;
        let pb = bb.x + *rb * b.p_b;
        let d = ra.transpose() * (pb - pa);
        let th = rot_log(ba.q.inverse() * bb.q * b.q_rel0_inv);
        let kin = BondKinematics {
            delta_n: d.dot(b.n_a),
            delta_s: [d.dot(b.e1_a), d.dot(b.e2_a)],
            theta_t: th.dot(b.n_a),
            theta_b: [th.dot(b.e1_a), th.dot(b.e2_a)],
        };
        (kin, th, 0.5 * (pa + pb))
    }
}

/// Force and torque of one bond on its two blocks, and its stored energy.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct BondForces {
    pub ta: DVec3,
    pub fb: DVec3,
    pub tb: DVec3,
    pub energy: f64,
}

/// What the step applies after the force loop: a failure, or a broken bond leaving its glued
/// frame (handed to the contact detection).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct BondFlags {
    pub brk: Option<BreakMode>,
    pub release: bool,
}
