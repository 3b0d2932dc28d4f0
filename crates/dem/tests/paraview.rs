//! The ParaView output read back with vtkio's XML parser (a reader independent of the writer
//! code here): the .pvd lists frames to the end of the run, every frame's arrays have one value
//! per cell, fragment ids change as the grain breaks, bond states and stresses are there.

use grainbreak_dem::geometry::pose::pose_grain;
use grainbreak_dem::model::build_block_model;
use grainbreak_dem::output::{finish, write_outputs};
use grainbreak_dem::run::Crusher;
use grainbreak_dem::Params;
use grainbreak_morph::TriMesh;
use vtkio::model::{Attribute, DataSet, IOBuffer, Piece, Vtk};

/// A 1.4 x 1.2 x 1 mm box grain (closed, outward).
fn box_grain() -> TriMesh {
    let (a, b, c) = (0.7e-3, 0.6e-3, 0.5e-3);
    let v: Vec<[f64; 3]> = (0..8)
        .map(|i| {
            [
                if i & 1 == 0 { -a } else { a },
                if i & 2 == 0 { -b } else { b },
                if i & 4 == 0 { -c } else { c },
            ]
        })
        .collect();
    let t = vec![
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6],
        [0, 1, 4],
        [1, 5, 4],
        [2, 6, 3],
        [3, 6, 7],
        [0, 4, 2],
        [2, 4, 6],
        [1, 3, 5],
        [3, 7, 5],
    ];
    TriMesh::new(v, t)
}

fn cell_array<'a>(attrs: &'a [Attribute], name: &str) -> &'a IOBuffer {
    attrs
        .iter()
        .find_map(|a| match a {
            Attribute::DataArray(d) if d.name == name => Some(&d.data),
            _ => None,
        })
        .unwrap_or_else(|| panic!("no cell array {name}"))
}

fn as_f64(b: &IOBuffer) -> Vec<f64> {
    match b {
        IOBuffer::F64(v) => v.clone(),
        IOBuffer::I32(v) => v.iter().map(|&x| x as f64).collect(),
        IOBuffer::I64(v) => v.iter().map(|&x| x as f64).collect(),
        other => panic!("unexpected buffer {:?}", other.scalar_type()),
    }
}

#[test]
fn pvd_time_series_reads_back_to_the_end_of_the_run() {
    let (posed, _) = pose_grain(&box_grain());
    let p = Params {
        n_blocks: 30,
        seed: 3,
        platen_velocity_m_s: 0.2,
        ramp_time_s: 1e-4,
        vtk_every: 500,
        max_closure_ratio: 0.4,
        ..Params::default()
    };
    let model = build_block_model(&posed, &p).unwrap();
    let n_blocks = model.blocks.len();
    let n_bonds = model.bonds.len();
    let mut c = Crusher::new(model, p).unwrap();
    let stop = c.run(|_| {}).unwrap();
    let out = finish(&c, stop, 1.0, 1);
    let dir = tempfile::tempdir().unwrap();
    write_outputs(dir.path(), &c, &out).unwrap();

    let pvd = std::fs::read_to_string(dir.path().join("crush.pvd")).unwrap();
    let files: Vec<(f64, String, String)> = pvd
        .lines()
        .filter(|l| l.starts_with("<DataSet"))
        .map(|l| {
            let attr = |k: &str| {
                let s = &l[l.find(&format!("{k}=\"")).unwrap() + k.len() + 2..];
                s[..s.find('"').unwrap()].to_string()
            };
            (
                attr("timestep").parse().unwrap(),
                attr("part"),
                attr("file"),
            )
        })
        .collect();
    assert_eq!(files.len(), 3 * c.recorder.frames.len());
    assert!(
        c.recorder.frames.len() >= 3,
        "{} frames",
        c.recorder.frames.len()
    );
    // The last frame is the last step of the run.
    assert_eq!(c.recorder.frames.last().unwrap().step, c.step_count);
    let mut n_frag = Vec::new();
    for (t, part, file) in &files {
        let v = Vtk::import(dir.path().join(file)).unwrap();
        match (part.as_str(), v.data) {
            ("0", DataSet::UnstructuredGrid { pieces, .. }) => {
                let Piece::Inline(p) = &pieces[0] else {
                    panic!()
                };
                let n = p.cells.types.len();
                let frag = as_f64(cell_array(&p.data.cell, "fragment_id"));
                let blk = as_f64(cell_array(&p.data.cell, "block_id"));
                assert_eq!(frag.len(), n);
                assert_eq!(
                    blk.iter().fold(0.0f64, |a, &b| a.max(b)) as usize + 1,
                    n_blocks
                );
                let mut f = frag.clone();
                f.sort_by(f64::total_cmp);
                f.dedup();
                n_frag.push((*t, f.len()));
            }
            ("1", DataSet::PolyData { pieces, .. }) => {
                let Piece::Inline(p) = &pieces[0] else {
                    panic!()
                };
                let state = as_f64(cell_array(&p.data.cell, "state"));
                let sigma = as_f64(cell_array(&p.data.cell, "sigma_pa"));
                assert_eq!(state.len(), n_bonds);
                assert_eq!(sigma.len(), n_bonds);
                // Broken bonds carry no stress.
                for (s, g) in state.iter().zip(&sigma) {
                    if *s > 0.0 {
                        assert_eq!(*g, 0.0);
                    }
                }
            }
            ("2", DataSet::PolyData { pieces, .. }) => {
                let Piece::Inline(p) = &pieces[0] else {
                    panic!()
                };
                assert_eq!(as_f64(cell_array(&p.data.cell, "force_n")).len(), 2);
            }
            (part, _) => panic!("part {part}: wrong dataset type"),
        }
    }
    // One fragment at the start, several at the end of the run.
    assert_eq!(n_frag.first().unwrap().1, 1);
    assert!(n_frag.last().unwrap().1 >= 2, "{n_frag:?}");
    // The after files agree with fragments.csv's numbering.
    let v = Vtk::import(dir.path().join("blocks_after.vtu")).unwrap();
    let DataSet::UnstructuredGrid { pieces, .. } = v.data else {
        panic!()
    };
    let Piece::Inline(p) = &pieces[0] else {
        panic!()
    };
    let frag = as_f64(cell_array(&p.data.cell, "fragment_id"));
    let blk = as_f64(cell_array(&p.data.cell, "block_id"));
    for (f, b) in frag.iter().zip(&blk) {
        assert_eq!(*f as usize, out.block_fragment[*b as usize]);
    }
}
