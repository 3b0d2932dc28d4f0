//! The default pipeline's labels on a fixed phantom, pinned by a hash (issue 17: refactors must
//! not change outputs). A change that is meant to change the segmentation updates the pin and
//! says so in its commit; any other change of the hash is a regression.

use grainbreak_segment::pipeline::{segment, SegmentParams};
use grainbreak_volume::phantom::{generate, Packing, PhantomParams};

/// FNV-1a, 64 bit: a stable hash that needs no dependency.
fn fnv1a(bytes: impl IntoIterator<Item = u8>) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

#[test]
fn default_segmentation_of_a_fixed_phantom_is_pinned() {
    let p = PhantomParams {
        shape: [48, 96, 96],
        n_grains: 60,
        packing: Packing::Dense,
        seed: 3,
        d_min_m: 0.3e-3,
        d_max_m: 0.5e-3,
        ..PhantomParams::default()
    };
    let ph = generate(&p).unwrap();
    let (labels, summary) = segment(
        ph.grey.data(),
        p.shape,
        ph.grey.spacing_m(),
        &SegmentParams::default(),
        &|_| {},
    )
    .unwrap();
    let h = fnv1a(labels.iter().flat_map(|v| v.to_le_bytes()));
    println!("n_grains {} hash {h:#018x}", summary.n_grains);
    assert_eq!((summary.n_grains, h), (PINNED_GRAINS, PINNED_HASH));
}

// 2026-12-25: the default threshold became `surface` (was Otsu): 61 grains (was 60).
// 2026-12-25: the default markers became peak_local_max (min_distance 2) with the saddle merge
// at a ratio chosen from the volume (were h-maxima h = 1 with spam's merge): 63 grains.
const PINNED_GRAINS: u32 = 63;
const PINNED_HASH: u64 = 0xb788_bbe9_3a17_ecc9;
