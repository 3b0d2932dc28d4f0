//! Histogram binning (size distributions before and after breakage, paper Fig. 11).

use serde::{Deserialize, Serialize};

use crate::error::{check_finite, Result, StatsError};

/// Counts of values per bin. Bin i is [edges[i], edges[i+1]), the last bin is closed on
/// the right (numpy.histogram's convention, so a value equal to the maximum is counted).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Histogram {
    /// Bin edges, strictly increasing, `counts.len() + 1` of them.
    pub edges: Vec<f64>,
    /// Number of values per bin.
    pub counts: Vec<u64>,
    /// Values below the first edge (not in any bin).
    pub below: u64,
    /// Values above the last edge.
    pub above: u64,
}

impl Histogram {
    /// Bin centres (arithmetic; for log edges, use the geometric mean of the edges instead).
    pub fn centres(&self) -> Vec<f64> {
        self.edges.windows(2).map(|w| 0.5 * (w[0] + w[1])).collect()
    }

    /// Fraction of the binned values in each bin (sums to 1 when any value was binned).
    pub fn fractions(&self) -> Vec<f64> {
        let total: u64 = self.counts.iter().sum();
        self.counts
            .iter()
            .map(|&c| {
                if total == 0 {
                    0.0
                } else {
                    c as f64 / total as f64
                }
            })
            .collect()
    }

    /// Probability density: fraction / bin width (integrates to 1 over the edges).
    pub fn density(&self) -> Vec<f64> {
        self.fractions()
            .iter()
            .zip(self.edges.windows(2))
            .map(|(f, w)| f / (w[1] - w[0]))
            .collect()
    }
}

/// `n_bins` equal-width bins from `min` to `max`.
pub fn linear_edges(min: f64, max: f64, n_bins: usize) -> Result<Vec<f64>> {
    check_range(min, max, n_bins)?;
    let w = (max - min) / n_bins as f64;
    let mut e: Vec<f64> = (0..=n_bins).map(|i| min + w * i as f64).collect();
    e[n_bins] = max; // exact, whatever the rounding of min + w * n
    Ok(e)
}

/// `n_bins` bins of equal width in log(value) from `min` to `max` (> 0): the usual axis
/// for grain sizes spanning decades after breakage.
pub fn log_edges(min: f64, max: f64, n_bins: usize) -> Result<Vec<f64>> {
    check_range(min, max, n_bins)?;
    if min <= 0.0 {
        return Err(StatsError::InvalidParameter {
            name: "histogram minimum",
            value: min.to_string(),
            reason: "logarithmic bins need a minimum > 0".into(),
        });
    }
    let mut e: Vec<f64> = linear_edges(min.ln(), max.ln(), n_bins)?
        .into_iter()
        .map(f64::exp)
        .collect();
    e[0] = min;
    e[n_bins] = max;
    Ok(e)
}

fn check_range(min: f64, max: f64, n_bins: usize) -> Result<()> {
    if !(min.is_finite() && max.is_finite() && min < max) || n_bins == 0 {
        return Err(StatsError::InvalidParameter {
            name: "histogram range",
            value: format!("{min}..{max}, {n_bins} bins"),
            reason: "need finite min < max and at least one bin".into(),
        });
    }
    Ok(())
}

/// Counts `values` into the bins given by `edges` (strictly increasing, >= 2 of them).
/// NaN/infinite values are an error rather than silently falling outside every bin.
pub fn histogram(values: &[f64], edges: &[f64]) -> Result<Histogram> {
    check_finite(values, "histogram value")?;
    if edges.len() < 2
        || edges.windows(2).any(|w| w[0] >= w[1])
        || !edges.iter().all(|e| e.is_finite())
    {
        return Err(StatsError::InvalidParameter {
            name: "histogram edges",
            value: format!("{} edges", edges.len()),
            reason: "need at least 2 finite, strictly increasing edges".into(),
        });
    }
    let nb = edges.len() - 1;
    let mut h = Histogram {
        edges: edges.to_vec(),
        counts: vec![0; nb],
        below: 0,
        above: 0,
    };
    for &v in values {
        if v < edges[0] {
            h.below += 1;
        } else if v > edges[nb] {
            h.above += 1;
        } else if v == edges[nb] {
            h.counts[nb - 1] += 1;
        } else {
            // Number of edges <= v, minus one, is the bin index.
            h.counts[edges.partition_point(|&e| e <= v) - 1] += 1;
        }
    }
    Ok(h)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_like_numpy() {
        // numpy.histogram([0, 0.5, 1, 1.5, 2, 2, 3], bins=[0, 1, 2]) -> [2, 4]; 3 is outside.
        let h = histogram(&[0.0, 0.5, 1.0, 1.5, 2.0, 2.0, 3.0, -1.0], &[0.0, 1.0, 2.0]).unwrap();
        assert_eq!(h.counts, vec![2, 4]);
        assert_eq!((h.below, h.above), (1, 1));
        assert_eq!(h.fractions(), vec![1.0 / 3.0, 2.0 / 3.0]);
        assert_eq!(h.centres(), vec![0.5, 1.5]);
        let d = h.density();
        assert!((d[0] + d[1] - 1.0).abs() < 1e-15);
    }

    #[test]
    fn edges() {
        assert_eq!(
            linear_edges(0.0, 1.0, 4).unwrap(),
            vec![0.0, 0.25, 0.5, 0.75, 1.0]
        );
        let e = log_edges(0.01, 10.0, 3).unwrap();
        assert!((e[1] - 0.1).abs() < 1e-15 && (e[2] - 1.0).abs() < 1e-14);
        assert!(log_edges(0.0, 1.0, 3).is_err());
        assert!(linear_edges(1.0, 1.0, 3).is_err());
        assert!(histogram(&[1.0], &[0.0, 0.0]).is_err());
        assert!(histogram(&[f64::NAN], &[0.0, 1.0]).is_err());
    }
}
