//! AVX2 building blocks of the lane kernels (`bonds::lanes`, `motion::integrate_lanes`): four
//! f64 lanes with glam's operations written out term for term (no fused multiply-add, the
//! same association of every sum), so that a lane computes bit for bit what glam's scalar code
//! computes. Every function requires AVX2 (callers check it at run time).

use crate::cpu::Avx2;
use crate::law::lane::{Lane, Vec3};
use core::arch::x86_64::*;
use glam::DVec3;

pub(crate) type F = __m256d;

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
pub(crate) struct V {
    pub x: F,
    pub y: F,
    pub z: F,
}

#[inline]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn add(a: F, b: F) -> F {
    _mm256_add_pd(a, b)
}
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn sub(a: F, b: F) -> F {
    _mm256_sub_pd(a, b)
}
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn mul(a: F, b: F) -> F {
    _mm256_mul_pd(a, b)
}
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn div(a: F, b: F) -> F {
    _mm256_div_pd(a, b)
}
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn neg(a: F) -> F {
    _mm256_xor_pd(a, _mm256_set1_pd(-0.0))
}
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn splat(x: f64) -> F {
    _mm256_set1_pd(x)
}
/// `c ? a : b` per lane (c all ones or zeros).
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn sel(c: F, a: F, b: F) -> F {
    _mm256_blendv_pd(b, a, c)
}
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn arr(a: F) -> [f64; 4] {
    let mut o = [0.0; 4];
    _mm256_storeu_pd(o.as_mut_ptr(), a);
    o
}
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn from(a: [f64; 4]) -> F {
    _mm256_loadu_pd(a.as_ptr())
}

impl V {
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn add(self, o: V) -> V {
        V {
            x: add(self.x, o.x),
            y: add(self.y, o.y),
            z: add(self.z, o.z),
        }
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn sub(self, o: V) -> V {
        V {
            x: sub(self.x, o.x),
            y: sub(self.y, o.y),
            z: sub(self.z, o.z),
        }
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn neg(self) -> V {
        V {
            x: neg(self.x),
            y: neg(self.y),
            z: neg(self.z),
        }
    }
    /// glam's `f64 * DVec3`.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn scale(self, s: F) -> V {
        V {
            x: mul(s, self.x),
            y: mul(s, self.y),
            z: mul(s, self.z),
        }
    }
    /// glam's `dot`: `(x x' + y y') + z z'`.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn dot(self, o: V) -> F {
        add(add(mul(self.x, o.x), mul(self.y, o.y)), mul(self.z, o.z))
    }
    /// glam's `cross`.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn cross(self, o: V) -> V {
        V {
            x: sub(mul(self.y, o.z), mul(o.y, self.z)),
            y: sub(mul(self.z, o.x), mul(o.z, self.x)),
            z: sub(mul(self.x, o.y), mul(o.x, self.y)),
        }
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn lanes(self) -> [DVec3; 4] {
        let (x, y, z) = (arr(self.x), arr(self.y), arr(self.z));
        per_lane!(j => DVec3::new(x[j], y[j], z[j]))
    }
}

/// glam's `DMat3 * DVec3` with columns `c`: `(c0 v.x + c1 v.y) + c2 v.z`.
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn mat_vec(c: &[V; 3], v: V) -> V {
    c[0].scale(v.x).add(c[1].scale(v.y)).add(c[2].scale(v.z))
}

/// glam's `m.transpose() * v`: component i is `column_i . v`.
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn mat_t_vec(c: &[V; 3], v: V) -> V {
    V {
        x: c[0].dot(v),
        y: c[1].dot(v),
        z: c[2].dot(v),
    }
}

/// glam's `mul_quat`, term for term.
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn qmul(a: [F; 4], b: [F; 4]) -> [F; 4] {
    let [x0, y0, z0, w0] = a;
    let [x1, y1, z1, w1] = b;
    [
        sub(add(add(mul(w0, x1), mul(x0, w1)), mul(y0, z1)), mul(z0, y1)),
        add(add(sub(mul(w0, y1), mul(x0, z1)), mul(y0, w1)), mul(z0, x1)),
        add(sub(add(mul(w0, z1), mul(x0, y1)), mul(y0, x1)), mul(z0, w1)),
        sub(sub(sub(mul(w0, w1), mul(x0, x1)), mul(y0, y1)), mul(z0, z1)),
    ]
}

/// glam's `DMat3::from_quat`, column by column.
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn from_quat(q: [F; 4]) -> [V; 3] {
    let [x, y, z, w] = q;
    let (x2, y2, z2) = (add(x, x), add(y, y), add(z, z));
    let (xx, xy, xz) = (mul(x, x2), mul(x, y2), mul(x, z2));
    let (yy, yz, zz) = (mul(y, y2), mul(y, z2), mul(z, z2));
    let (wx, wy, wz) = (mul(w, x2), mul(w, y2), mul(w, z2));
    let one = splat(1.0);
    [
        V {
            x: sub(one, add(yy, zz)),
            y: add(xy, wz),
            z: sub(xz, wy),
        },
        V {
            x: sub(xy, wz),
            y: sub(one, add(xx, zz)),
            z: add(yz, wx),
        },
        V {
            x: add(xz, wy),
            y: sub(yz, wx),
            z: sub(one, add(xx, yy)),
        },
    ]
}

impl V {
    /// glam's `DVec3 * f64` (`f_s *= s`): each component `c * s`.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn scale_r(self, s: F) -> V {
        V {
            x: mul(self.x, s),
            y: mul(self.y, s),
            z: mul(self.z, s),
        }
    }
}

