//! Developer driver: `cargo run --release -p grainbreak-dem --example crush_mesh -- MESH [N] [D_MM]`
//! builds the block model of a mesh scaled to D_MM (default 1.5), crushes it and prints figures.
use grainbreak_dem::geometry::pose::{pose_grain, scale_to_d_eq};
use grainbreak_dem::model::build_block_model;
use grainbreak_dem::run::Crusher;
use grainbreak_dem::Params;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mesh = grainbreak_morph::read_mesh(&args[1]).expect("mesh");
    let n: usize = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(500);
    let d_mm: f64 = args.get(3).map(|s| s.parse().unwrap()).unwrap_or(1.5);
    let mesh = scale_to_d_eq(&mesh, d_mm * 1e-3).unwrap();
    let (posed, _) = pose_grain(&mesh);
    let mut p = match std::env::var("CONFIG") {
        Ok(t) => Params::from_toml(&t).unwrap(),
        Err(_) => Params::default(),
    };
    p.n_blocks = n;
    if let Ok(s) = std::env::var("SECTION") {
        p.bond_section = match s.as_str() {
            "pfc" => grainbreak_dem::model::params::BondSection::Pfc,
            "pfc-area" => grainbreak_dem::model::params::BondSection::PfcArea,
            _ => grainbreak_dem::model::params::BondSection::Face,
        };
    }
    if let Ok(s) = std::env::var("MAX_STEPS") {
        p.max_steps = s.parse().unwrap();
    }
    let t = Instant::now();
    let model = build_block_model(&posed, &p).expect("model");
    println!(
        "model {:.2} s: {:#?}",
        t.elapsed().as_secs_f64(),
        model.report
    );
    let mut c = Crusher::new(model, p).unwrap();
    println!(
        "dt {:.3e} s (crit {:.3e}), gap {:.4} mm, near pairs {}",
        c.dt_s,
        c.dt_crit_s,
        c.gap0_m * 1e3,
        c.n_near_pairs()
    );
    println!(
        "bonded assembly: omega_max {:.4e} rad/s ({} iterations), leapfrog limit 2/omega_max {:.4e} s",
        c.lambda_bonds.sqrt(),
        c.lambda_iters,
        c.dt_bonds_crit_s
    );
    let mut lim: Vec<(f64, usize, usize)> = c
        .dt_block_s
        .iter()
        .enumerate()
        .map(|(i, d)| (d[0].min(d[1]), i, (d[1] < d[0]) as usize))
        .collect();
    lim.sort_by(|a, b| a.0.total_cmp(&b.0));
    for &(d, i, rot) in lim.iter().take(8) {
        println!(
            "dt limit {:.3e} s block {} rot {} volume ratio {:.3}",
            d,
            i,
            rot,
            c.model.blocks[i].volume_m3 * c.model.blocks.len() as f64
                / c.model.report.block_volume_m3
        );
    }
    println!("median block dt limit {:.3e}", lim[lim.len() / 2].0);
    let t = Instant::now();
    let mut last = Instant::now();
    let pool = rayon::ThreadPoolBuilder::new().build().unwrap();
    let r = pool.install(|| {
        c.run(|pr| {
            if last.elapsed().as_secs_f64() > 5.0 {
                last = Instant::now();
                eprintln!(
                    "step {} closure {:.3} % F {:.2} N peak {:.2} broken {}",
                    pr.step,
                    pr.closure_ratio * 100.0,
                    pr.force_n,
                    pr.peak_n,
                    pr.broken
                );
            }
        })
    });
    let wall = t.elapsed().as_secs_f64();
    println!(
        "stop {:?} after {} steps in {:.1} s: {:.0} steps/s, {:.2e} interaction updates/s",
        r,
        c.step_count,
        wall,
        c.step_count as f64 / wall,
        c.counters.interaction_updates as f64 / wall
    );
    println!(
        "peak {:.2} N at closure {:.4} mm; sigma_f {:.2} MPa; broken t {} s {}; rebuilds {}",
        c.monitor.peak_force_n,
        c.monitor.peak_closure_m * 1e3,
        c.monitor.peak_force_n / c.gap0_m.powi(2) / 1e6,
        c.n_tension,
        c.n_shear,
        c.counters.rebuilds
    );
    println!("{:?}", c.quasi_static());
    let out = grainbreak_dem::output::finish(&c, r.expect("crush"), wall, 1);
    println!(
        "fragments strict {:?}\nfragments loose {:?}",
        out.summary.fragments_strict, out.summary.fragments_loose
    );
    if let Ok(dir) = std::env::var("OUT_DIR") {
        grainbreak_dem::output::write_outputs(std::path::Path::new(&dir), &c, &out).unwrap();
    }
    println!(
        "pair evals/step {:.1} (exact {:.2}), platen evals/step {:.1}",
        c.counters.pair_evals as f64 / c.step_count as f64,
        c.counters.exact_pair_evals as f64 / c.step_count as f64,
        c.counters.platen_evals as f64 / c.step_count as f64
    );
}
