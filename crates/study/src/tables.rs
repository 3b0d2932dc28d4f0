//! The study tables (`particles.csv`, `fragments.csv`, `strengths.csv`, `fits.csv`,
//! `comparisons.csv`: before/after-breakage F tests), SI units
//! with the unit in every column name, written atomically.

use crate::results::{FitRecord, StudyResults};
use std::path::Path;

fn f(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.9e}")
    } else {
        String::new()
    }
}

fn write(path: &Path, header: &[&str], rows: Vec<Vec<String>>) -> Result<(), String> {
    let mut buf = Vec::new();
    {
        let mut w = csv::Writer::from_writer(&mut buf);
        w.write_record(header).map_err(|e| e.to_string())?;
        for r in rows {
            w.write_record(&r).map_err(|e| e.to_string())?;
        }
        w.flush().map_err(|e| e.to_string())?;
    }
    grainbreak_volume::atomic::write_atomic_bytes(path, &buf).map_err(|e| e.to_string())
}

/// Writes the study's CSV tables (grains, fragments, Weibull, fits) into `dir`, atomically.
pub fn write_tables(r: &StudyResults, dir: &Path) -> Result<(), String> {
    let morph_cols = [
        "volume_m3",
        "area_m2",
        "d_eq_m",
        "a_m",
        "b_m",
        "c_m",
        "ei",
        "fi",
        "si",
        "convexity",
        "fd",
        "fd_r2",
    ];
    let morph = |m: &crate::results::Morphology| {
        vec![
            f(m.volume_m3),
            f(m.area_m2),
            f(m.d_eq_m),
            f(m.a_m),
            f(m.b_m),
            f(m.c_m),
            f(m.ei),
            f(m.fi),
            f(m.si),
            f(m.convexity),
            f(m.fd),
            f(m.fd_r2),
        ]
    };
    let mut h: Vec<&str> = vec!["label"];
    h.extend(morph_cols);
    h.extend([
        "touches_border",
        "selected",
        "crushed",
        "peak_force_n",
        "d_strength_m",
        "sigma_f_pa",
        "n_blocks",
        "n_bonds",
        "n_bonds_broken",
        "n_fragments",
        "n_primary_fragments",
        "kinetic_ratio",
        "crush_wall_s",
        "error",
    ]);
    let rows = r
        .grains
        .iter()
        .map(|g| {
            let mut row = vec![g.label.to_string()];
            row.extend(morph(&g.morphology));
            row.push(g.touches_border.to_string());
            row.push(g.selected.to_string());
            row.push(g.crush.is_some().to_string());
            match &g.crush {
                Some(c) => row.extend([
                    f(c.peak_force_n),
                    f(c.d_strength_m),
                    f(c.sigma_f_pa),
                    c.n_blocks.to_string(),
                    c.n_bonds.to_string(),
                    c.n_bonds_broken.to_string(),
                    c.n_fragments.to_string(),
                    c.n_primary_fragments.to_string(),
                    f(c.kinetic_ratio),
                    f(c.wall_seconds),
                ]),
                None => row.extend(std::iter::repeat_n(String::new(), 10)),
            }
            row.push(g.error.clone().unwrap_or_default());
            row
        })
        .collect();
    write(&dir.join("particles.csv"), &h, rows)?;

    let mut h: Vec<&str> = vec!["parent_label", "fragment_id", "n_blocks"];
    h.extend(morph_cols);
    let rows = r
        .fragments
        .iter()
        .map(|x| {
            let mut row = vec![
                x.parent_label.to_string(),
                x.fragment_id.to_string(),
                x.n_blocks.to_string(),
            ];
            row.extend(morph(&x.morphology));
            row
        })
        .collect();
    write(&dir.join("fragments.csv"), &h, rows)?;

    let rows = r
        .grains
        .iter()
        .filter_map(|g| g.crush.as_ref().map(|c| (g, c)))
        .map(|(g, c)| {
            vec![
                g.label.to_string(),
                f(c.d_strength_m),
                f(g.morphology.d_eq_m),
                f(c.peak_force_n),
                f(c.sigma_f_pa),
                f(c.sigma_f_pa / 1e6),
            ]
        })
        .collect();
    write(
        &dir.join("strengths.csv"),
        &[
            "label",
            "d_m",
            "d_eq_m",
            "force_n",
            "strength_pa",
            "strength_mpa",
        ],
        rows,
    )?;

    let rows = r.fits.iter().map(fit_row).collect();
    write(
        &dir.join("fits.csv"),
        &["relation", "x", "y", "model", "params", "r2", "mse", "n"],
        rows,
    )?;

    let rows = r
        .comparisons
        .iter()
        .map(|c| {
            vec![
                c.relation.clone(),
                c.model.clone(),
                f(c.f_statistic),
                c.df_num.to_string(),
                c.df_den.to_string(),
                f(c.p_value),
                c.n_before.to_string(),
                c.n_after.to_string(),
            ]
        })
        .collect();
    write(
        &dir.join("comparisons.csv"),
        &[
            "relation",
            "model",
            "f_statistic",
            "df_num",
            "df_den",
            "p_value",
            "n_before",
            "n_after",
        ],
        rows,
    )
}

fn fit_row(x: &FitRecord) -> Vec<String> {
    vec![
        x.relation.clone(),
        x.x.clone(),
        x.y.clone(),
        x.model.clone(),
        x.params
            .iter()
            .map(|p| format!("{p:.9e}"))
            .collect::<Vec<_>>()
            .join(" "),
        f(x.r2),
        f(x.mse),
        x.n.to_string(),
    ]
}
