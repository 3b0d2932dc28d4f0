//! ParaView output as VTK XML (vtkio): blocks as an unstructured grid of polygon cells (.vtu),
//! bonds as lines and the platens as quads (.vtp), and a .pvd collection over time whose
//! datasets are told apart by `part` (0 blocks, 1 bonds, 2 platens), as ParaView's PVD reader
//! expects.
//!
//! Invariants: every file is written atomically; cell data arrays have one value per cell;
//! lengths in m, stresses in Pa, forces in N (ParaView shows the array names, which say so).

use crate::error::DemError;
use crate::run::{Crusher, Frame};
use glam::{DMat3, DQuat, DVec3};
use std::path::Path;
use vtkio::model::{
    Attribute, Attributes, ByteOrder, CellType, Cells, DataSet, PolyDataPiece,
    UnstructuredGridPiece, Version, VertexNumbers, Vtk,
};

fn vtk(title: &str, data: DataSet) -> Vtk {
    Vtk {
        version: Version::new_xml(1, 0),
        byte_order: ByteOrder::LittleEndian,
        title: title.into(),
        file_path: None,
        data,
    }
}

fn write_vtk(path: &Path, v: Vtk) -> Result<(), DemError> {
    let mut buf = Vec::new();
    v.write_xml(&mut buf)
        .map_err(|e| DemError::Config(format!("VTK XML for {}: {e}", path.display())))?;
    crate::output::write_atomic(path, |w| w.write_all(&buf))
}

/// Blocks in the poses `pos`/`rot`: one polygon cell per block face, with cell data
/// `block_id`, `fragment_id` and `displacement_m` (distance of the block's centroid from where
/// it started).
pub fn write_blocks_vtu(
    path: &Path,
    c: &Crusher,
    pos: &[DVec3],
    rot: &[DQuat],
    fragment: &[u32],
) -> Result<(), DemError> {
    let mut points: Vec<f64> = Vec::new();
    let (mut conn, mut offsets) = (Vec::new(), Vec::new());
    let (mut block_id, mut frag, mut disp) = (Vec::new(), Vec::new(), Vec::new());
    for (i, b) in c.model.blocks.iter().enumerate() {
        let r = DMat3::from_quat(rot[i]);
        let d = (pos[i] - b.x0_m).length();
        for f in &b.shape.faces {
            for v in &f.verts {
                let p = r * *v + pos[i];
                conn.push((points.len() / 3) as u64);
                points.extend_from_slice(&[p.x, p.y, p.z]);
            }
            offsets.push(conn.len() as u64);
            block_id.push(i as i32);
            frag.push(fragment.get(i).copied().unwrap_or(0) as i32);
            disp.push(d);
        }
    }
    let n = offsets.len();
    let piece = UnstructuredGridPiece {
        points: points.into(),
        cells: Cells {
            cell_verts: VertexNumbers::XML {
                connectivity: conn,
                offsets,
            },
            types: vec![CellType::Polygon; n],
        },
        data: Attributes {
            point: Vec::new(),
            cell: vec![
                Attribute::scalars("block_id", 1).with_data(block_id),
                Attribute::scalars("fragment_id", 1).with_data(frag),
                Attribute::scalars("displacement_m", 1).with_data(disp),
            ],
        },
    };
    write_vtk(path, vtk("grainbreak blocks", DataSet::inline(piece)))
}

/// Per-bond data of one moment: state (0 intact, 1 broken in tension, 2 broken in shear) and
/// the bond stresses of intact bonds (Pa; 0 once broken).
pub struct BondFrame<'a> {
    /// State per bond: 0 intact, 1 broken in tension, 2 broken in shear.
    pub state: &'a [u8],
    /// Normal stress of each intact bond (Pa).
    pub sigma_pa: &'a [f64],
    /// Shear stress of each intact bond (Pa).
    pub tau_pa: &'a [f64],
}

