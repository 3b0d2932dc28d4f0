#![no_main]
//! Lab CSVs: force-displacement curves and peak tables (`calibrate --lab`, `weibull`).
use libfuzzer_sys::fuzz_target;
#[path = "common.rs"]
mod common;

fuzz_target!(|data: &[u8]| {
    if let Ok(t) = grainbreak_stats::table::Table::from_reader(data, "fuzz.csv") {
        let _ = grainbreak_stats::lab::peak_table_from(&t);
        let _ = grainbreak_stats::lab::diameters_from(&t);
    }
    let p = common::file("curve.csv", data);
    let _ = grainbreak_stats::lab::read_curve_file(&p);
    let _ = grainbreak_stats::lab::import_lab_curves(
        &[p],
        grainbreak_stats::lab::PeakRule::default(),
    );
});
