//! Lab import: several files, each with a different problem; the good ones still come in.

use std::collections::BTreeMap;

use grainbreak_stats::lab::{import_lab_curves, lab_strengths_pa, read_peak_table, PeakRule};

#[test]
fn per_file_errors_do_not_stop_the_rest() {
    let dir = tempfile::tempdir().unwrap();
    let w = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    // Single test, kN and mm: asperity drop at 0.04 kN, split from 0.08 kN.
    let good = w(
        "g1.csv",
        "displacement_mm,force_kn\n0,0\n0.01,0.02\n0.02,0.04\n0.03,0.034\n0.04,0.05\n0.05,0.08\n0.06,0.005\n",
    );
    // Long format: g2 splits, g3 never drops (stopped early).
    let long = w(
        "long.csv",
        "test_id,disp_um,force_n\ng2,0,0\ng3,0,0\ng2,10,30\ng3,10,5\ng2,20,2\ng3,20,10\ng2,30,4\ng3,30,15\n",
    );
    let no_force = w("nof.csv", "displacement_mm,time_s\n0,0\n1,1\n");
    let bad_cell = w("bad.csv", "displacement_mm,force_n\n0,0\n1,abc\n2,0\n");
    let missing = dir.path().join("absent.csv");
    let out = import_lab_curves(
        &[good, long, no_force, bad_cell, missing],
        PeakRule::default(),
    );

    let ids: Vec<&str> = out.tests.iter().map(|t| t.curve.test_id.as_str()).collect();
    assert_eq!(ids, vec!["g1", "g2"]);
    let g1 = &out.tests[0];
    assert_eq!(g1.peak.index, 5);
    assert!((g1.peak.force - 80.0).abs() < 1e-9); // 0.08 kN in N
    assert!((g1.curve.displacement_m[5] - 0.05e-3).abs() < 1e-15);
    let g2 = &out.tests[1];
    assert_eq!((g2.peak.index, g2.peak.force), (1, 30.0));
    assert!((g2.curve.displacement_m[1] - 10e-6).abs() < 1e-18);

    assert_eq!(out.issues.len(), 4, "{:#?}", out.issues);
    let msg = |i: usize| out.issues[i].message.clone();
    assert_eq!(out.issues[0].test_id.as_deref(), Some("g3"));
    assert!(msg(0).contains("no splitting peak"), "{}", msg(0));
    assert!(msg(1).contains("force_n"), "{}", msg(1));
    assert!(
        msg(2).contains("line 3") && msg(2).contains("abc"),
        "{}",
        msg(2)
    );
    assert!(out.issues[3].source.ends_with("absent.csv"));

    // Diameters from a peak table, joined by test id; g2 has none.
    let table = w("d.csv", "test,d_mm,force_n\ng1,1.6,80\n");
    let recs = read_peak_table(&table).unwrap();
    assert_eq!(recs.len(), 1);
    assert!((recs[0].d_m - 1.6e-3).abs() < 1e-15);
    let d: BTreeMap<String, f64> = recs.iter().map(|r| (r.test_id.clone(), r.d_m)).collect();
    let (s, issues) = lab_strengths_pa(&out.tests, &d);
    assert_eq!(s.len(), 1);
    assert!((s[0].1 - 80.0 / (1.6e-3f64).powi(2)).abs() < 1e-3);
    assert_eq!(issues.len(), 1);

    // Peak table errors: negative force, missing diameter column.
    assert!(read_peak_table(&w("neg.csv", "d_mm,force_n\n1.5,-3\n")).is_err());
    assert!(read_peak_table(&w("nod.csv", "x,force_n\n1.5,3\n")).is_err());
}

mod peak_properties {
    use grainbreak_stats::lab::{splitting_peak, PeakRule};
    use proptest::prelude::*;

    /// A synthetic crushing curve: linear loading segments separated by asperity drops of
    /// 5-35 % of the current force, 1 % noise, then a split that unloads to <= 20 % of the
    /// peak and a low fragment tail. Returns the curve and the index of its peak.
    fn curve() -> impl Strategy<Value = (Vec<f64>, usize)> {
        (
            prop::collection::vec((5usize..30, 0.05f64..0.35, 1.0f64..3.0), 1..6),
            prop::collection::vec(-0.01f64..0.01, 400),
            0.0f64..0.2,
            50.0f64..500.0,
        )
            .prop_map(|(segments, noise, residual, scale)| {
                let mut f = vec![0.0];
                let mut level = 0.0f64;
                let mut k = 0;
                let mut next_noise = || {
                    k += 1;
                    noise[k % noise.len()]
                };
                for (len, drop, rise) in &segments {
                    let target = level + rise * scale / segments.len() as f64;
                    for i in 1..=*len {
                        let v = level + (target - level) * i as f64 / *len as f64;
                        f.push(v * (1.0 + next_noise()));
                    }
                    level = target * (1.0 - drop);
                    f.push(level);
                }
                // Final loading to the peak and the split.
                let peak = level + scale;
                for i in 1..=20 {
                    f.push((level + (peak - level) * i as f64 / 20.0) * (1.0 + 0.5 * next_noise()));
                }
                let top = f.len() - 1;
                let fmax = f.iter().cloned().fold(f64::MIN, f64::max);
                f.push(fmax * residual);
                for i in 0..10 {
                    f.push(fmax * residual * (1.0 + 0.1 * (i % 3) as f64));
                }
                let idx = f[..=top].iter().position(|&v| v == fmax).unwrap();
                (f, idx)
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]
        #[test]
        fn finds_the_split_not_the_asperities((f, idx) in curve()) {
            let p = splitting_peak(&f, PeakRule::default()).unwrap();
            prop_assert_eq!(p.index, idx);
            prop_assert_eq!(p.force, f[idx]);
            prop_assert!(p.drop_index > idx);
        }
    }
}
