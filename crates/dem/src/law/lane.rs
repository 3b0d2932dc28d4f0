//! The number type the contact laws are written over, so that one source gives both the
//! scalar law (one bond: [`f64`]) and the four-lane AVX2 law (four bonds: `simd::F4`).
//!
//! Invariant: every operation is a single IEEE operation on each lane, the same one the
//! scalar code performs (no fused multiply-add: Rust never contracts `a * b + c`), and the
//! comparisons keep their ordered / unordered meaning. A law written once over [`Lane`]
//! therefore computes in every lane bit for bit what it computes on `f64`; branches become
//! [`Lane::select`] on both sides, so the scalar build evaluates both arms of a branch the
//! vector build cannot take and keeps the one the branch would have taken.

use glam::DVec3;
use std::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Not, Sub};

/// One value per lane: `f64` (one lane) or four AVX2 lanes.
pub(crate) trait Lane:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    /// One truth value per lane.
    type Mask: Copy
        + BitAnd<Output = Self::Mask>
        + BitOr<Output = Self::Mask>
        + Not<Output = Self::Mask>;
    /// What it takes to make a value: nothing for `f64`, the CPU's proof for vector lanes.
    type Token: Copy;
    /// `x` in every lane.
    fn splat(t: Self::Token, x: f64) -> Self;
    /// `|x|` (clears the sign bit).
    fn abs(self) -> Self;
    /// Correctly rounded square root.
    fn sqrt(self) -> Self;
    /// `f64::min` where `o` is not NaN: a NaN `self` gives `o` (both builds agree on that
    /// case, not on a NaN `o`, which callers never pass).
    fn min(self, o: Self) -> Self;
    /// `self >= o` (false when unordered).
    fn ge(self, o: Self) -> Self::Mask;
    /// `self > o` (false when unordered).
    fn gt(self, o: Self) -> Self::Mask;
    /// `!(self < o)` (true when unordered).
    fn not_lt(self, o: Self) -> Self::Mask;
    /// `!(self <= o)` (true when unordered).
    fn not_le(self, o: Self) -> Self::Mask;
    /// `m ? a : b` per lane.
    fn select(m: Self::Mask, a: Self, b: Self) -> Self;
    /// Some lane of `m` is true.
    fn any(m: Self::Mask) -> bool;
}

impl Lane for f64 {
    type Mask = bool;
    type Token = ();
    #[inline(always)]
    fn splat(_: (), x: f64) -> f64 {
        x
    }
    #[inline(always)]
    fn abs(self) -> f64 {
        f64::abs(self)
    }
    #[inline(always)]
    fn sqrt(self) -> f64 {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn min(self, o: f64) -> f64 {
        f64::min(self, o)
    }
    #[inline(always)]
    fn ge(self, o: f64) -> bool {
        self >= o
    }
    #[inline(always)]
    fn gt(self, o: f64) -> bool {
        self > o
    }
    #[inline(always)]
    fn not_lt(self, o: f64) -> bool {
        !(self < o)
    }
    #[inline(always)]
    fn not_le(self, o: f64) -> bool {
        !(self <= o)
    }
    #[inline(always)]
    fn select(m: bool, a: f64, b: f64) -> f64 {
        if m {
            a
        } else {
            b
        }
    }
    #[inline(always)]
    fn any(m: bool) -> bool {
        m
    }
}

/// A 3-vector of lanes with glam's `DVec3` operations written out term for term, so that
/// `Vec3<f64>` rounds exactly as `DVec3` does.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Vec3<L> {
    pub x: L,
    pub y: L,
    pub z: L,
}

impl<L: Lane> Vec3<L> {
    /// The zero vector.
    #[inline(always)]
    pub fn zero(t: L::Token) -> Vec3<L> {
        let z = L::splat(t, 0.0);
        Vec3 { x: z, y: z, z }
    }
    /// `self + o`.
    #[inline(always)]
    #[allow(clippy::should_implement_trait)]
    pub fn add(self, o: Vec3<L>) -> Vec3<L> {
        Vec3 {
            x: self.x + o.x,
            y: self.y + o.y,
            z: self.z + o.z,
        }
    }
    /// `self - o`.
    #[inline(always)]
    #[allow(clippy::should_implement_trait)]
    pub fn sub(self, o: Vec3<L>) -> Vec3<L> {
        Vec3 {
            x: self.x - o.x,
            y: self.y - o.y,
            z: self.z - o.z,
        }
    }
    /// glam's `s * v`: each component `s * c`.
    #[inline(always)]
    pub fn scale(self, s: L) -> Vec3<L> {
        Vec3 {
            x: s * self.x,
            y: s * self.y,
            z: s * self.z,
        }
    }
    /// glam's `v * s` (and `v *= s`): each component `c * s`.
    #[inline(always)]
    pub fn scale_r(self, s: L) -> Vec3<L> {
        Vec3 {
            x: self.x * s,
            y: self.y * s,
            z: self.z * s,
        }
    }
    /// glam's `dot`: `(x x' + y y') + z z'`.
    #[inline(always)]
    pub fn dot(self, o: Vec3<L>) -> L {
        self.x * o.x + self.y * o.y + self.z * o.z
    }
    /// `m ? a : b` per lane.
    #[inline(always)]
    pub fn select(m: L::Mask, a: Vec3<L>, b: Vec3<L>) -> Vec3<L> {
        Vec3 {
            x: L::select(m, a.x, b.x),
            y: L::select(m, a.y, b.y),
            z: L::select(m, a.z, b.z),
        }
    }
}

impl From<DVec3> for Vec3<f64> {
    #[inline(always)]
    fn from(v: DVec3) -> Vec3<f64> {
        Vec3 {
            x: v.x,
            y: v.y,
            z: v.z,
        }
    }
}

impl From<Vec3<f64>> for DVec3 {
    #[inline(always)]
    fn from(v: Vec3<f64>) -> DVec3 {
        DVec3::new(v.x, v.y, v.z)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `Vec3<f64>` rounds as glam does, operation by operation (values chosen so that a
    /// different association of the sums gives a different last bit).
    #[test]
    fn vec3_rounds_like_glam() {
        let a = DVec3::new(1.0, 1e16, -1e16);
        let b = DVec3::new(1.0, 1.0, 1.0 + f64::EPSILON);
        let s = 1.0 / 7.0;
        let (la, lb) = (Vec3::from(a), Vec3::from(b));
        assert_eq!(la.dot(lb).to_bits(), a.dot(b).to_bits());
        assert_eq!(DVec3::from(la.scale(s)), s * a);
        assert_eq!(DVec3::from(la.scale_r(s)), a * s);
        assert_eq!(DVec3::from(la.add(lb)), a + b);
        assert_eq!(DVec3::from(la.sub(lb)), a - b);
        let a2 = a.x * b.x + a.y * b.y;
        assert_ne!(
            (a2 + a.z * b.z).to_bits(),
            (a.x * b.x + (a.y * b.y + a.z * b.z)).to_bits(),
            "the test values must tell the two associations apart"
        );
        // Ordered and unordered comparisons on NaN.
        let nan = f64::NAN;
        assert!(!nan.ge(0.0) && !nan.gt(0.0) && nan.not_lt(0.0) && nan.not_le(0.0));
        assert_eq!(Lane::min(nan, 2.0), 2.0);
    }
}
