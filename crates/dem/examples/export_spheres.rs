//! Bench helper: `cargo run --release -p grainbreak-dem --example export_spheres -- MESH N D_MM SEED`
//! builds the block model of MESH scaled to a volume-equivalent diameter of D_MM and posed as
//! for `grainbreak crush`, and prints one sphere per Voronoi cell as CSV `x_m,y_m,z_m,r_m`:
//! the centroid of the cell's blocks and the radius of the ball of the same volume. It gives
//! the bonded-sphere peer (bench/dem/yade_crush.py) the same grain, pose, mass distribution
//! and seed points as the block model.
use grainbreak_dem::geometry::pose::{pose_grain, scale_to_d_eq};
use grainbreak_dem::model::build_block_model;
use grainbreak_dem::Params;
use std::collections::BTreeMap;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 5 {
        eprintln!("usage: export_spheres MESH N D_MM SEED");
        std::process::exit(2);
    }
    let mesh = grainbreak_morph::read_closed_mesh(&args[1]).expect("reading the mesh");
    let p = Params {
        n_blocks: args[2].parse().expect("N"),
        seed: args[4].parse().expect("SEED"),
        ..Params::default()
    };
    let d_m: f64 = args[3].parse::<f64>().expect("D_MM") * 1e-3;
    let (posed, _) = pose_grain(&scale_to_d_eq(&mesh, d_m).expect("scaling"));
    let model = build_block_model(&posed, &p).expect("block model");
    let mut cells: BTreeMap<u32, (f64, glam::DVec3)> = BTreeMap::new();
    for b in &model.blocks {
        let e = cells.entry(b.cell).or_insert((0.0, glam::DVec3::ZERO));
        e.0 += b.volume_m3;
        e.1 += b.x0_m * b.volume_m3;
    }
    println!("x_m,y_m,z_m,r_m");
    for (v, m) in cells.values() {
        let c = *m / *v;
        let r = (3.0 * v / (4.0 * std::f64::consts::PI)).cbrt();
        println!("{:.9e},{:.9e},{:.9e},{:.9e}", c.x, c.y, c.z, r);
    }
}
