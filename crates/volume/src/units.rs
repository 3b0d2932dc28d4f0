//! Parsing of lengths with units and of shapes, as typed on the command line.

use crate::error::{Result, VolumeError};

/// The lengths grainbreak accepts as a voxel size, from the command line or a file's header:
/// 0.1 nm to 1 m. Outside, a value is a unit slip or a broken header (1e-300 m overflowed the
/// phantom's grid, 1e297 m passed into every physical number).
pub const VOXEL_SIZE_RANGE_M: std::ops::RangeInclusive<f64> = 1e-10..=1.0;

/// Parse a length into metres. Accepts a bare number (metres) or a number with a unit suffix:
/// `m`, `mm`, `um` (also `µm`, `micron`), `nm`. Examples: `20um`, `0.02mm`, `2e-5`.
pub fn parse_length_m(s: &str) -> Result<f64> {
    let (v, unit) = number_and_unit(s).ok_or_else(|| {
        VolumeError::invalid(
            "length",
            format!("`{s}` is not a length (try 20um, 0.02mm or 2e-5)"),
        )
    })?;
    let f = match unit {
        "" | "m" => 1.0,
        "mm" => 1e-3,
        "um" | "µm" | "micron" | "microns" => 1e-6,
        "nm" => 1e-9,
        u => {
            return Err(VolumeError::invalid(
                "length",
                format!("unknown length unit `{u}` in `{s}` (use m, mm, um or nm)"),
            ))
        }
    };
    let m = v * f;
    if !m.is_finite() || m <= 0.0 {
        return Err(VolumeError::invalid(
            "length",
            format!("length `{s}` must be positive and finite"),
        ));
    }
    if m > *VOXEL_SIZE_RANGE_M.end() {
        return Err(VolumeError::invalid(
            "length",
            format!(
            "length `{s}` is over 1 m: voxel sizes are given in metres or with a unit such as 20um"
        ),
        ));
    }
    // The same lower bound as a file's declared spacing: below 0.1 nm is no voxel (1e-300 m
    // passed and overflowed the phantom's grid).
    if m < *VOXEL_SIZE_RANGE_M.start() {
        return Err(VolumeError::invalid(
            "length",
            format!("length `{s}` is under 0.1 nm: give it in metres or with a unit such as 20um"),
        ));
    }
    Ok(m)
}

/// Split `12.5MPa` into (12.5, "MPa"). The unit is the trailing run of letters, so exponents
/// such as 2e-5 stay in the number.
fn number_and_unit(s: &str) -> Option<(f64, &str)> {
    let t = s.trim();
    let split = t
        .char_indices()
        .rev()
        .take_while(|(_, c)| c.is_alphabetic())
        .last()
        .map_or(t.len(), |(i, _)| i);
    let (num, unit) = t.split_at(split);
    Some((num.trim().parse().ok()?, unit.trim()))
}

/// Parse a stress into pascals: a bare number (Pa) or with `Pa`, `kPa`, `MPa`, `GPa`.
/// Examples: `51.38MPa`, `5.138e7`, `0.05 GPa`.
pub fn parse_stress_pa(s: &str) -> Result<f64> {
    let (v, unit) = number_and_unit(s).ok_or_else(|| {
        VolumeError::invalid(
            "stress",
            format!("`{s}` is not a stress (try 51.38MPa or 5.138e7)"),
        )
    })?;
    let f = match unit {
        "" | "Pa" => 1.0,
        "kPa" => 1e3,
        "MPa" => 1e6,
        "GPa" => 1e9,
        u => {
            return Err(VolumeError::invalid(
                "stress",
                format!("unknown stress unit `{u}` in `{s}` (use Pa, kPa, MPa or GPa)"),
            ))
        }
    };
    let p = v * f;
    if !(p.is_finite() && p > 0.0) {
        return Err(VolumeError::invalid(
            "stress",
            format!("stress `{s}` must be positive and finite"),
        ));
    }
    Ok(p)
}

/// Parse a voxel size: one length for isotropic voxels, or `Z,Y,X` lengths.
pub fn parse_voxel_size(s: &str) -> Result<[f64; 3]> {
    let parts: Vec<&str> = s.split(',').collect();
    match parts.len() {
        1 => {
            let v = parse_length_m(parts[0])?;
            Ok([v, v, v])
        }
        3 => Ok([
            parse_length_m(parts[0])?,
            parse_length_m(parts[1])?,
            parse_length_m(parts[2])?,
        ]),
        _ => Err(VolumeError::invalid(
            "voxel_size",
            format!("voxel size `{s}`: give one length or three as Z,Y,X"),
        )),
    }
}

/// Parse a shape `ZxYxX` (e.g. `96x256x256`).
pub fn parse_shape(s: &str) -> Result<[usize; 3]> {
    let parts: Vec<&str> = s.split(['x', 'X']).collect();
    if parts.len() != 3 {
        return Err(VolumeError::invalid(
            "shape",
            format!("shape `{s}` must be ZxYxX, e.g. 96x256x256"),
        ));
    }
    let mut out = [0usize; 3];
    for (o, p) in out.iter_mut().zip(&parts) {
        *o = p.trim().parse().map_err(|_| {
            VolumeError::invalid("shape", format!("shape `{s}`: `{p}` is not a whole number"))
        })?;
        if *o == 0 {
            return Err(VolumeError::invalid(
                "shape",
                format!("shape `{s}` has a zero dimension"),
            ));
        }
    }
    Ok(out)
}

/// Format metres as micrometres for people.
pub fn fmt_um(m: f64) -> String {
    format!("{:.4} um", m * 1e6)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stresses() {
        assert_eq!(parse_stress_pa("51.38MPa").unwrap(), 51.38e6);
        assert_eq!(parse_stress_pa("5e7").unwrap(), 5e7);
        assert_eq!(parse_stress_pa("0.05 GPa").unwrap(), 0.05e9);
        assert_eq!(parse_stress_pa("12kPa").unwrap(), 12e3);
        assert!(parse_stress_pa("12 psi")
            .unwrap_err()
            .to_string()
            .contains("psi"));
        assert!(parse_stress_pa("-3MPa").is_err());
        assert!(parse_stress_pa("MPa").is_err());
        assert!(parse_stress_pa("NaN").is_err());
    }

    #[test]
    fn lengths() {
        assert!((parse_length_m("20um").unwrap() - 20e-6).abs() < 1e-18);
        assert!((parse_length_m("0.02mm").unwrap() - 20e-6).abs() < 1e-18);
        assert!((parse_length_m("2e-5").unwrap() - 2e-5).abs() < 1e-18);
        assert!((parse_length_m("1.5 mm").unwrap() - 1.5e-3).abs() < 1e-18);
        assert!(parse_length_m("20").is_err(), "20 m is absurd for a voxel");
        assert!(parse_length_m("-1um").is_err());
        assert!(parse_length_m("nanum").is_err());
        assert!(parse_length_m("3furlong").is_err());
    }

    #[test]
    fn shapes() {
        assert_eq!(parse_shape("96x256x128").unwrap(), [96, 256, 128]);
        assert!(parse_shape("96x256").is_err());
        assert!(parse_shape("0x2x2").is_err());
        assert!(parse_shape("ax2x2").is_err());
        let v = parse_voxel_size("10um,20um,20um").unwrap();
        assert!((v[0] - 1e-5).abs() < 1e-18 && (v[2] - 2e-5).abs() < 1e-18);
    }
}
