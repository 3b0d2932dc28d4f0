//! Local (non-viscous) damping, PFC/YADE style: every force and moment component is reduced by
//! `alpha |F_i|` against the sign of the matching velocity component,
//! `F_i <- F_i - alpha |F_i| sign(v_i)`. It removes the fraction alpha of the work done per
//! half cycle independently of frequency, so quasi-static loading converges without tuning a
//! viscosity; per half cycle of a free oscillator the energy falls by ((1-alpha)/(1+alpha)).

use glam::DVec3;

/// Damped force for unbalanced force `f` and velocity `v` (componentwise).
#[inline]
pub fn local_damping(f: DVec3, v: DVec3, alpha: f64) -> DVec3 {
    let s = |x: f64| {
        if x > 0.0 {
            1.0
        } else if x < 0.0 {
            -1.0
        } else {
            0.0
        }
    };
    DVec3::new(
        f.x - alpha * f.x.abs() * s(v.x),
        f.y - alpha * f.y.abs() * s(v.y),
        f.z - alpha * f.z.abs() * s(v.z),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn damping_opposes_motion() {
        let f = local_damping(DVec3::new(2.0, -2.0, 1.0), DVec3::new(1.0, 1.0, 0.0), 0.5);
        assert_eq!(f, DVec3::new(1.0, -3.0, 1.0));
    }

    /// One mass on a spring with local damping: the energy ratio per half cycle (extreme to
    /// extreme) is (1 - alpha) / (1 + alpha): falling in, the spring works at (1 - alpha) k,
    /// climbing out at (1 + alpha) k.
    #[test]
    fn spring_decay_per_half_cycle() {
        let (m, k, alpha) = (1.0, 1.0, 0.3);
        let dt = 1e-4;
        let (mut x, mut v) = (1.0f64, 0.0f64);
        let mut extrema = vec![x];
        let mut prev_v: f64 = 0.0;
        for _ in 0..200_000 {
            let f = -k * x;
            let fd = local_damping(DVec3::new(f, 0.0, 0.0), DVec3::new(v, 0.0, 0.0), alpha).x;
            v += fd / m * dt;
            x += v * dt;
            if prev_v != 0.0 && v.signum() != prev_v.signum() {
                extrema.push(x.abs());
            }
            prev_v = v;
            if extrema.len() > 4 {
                break;
            }
        }
        let r = (1.0 - alpha) / (1.0 + alpha);
        for w in extrema.windows(2) {
            let ratio = (w[1] / w[0]).powi(2);
            assert!((ratio - r).abs() < 2e-3, "ratio {ratio} vs {r}");
        }
        assert!(extrema.len() >= 4);
    }
}
