//! Summary statistics of a volume's grey values (what `grainbreak info` prints).

use crate::volume::{each, AnyVolume};
use crate::voxel::Voxel;
use rayon::prelude::*;

/// Grey-value statistics of a volume.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Summary {
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
    /// Mean.
    pub mean: f64,
    /// Standard deviation (population).
    pub std: f64,
    /// (percent, value) pairs.
    pub percentiles: Vec<(f64, f64)>,
    /// Number of NaN voxels (float volumes); excluded from the other figures.
    pub n_nan: usize,
    /// Voxels not equal to 0.
    pub n_nonzero: usize,
}

/// Percentiles use the nearest-rank rule on a 65536-bin histogram between min and max for
/// floats, and exact counts for integers up to 16 bits; both are exact to the bin width.
pub fn summarize(v: &AnyVolume, percents: &[f64]) -> Summary {
    each!(v, x => summarize_slice(x.data(), percents))
}

fn summarize_slice<T: Voxel>(d: &[T], percents: &[f64]) -> Summary {
    #[derive(Clone, Copy)]
    struct Acc {
        min: f64,
        max: f64,
        sum: f64,
        sum2: f64,
        n: usize,
        nan: usize,
        nz: usize,
    }
    let id = Acc {
        min: f64::INFINITY,
        max: f64::NEG_INFINITY,
        sum: 0.0,
        sum2: 0.0,
        n: 0,
        nan: 0,
        nz: 0,
    };
    // Fixed-size chunks reduced in order: identical sums whatever the thread count.
    let parts: Vec<Acc> = d
        .par_chunks(1 << 16)
        .map(|c| {
            let mut a = id;
            for &v in c {
                let f = v.to_f64();
                if f.is_nan() {
                    a.nan += 1;
                    continue;
                }
                a.min = a.min.min(f);
                a.max = a.max.max(f);
                a.sum += f;
                a.sum2 += f * f;
                a.n += 1;
                if f != 0.0 {
                    a.nz += 1;
                }
            }
            a
        })
        .collect();
    let a = parts.iter().fold(id, |a, b| Acc {
        min: a.min.min(b.min),
        max: a.max.max(b.max),
        sum: a.sum + b.sum,
        sum2: a.sum2 + b.sum2,
        n: a.n + b.n,
        nan: a.nan + b.nan,
        nz: a.nz + b.nz,
    });
    if a.n == 0 {
        return Summary {
            min: f64::NAN,
            max: f64::NAN,
            mean: f64::NAN,
            std: f64::NAN,
            percentiles: vec![],
            n_nan: a.nan,
            n_nonzero: 0,
        };
    }
    let mean = a.sum / a.n as f64;
    let var = (a.sum2 / a.n as f64 - mean * mean).max(0.0);
    const BINS: usize = 65536;
    let integer = matches!(T::DTYPE, crate::DType::U8 | crate::DType::U16);
    let (lo, width) = if integer {
        (0.0, 1.0)
    } else {
        (
            a.min,
            ((a.max - a.min) / (BINS - 1) as f64).max(f64::MIN_POSITIVE),
        )
    };
    let hist = d
        .par_chunks(1 << 16)
        .map(|c| {
            let mut h = vec![0u64; BINS];
            for &v in c {
                let f = v.to_f64();
                if f.is_nan() {
                    continue;
                }
                let b = (((f - lo) / width) as usize).min(BINS - 1);
                h[b] += 1;
            }
            h
        })
        .reduce(
            || vec![0u64; BINS],
            |mut x, y| {
                x.iter_mut().zip(&y).for_each(|(p, q)| *p += q);
                x
            },
        );
    let mut percentiles = Vec::new();
    for &p in percents {
        let rank = ((p / 100.0) * a.n as f64).ceil().max(1.0) as u64;
        let mut c = 0u64;
        let mut val = a.max;
        for (i, &h) in hist.iter().enumerate() {
            c += h;
            if c >= rank {
                val = if integer {
                    i as f64
                } else {
                    (lo + i as f64 * width).min(a.max)
                };
                break;
            }
        }
        percentiles.push((p, val));
    }
    Summary {
        min: a.min,
        max: a.max,
        mean,
        std: var.sqrt(),
        percentiles,
        n_nan: a.nan,
        n_nonzero: a.nz,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Volume;

    #[test]
    fn summary_of_ramp() {
        let v = Volume::<u16>::new([1, 10, 10], [1e-6; 3], (1..=100).collect()).unwrap();
        let s = summarize(&AnyVolume::U16(v), &[1.0, 50.0, 99.0, 100.0]);
        assert_eq!((s.min, s.max), (1.0, 100.0));
        assert!((s.mean - 50.5).abs() < 1e-12);
        assert_eq!(
            s.percentiles,
            vec![(1.0, 1.0), (50.0, 50.0), (99.0, 99.0), (100.0, 100.0)]
        );
    }

    #[test]
    fn nan_excluded() {
        let v = Volume::<f32>::new([1, 1, 4], [1e-6; 3], vec![1.0, f32::NAN, 3.0, 2.0]).unwrap();
        let s = summarize(&AnyVolume::F32(v), &[50.0]);
        assert_eq!(s.n_nan, 1);
        assert!((s.mean - 2.0).abs() < 1e-12);
    }
}