impl V {
    /// glam's `DVec3 * DVec3` (componentwise).
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn mul(self, o: V) -> V {
        V {
            x: mul(self.x, o.x),
            y: mul(self.y, o.y),
            z: mul(self.z, o.z),
        }
    }
}

/// Four f64 lanes as a [`Lane`]: the type the contact laws are written over, so that the
/// AVX2 build of a law is the scalar law's own source (`law::lane`).
///
/// Soundness: every value carries an [`Avx2`] token (zero-sized), which only
/// `Avx2::detect` makes on a CPU with AVX2, so the safe operators below never run AVX
/// instructions on a CPU without them.
#[derive(Clone, Copy)]
pub(crate) struct F4(F, Avx2);

/// Four lane masks (all bits set or clear per lane), with the token as [`F4`].
#[derive(Clone, Copy)]
pub(crate) struct M4(F, Avx2);

impl F4 {
    /// Wrap four lanes.
    #[inline(always)]
    pub(crate) fn new(t: Avx2, v: F) -> F4 {
        F4(v, t)
    }
    /// The four lanes.
    #[inline(always)]
    pub(crate) fn raw(self) -> F {
        self.0
    }
}

impl M4 {
    /// Wrap a lane mask (each lane all ones or all zeros).
    #[inline(always)]
    pub(crate) fn new(t: Avx2, m: F) -> M4 {
        M4(m, t)
    }
    /// The mask.
    #[inline(always)]
    pub(crate) fn raw(self) -> F {
        self.0
    }
}

/// `impl $tr for $t` (F4 or M4) with the intrinsic `$f` (SAFETY: the token in `self`, see
/// [`F4`]).
macro_rules! lane_binop {
    ($t:ident, $tr:ident, $m:ident, $f:ident) => {
        impl core::ops::$tr for $t {
            type Output = $t;
            #[inline(always)]
            fn $m(self, o: $t) -> $t {
                // SAFETY: an F4 or M4 exists only where the CPU has AVX2 (its token).
                $t(unsafe { $f(self.0, o.0) }, self.1)
            }
        }
    };
}
lane_binop!(F4, Add, add, _mm256_add_pd);
lane_binop!(F4, Sub, sub, _mm256_sub_pd);
lane_binop!(F4, Mul, mul, _mm256_mul_pd);
lane_binop!(F4, Div, div, _mm256_div_pd);
lane_binop!(M4, BitAnd, bitand, _mm256_and_pd);
lane_binop!(M4, BitOr, bitor, _mm256_or_pd);

impl core::ops::Neg for F4 {
    type Output = F4;
    #[inline(always)]
    fn neg(self) -> F4 {
        // SAFETY: see `F4`.
        F4(
            unsafe { _mm256_xor_pd(self.0, _mm256_set1_pd(-0.0)) },
            self.1,
        )
    }
}

impl core::ops::Not for M4 {
    type Output = M4;
    #[inline(always)]
    fn not(self) -> M4 {
        // SAFETY: see `F4`.
        M4(
            unsafe { _mm256_xor_pd(self.0, _mm256_castsi256_pd(_mm256_set1_epi64x(-1))) },
            self.1,
        )
    }
}

/// `F4` comparison `$name` with the predicate `$p`.
macro_rules! f4_cmp {
    ($name:ident, $p:ident) => {
        #[inline(always)]
        fn $name(self, o: F4) -> M4 {
            // SAFETY: see `F4`.
            M4(unsafe { _mm256_cmp_pd::<$p>(self.0, o.0) }, self.1)
        }
    };
}

impl Lane for F4 {
    type Mask = M4;
    type Token = Avx2;
    #[inline(always)]
    fn splat(t: Avx2, x: f64) -> F4 {
        // SAFETY: `t` proves AVX2.
        F4(unsafe { _mm256_set1_pd(x) }, t)
    }
    #[inline(always)]
    fn abs(self) -> F4 {
        // SAFETY: see `F4`.
        F4(
            unsafe { _mm256_andnot_pd(_mm256_set1_pd(-0.0), self.0) },
            self.1,
        )
    }
    #[inline(always)]
    fn sqrt(self) -> F4 {
        // SAFETY: see `F4`.
        F4(unsafe { _mm256_sqrt_pd(self.0) }, self.1)
    }
    #[inline(always)]
    fn min(self, o: F4) -> F4 {
        // minpd gives its second operand when either is NaN: `o` for a NaN `self`, as
        // f64::min.
        // SAFETY: see `F4`.
        F4(unsafe { _mm256_min_pd(self.0, o.0) }, self.1)
    }
    f4_cmp!(ge, _CMP_GE_OQ);
    f4_cmp!(gt, _CMP_GT_OQ);
    f4_cmp!(not_lt, _CMP_NLT_UQ);
    f4_cmp!(not_le, _CMP_NLE_UQ);
    #[inline(always)]
    fn select(m: M4, a: F4, b: F4) -> F4 {
        // SAFETY: see `F4`.
        F4(unsafe { _mm256_blendv_pd(b.0, a.0, m.0) }, m.1)
    }
    #[inline(always)]
    fn any(m: M4) -> bool {
        // SAFETY: see `F4`.
        unsafe { _mm256_movemask_pd(m.0) != 0 }
    }
}

impl V {
    /// As a lane vector of the laws.
    #[inline(always)]
    pub(crate) fn lanes_of(self, t: Avx2) -> Vec3<F4> {
        Vec3 {
            x: F4::new(t, self.x),
            y: F4::new(t, self.y),
            z: F4::new(t, self.z),
        }
    }
    /// From a lane vector of the laws.
    #[inline(always)]
    pub(crate) fn of_lanes(v: Vec3<F4>) -> V {
        V {
            x: v.x.raw(),
            y: v.y.raw(),
            z: v.z.raw(),
        }
    }
}
