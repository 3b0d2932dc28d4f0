//! Gluing small blocks to a neighbour: rigid bodies of several convex blocks.
//!
//! The surface cut leaves small convex pieces (a cell corner cut off by the surface, the halves
//! of a split cell). Each is a rigid body of its own with a tiny mass and inertia and the same
//! bond stiffness as its neighbours, so the smallest of them set the critical time step: on the
//! real grain of `shared/data/sand-grain-mesh` the smallest block's limit was 2.5x below the
//! median block's. PFC/3DEC's sliver rule removes such pieces (losing volume) or merges them;
//! merging two convex blocks into one convex block is rarely possible (their union is not
//! convex), so a small piece is *glued* instead: it stays a convex block for contact detection
//! and output, but moves with its neighbour as one rigid body (a clump of convex blocks, as a
//! YADE clump or a PFC rigid cluster). The bond between them becomes a rigid link that never
//! breaks. Mass, volume and the outer surface are unchanged; only a fracture through the glued
//! face is excluded, which a piece below half a cell could barely have produced anyway (it
//! would have been one of the "small isolated blocks" of the paper).

use crate::fragments::UnionFind;
use crate::model::block::Block;
use crate::model::bond::Bond;

/// Mark as rigid the bonds that glue small blocks to their neighbours (see module docs).
///
/// Blocks are visited from the smallest up (ties by index, so the result is deterministic). A
/// block whose rigid body is still smaller than `ratio * mean_cell_volume_m3` is glued to the
/// bonded neighbour with which it shares the largest bond face (outside its own body); every
/// other bond between two blocks of one body is rigid too (it can never deform). Returns the
/// number of glued blocks. `ratio <= 0` does nothing.
pub fn merge_small_blocks(
    blocks: &[Block],
    bonds: &mut [Bond],
    ratio: f64,
    mean_cell_volume_m3: f64,
) -> usize {
    let n = blocks.len();
    if ratio <= 0.0 || n < 2 {
        return 0;
    }
    let limit = ratio * mean_cell_volume_m3;
    let mut by_block: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (k, b) in bonds.iter().enumerate() {
        by_block[b.a as usize].push(k);
        by_block[b.b as usize].push(k);
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &j| {
        blocks[i]
            .volume_m3
            .total_cmp(&blocks[j].volume_m3)
            .then(i.cmp(&j))
    });
    let mut uf = UnionFind::new(n);
    let mut body_vol: Vec<f64> = blocks.iter().map(|b| b.volume_m3).collect();
    let mut glued = 0;
    for &i in &order {
        if blocks[i].volume_m3 >= limit {
            break;
        }
        let ri = uf.find(i);
        if body_vol[ri] >= limit {
            continue;
        }
        let best = by_block[i]
            .iter()
            .copied()
            .filter(|&k| {
                let o = if bonds[k].a as usize == i {
                    bonds[k].b
                } else {
                    bonds[k].a
                };
                uf.find(o as usize) != ri
            })
            .max_by(|&x, &y| {
                bonds[x]
                    .face_area_m2
                    .total_cmp(&bonds[y].face_area_m2)
                    .then(y.cmp(&x))
            });
        let Some(k) = best else { continue };
        let o = if bonds[k].a as usize == i {
            bonds[k].b
        } else {
            bonds[k].a
        } as usize;
        let ro = uf.find(o);
        let v = body_vol[ri] + body_vol[ro];
        uf.union(ri, ro);
        let r = uf.find(i);
        body_vol[r] = v;
        glued += 1;
    }
    for b in bonds.iter_mut() {
        if uf.find(b.a as usize) == uf.find(b.b as usize) {
            b.rigid = true;
        }
    }
    glued
}