/// Bonds as lines between their blocks' centroids, with cell data `state`, `sigma_pa`,
/// `tau_pa`, `sigma_over_tensile_strength` and `area_m2` (the bond section's area).
pub fn write_bonds_vtp(
    path: &Path,
    c: &Crusher,
    pos: &[DVec3],
    bonds: &BondFrame,
) -> Result<(), DemError> {
    let nb = c.model.bonds.len();
    let mut points = Vec::with_capacity(6 * nb);
    for b in &c.model.bonds {
        for i in [b.a as usize, b.b as usize] {
            points.extend_from_slice(&[pos[i].x, pos[i].y, pos[i].z]);
        }
    }
    let ratio: Vec<f64> = c
        .model
        .bonds
        .iter()
        .zip(bonds.sigma_pa)
        .map(|(b, s)| s / b.strength.tensile_pa)
        .collect();
    let piece = PolyDataPiece {
        points: points.into(),
        lines: Some(VertexNumbers::XML {
            connectivity: (0..2 * nb as u64).collect(),
            offsets: (1..=nb as u64).map(|k| 2 * k).collect(),
        }),
        data: Attributes {
            point: Vec::new(),
            cell: vec![
                Attribute::scalars("state", 1)
                    .with_data(bonds.state.iter().map(|&s| s as i32).collect::<Vec<_>>()),
                Attribute::scalars("sigma_pa", 1).with_data(bonds.sigma_pa.to_vec()),
                Attribute::scalars("tau_pa", 1).with_data(bonds.tau_pa.to_vec()),
                Attribute::scalars("sigma_over_tensile_strength", 1).with_data(ratio),
                Attribute::scalars("area_m2", 1).with_data(
                    c.model
                        .bonds
                        .iter()
                        .map(|b| b.section.area_m2)
                        .collect::<Vec<_>>(),
                ),
            ],
        },
        ..Default::default()
    };
    write_vtk(path, vtk("grainbreak bonds", DataSet::inline(piece)))
}

/// The two platens as squares at heights `z = [bottom, top]` covering the grain's initial
/// horizontal extent with a 20 % margin, with cell data `force_n` (the platen's filtered
/// force on the grain).
pub fn write_platens_vtp(
    path: &Path,
    c: &Crusher,
    z: [f64; 2],
    force_n: [f64; 2],
) -> Result<(), DemError> {
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for b in &c.model.blocks {
        let r = DMat3::from_quat(b.q0);
        for v in &b.verts {
            let p = r * *v + b.x0_m;
            lo = lo.min(p);
            hi = hi.max(p);
        }
    }
    let m = 0.2 * (hi - lo);
    let (lo, hi) = (lo - m, hi + m);
    let mut points = Vec::new();
    for zz in z {
        for (x, y) in [(lo.x, lo.y), (hi.x, lo.y), (hi.x, hi.y), (lo.x, hi.y)] {
            points.extend_from_slice(&[x, y, zz]);
        }
    }
    let piece = PolyDataPiece {
        points: points.into(),
        polys: Some(VertexNumbers::XML {
            // Bottom platen facing up (+z), top platen facing down (-z).
            connectivity: vec![0, 1, 2, 3, 7, 6, 5, 4],
            offsets: vec![4, 8],
        }),
        data: Attributes {
            point: Vec::new(),
            cell: vec![
                Attribute::scalars("platen", 1).with_data(vec![0i32, 1]),
                Attribute::scalars("force_n", 1).with_data(force_n.to_vec()),
            ],
        },
        ..Default::default()
    };
    write_vtk(path, vtk("grainbreak platens", DataSet::inline(piece)))
}

/// The recorded frames under `dir/frames/` and `dir/crush.pvd` listing them by time.
pub fn write_time_series(dir: &Path, c: &Crusher, frames: &[Frame]) -> Result<(), DemError> {
    let fdir = dir.join("frames");
    std::fs::create_dir_all(&fdir).map_err(|e| DemError::Io {
        path: fdir.display().to_string(),
        source: e,
    })?;
    let mut pvd = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" \
         byte_order=\"LittleEndian\">\n<Collection>\n",
    );
    for fr in frames {
        let names = [
            format!("blocks_{:09}.vtu", fr.step),
            format!("bonds_{:09}.vtp", fr.step),
            format!("platens_{:09}.vtp", fr.step),
        ];
        write_blocks_vtu(&fdir.join(&names[0]), c, &fr.pos, &fr.rot, &fr.fragment)?;
        let bf = BondFrame {
            state: &fr.bond_state,
            sigma_pa: &fr.bond_sigma_pa,
            tau_pa: &fr.bond_tau_pa,
        };
        write_bonds_vtp(&fdir.join(&names[1]), c, &fr.pos, &bf)?;
        write_platens_vtp(
            &fdir.join(&names[2]),
            c,
            [fr.z_bot_m, fr.z_top_m],
            [fr.force_bottom_n, fr.force_top_n],
        )?;
        for (part, name) in names.iter().enumerate() {
            pvd.push_str(&format!(
                "<DataSet timestep=\"{:.9e}\" group=\"\" part=\"{part}\" file=\"frames/{name}\"/>\n",
                fr.time_s
            ));
        }
    }
    pvd.push_str("</Collection>\n</VTKFile>\n");
    crate::output::write_atomic(&dir.join("crush.pvd"), |w| w.write_all(pvd.as_bytes()))
}
