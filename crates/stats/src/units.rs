//! Units carried by CSV column names (`strength_mpa`, `d_mm`, `force_kn`).
//!
//! Rule (used by every reader in this crate and by the CLI): the unit is the text after the
//! last `_` of the column name, case-insensitive. Only the suffixes listed in the
//! functions below are recognised; anything else means "unit not given" and values are
//! taken as they stand. This keeps the file self-describing, which matters because the
//! paper mixes N, mm and MPa.

/// What kind of quantity a column holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quantity {
    /// Stress / strength, SI unit Pa.
    Stress,
    /// Length (diameter, displacement), SI unit m.
    Length,
    /// Force, SI unit N.
    Force,
}

/// A unit recognised from a column-name suffix: its printed name and the factor that
/// converts a value in this unit to SI (`value_si = value * to_si`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Unit {
    /// Conventional spelling (`"MPa"`, `"mm"`, `"kN"`).
    pub name: &'static str,
    /// Multiply by this to get Pa, m or N.
    pub to_si: f64,
    /// The quantity the unit measures.
    pub quantity: Quantity,
}

const UNITS: &[(&str, Unit)] = &[
    (
        "pa",
        Unit {
            name: "Pa",
            to_si: 1.0,
            quantity: Quantity::Stress,
        },
    ),
    (
        "kpa",
        Unit {
            name: "kPa",
            to_si: 1e3,
            quantity: Quantity::Stress,
        },
    ),
    (
        "mpa",
        Unit {
            name: "MPa",
            to_si: 1e6,
            quantity: Quantity::Stress,
        },
    ),
    (
        "gpa",
        Unit {
            name: "GPa",
            to_si: 1e9,
            quantity: Quantity::Stress,
        },
    ),
    (
        "m",
        Unit {
            name: "m",
            to_si: 1.0,
            quantity: Quantity::Length,
        },
    ),
    (
        "cm",
        Unit {
            name: "cm",
            to_si: 1e-2,
            quantity: Quantity::Length,
        },
    ),
    (
        "mm",
        Unit {
            name: "mm",
            to_si: 1e-3,
            quantity: Quantity::Length,
        },
    ),
    (
        "um",
        Unit {
            name: "um",
            to_si: 1e-6,
            quantity: Quantity::Length,
        },
    ),
    (
        "n",
        Unit {
            name: "N",
            to_si: 1.0,
            quantity: Quantity::Force,
        },
    ),
    (
        "kn",
        Unit {
            name: "kN",
            to_si: 1e3,
            quantity: Quantity::Force,
        },
    ),
];

/// The unit named by the suffix of `column` (text after the last `_`), if recognised.
/// `"strength_mpa"` -> MPa, `"d_mm"` -> mm, `"strength"` -> `None`.
pub fn unit_from_column(column: &str) -> Option<Unit> {
    let (_, suffix) = column.trim().rsplit_once('_')?;
    let suffix = suffix.to_ascii_lowercase();
    UNITS.iter().find(|(s, _)| *s == suffix).map(|(_, u)| *u)
}

/// The stem of a column name (text before the last `_`, lower case), used to recognise
/// what a column holds independently of its unit: `"Force_kN"` -> `"force"`.
pub fn column_stem(column: &str) -> String {
    let c = column.trim().to_ascii_lowercase();
    match c.rsplit_once('_') {
        Some((stem, suffix)) if UNITS.iter().any(|(s, _)| *s == suffix) => stem.to_string(),
        _ => c,
    }
}

/// Finds, among `headers`, the first column whose stem is one of `stems` and whose unit
/// measures `quantity`. Returns its index and unit.
pub fn find_quantity_column(
    headers: &[String],
    stems: &[&str],
    quantity: Quantity,
) -> Option<(usize, Unit)> {
    headers.iter().enumerate().find_map(|(i, h)| {
        let u = unit_from_column(h)?;
        (u.quantity == quantity && stems.contains(&column_stem(h).as_str())).then_some((i, u))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suffixes() {
        assert_eq!(unit_from_column("strength_mpa").unwrap().to_si, 1e6);
        assert_eq!(unit_from_column("Strength_MPa").unwrap().name, "MPa");
        assert_eq!(unit_from_column("d_mm").unwrap().quantity, Quantity::Length);
        assert_eq!(unit_from_column("force_kn").unwrap().to_si, 1e3);
        assert!(unit_from_column("strength").is_none());
        assert!(unit_from_column("strength_psi").is_none());
        assert_eq!(column_stem("Peak_Force_kN"), "peak_force");
        assert_eq!(column_stem("test_id"), "test_id");
    }

    #[test]
    fn find_column() {
        let h: Vec<String> = ["test", "d_mm", "force_kn"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let (i, u) = find_quantity_column(&h, &["force", "peak_force"], Quantity::Force).unwrap();
        assert_eq!((i, u.name), (2, "kN"));
        assert!(find_quantity_column(&h, &["d"], Quantity::Force).is_none());
    }
}
