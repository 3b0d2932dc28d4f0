//! `grainbreak-stats`: the statistics of single-grain crushing (paper sections 2.3-2.4
//! and 4): Jaeger strength, survival probability, Weibull fits with confidence intervals,
//! regressions with R^2 and MSE on the original scale, histograms, and import of laboratory
//! force-displacement curves with detection of the catastrophic splitting peak.
//!
//! Plain functions of plain data (slices in, vectors and small structs out), each
//! documented with its reference. Units: whatever the caller passes, except where a name
//! says otherwise (`_pa`, `_n`, `_m`); [`units`] holds the column-name unit rule.

#![warn(missing_docs)]

pub mod error;
pub mod histogram;
pub mod lab;
pub mod regression;
pub mod strength;
pub mod survival;
pub mod table;
pub mod units;
pub mod weibull;

pub use error::{Result, StatsError};
pub use histogram::{histogram, linear_edges, log_edges, Histogram};
pub use lab::{
    diameters_from, import_lab_curves, lab_strengths_pa, peak_table_from, read_curve_file,
    read_peak_table, splitting_peak, LabImport, LabIssue, LabTest, PeakRecord, PeakRule,
    SplittingPeak,
};
pub use regression::{
    compare_two_groups, fit_all, fit_model, GroupComparison, Model, RegressionFit,
};
pub use strength::{jaeger_strength_pa, jaeger_strengths_pa};
pub use survival::{linearised_points, survival_probabilities, SurvivalEstimator};
pub use table::Table;
pub use weibull::{
    mle_unbiasing_factor, size_effect, weibull_bootstrap_ci, weibull_cdf, weibull_fit,
    weibull_log_likelihood, weibull_lr_ci, weibull_lsq, weibull_mle, weibull_pdf, weibull_survival,
    weibull_survival_curve, CiMethod, SizeEffect, WeibullFit, WeibullMethod, WeibullOptions,
};
