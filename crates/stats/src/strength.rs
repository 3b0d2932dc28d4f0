//! Crushing strength of a single grain.

use crate::error::{check_positive, Result, StatsError};

/// Jaeger (1967) characteristic tensile strength of a grain crushed between flat platens:
/// `sigma_f = F_f / d^2` (paper Eq. 2, McDowell & Bolton 1998), in Pa from N and m.
///
/// `d_m` is whichever size the study chose (caliper size in the laboratory, initial platen
/// gap in the paper's simulations, or the volume-equivalent diameter); the choice changes
/// sigma by (d_a / d_b)^2, so it must be recorded next to the result.
pub fn jaeger_strength_pa(force_n: f64, d_m: f64) -> Result<f64> {
    check_positive(&[force_n], "peak force")?;
    check_positive(&[d_m], "diameter")?;
    Ok(force_n / (d_m * d_m))
}

/// [`jaeger_strength_pa`] for paired arrays of peak forces (N) and sizes (m).
pub fn jaeger_strengths_pa(force_n: &[f64], d_m: &[f64]) -> Result<Vec<f64>> {
    if force_n.len() != d_m.len() {
        return Err(StatsError::LengthMismatch {
            what: "peak forces and diameters",
            left: force_n.len(),
            right: d_m.len(),
        });
    }
    check_positive(force_n, "peak force")?;
    check_positive(d_m, "diameter")?;
    Ok(force_n.iter().zip(d_m).map(|(f, d)| f / (d * d)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jaeger() {
        // 50 N on a 1.5 mm grain: 50 / 2.25e-6 = 22.22 MPa.
        let s = jaeger_strength_pa(50.0, 1.5e-3).unwrap();
        assert!((s - 50.0 / 2.25e-6).abs() < 1e-6);
        assert!(jaeger_strength_pa(-1.0, 1e-3).is_err());
        assert!(jaeger_strength_pa(1.0, 0.0).is_err());
        assert!(jaeger_strengths_pa(&[1.0], &[1.0, 2.0]).is_err());
        assert_eq!(
            jaeger_strengths_pa(&[4.0, 9.0], &[2.0, 3.0]).unwrap(),
            vec![1.0, 1.0]
        );
    }
}
