//! Issue 6: a crush must not go unstable. On demo grain 52 (`grainbreak demo`, label 52, 80
//! blocks, seed 53, 0.2 m/s) the run stopped at step 17,500 with a kinetic energy of 0.047 J
//! against 2.3e-4 J of platen work. Stepping it showed the strain energy jumping from 4.7e-5 J
//! to 4.3 J in one step at a single unbonded pair: the narrow phase returned a depth of 9.4 mm
//! for two 80 um blocks whose separating-axis penetration was 0.6 um. The overlap polyhedron
//! was a sliver at an acute edge of the reference block, bounded on the far side mostly by that
//! block's own faces; the depth was its volume (3e-21 m^3) over the area of the *other* block's
//! faces seen along the normal (3e-19 m^2). The depth is now the volume over the projection of
//! the whole overlap (its mean thickness), which cannot exceed the penetration.
//!
//! These tests fail with the old formula: the analytic wedge (depth 500 x the penetration, or no
//! contact at all) and the two blocks of grain 52 as they were at the step before the blow-up.

use glam::{DMat3, DVec3};
use grainbreak_dem::contact::narrow::{contact_or_gap, half_space, sat_axis};
use grainbreak_dem::geometry::polyhedron::{ConvexPolyhedron, Face, FaceTag};

/// A block face pressed flat onto the reference face of a wedge next to the wedge's acute
/// edge. B = {0 <= z <= 1, z <= k y, |x| <= 1, y <= 1} (edge along x at y = z = 0, dihedral
/// atan k); A = [-1, 1] x [-1, y1] x [-1, eps], its top face parallel to B's bottom face and
/// eps into it. The overlap P = {0 <= z <= eps, z / k <= y <= y1, |x| <= 1}: volume
/// 2 (y1 eps - eps^2 / (2 k)), projection on the xy plane 2 y1, mean thickness their ratio.
/// A's top face covers only 2 (y1 - eps / k) of it, zero for y1 = eps / k: the old depth was
/// eps / (2 delta) for y1 = (1 + delta) eps / k.
#[test]
fn face_contact_at_an_acute_edge_has_the_mean_thickness_as_depth() {
    let k = 0.5;
    let eps = 1e-3;
    let b = ConvexPolyhedron::from_box(DVec3::new(-1.0, 0.0, 0.0), DVec3::ONE, FaceTag::Other)
        .clip(
            DVec3::new(0.0, -k, 1.0).normalize(),
            0.0,
            FaceTag::Other,
            1e-12,
        )
        .unwrap();
    for delta in [1e-6, 1e-3, 0.1, 1.0] {
        let y1 = (1.0 + delta) * eps / k;
        let a = ConvexPolyhedron::from_box(
            DVec3::splat(-1.0),
            DVec3::new(1.0, y1, eps),
            FaceTag::Other,
        );
        let (av, bv) = (a.vertices(), b.vertices());
        let (gap, axis) = sat_axis(&a, &av, &b, &bv);
        assert!((gap + eps).abs() < 1e-12 && (axis - DVec3::Z).length() < 1e-12);
        let c = contact_or_gap(&a, &av, &b, &bv)
            .touching()
            .expect("the blocks overlap");
        let vol = 2.0 * (y1 * eps - eps * eps / (2.0 * k));
        let depth = vol / (2.0 * y1);
        assert!((c.normal - DVec3::Z).length() < 1e-12);
        assert!((c.volume_m3 - vol).abs() < 1e-9 * vol, "{c:?}");
        assert!((c.area_m2 - 2.0 * y1).abs() < 1e-9 * y1, "{c:?}");
        assert!(
            (c.overlap_m - depth).abs() < 1e-9 * depth,
            "delta {delta}: depth {} expected {depth}",
            c.overlap_m
        );
        assert!(c.overlap_m <= eps);
    }
    // The same wedge turned and moved: the depth does not depend on the frame.
    let rot = DMat3::from_axis_angle(DVec3::new(0.3, -0.5, 0.8).normalize(), 1.1);
    let t = DVec3::new(3e-4, -2e-4, 5e-4);
    let y1 = (1.0 + 1e-6) * eps / k;
    let a =
        ConvexPolyhedron::from_box(DVec3::splat(-1.0), DVec3::new(1.0, y1, eps), FaceTag::Other)
            .transformed(rot, t);
    let bt = b.transformed(rot, t);
    let c = contact_or_gap(&a, &a.vertices(), &bt, &bt.vertices())
        .touching()
        .unwrap();
    let depth = (y1 * eps - eps * eps / (2.0 * k)) / y1;
    assert!(
        (c.overlap_m - depth).abs() < 1e-6 * depth,
        "{}",
        c.overlap_m
    );
    assert!((c.normal - rot * DVec3::Z).length() < 1e-9);
}

/// A platen contact whose block widens beyond the platen plane (a pyramid standing on its
/// apex, base inside the platen): V / cap area exceeds the penetration; the depth is capped by
/// the deepest vertex's penetration.
#[test]
fn platen_depth_never_exceeds_the_deepest_vertex() {
    let pts = [
        DVec3::new(0.0, 0.0, 0.0),
        DVec3::new(-1.0, -1.0, 1.0),
        DVec3::new(1.0, -1.0, 1.0),
        DVec3::new(1.0, 1.0, 1.0),
        DVec3::new(-1.0, 1.0, 1.0),
    ];
    let pyramid = ConvexPolyhedron::from_faces(
        &pts,
        &[
            vec![1, 2, 3, 4],
            vec![0, 2, 1],
            vec![0, 3, 2],
            vec![0, 4, 3],
            vec![0, 1, 4],
        ],
    );
    assert!((pyramid.mass_props().volume_m3 - 4.0 / 3.0).abs() < 1e-12);
    // Shallow: the cap is the largest section, V / cap = h / 3 (unchanged).
    let c = half_space(&pyramid, -DVec3::Z, -0.01).unwrap();
    let h: f64 = 0.01;
    let vol = 4.0 / 3.0 * h.powi(3);
    assert!((c.overlap_m - vol / (4.0 * h * h)).abs() < 1e-9 * h);
    // Deep from the base side: sections grow from 4 d^2 at z = d to 4 at z = 1.
    let d: f64 = 0.1;
    let c = half_space(&pyramid, DVec3::Z, d).unwrap();
    let mean = 4.0 / 3.0 * (1.0 - d.powi(3)) / (4.0 * d * d);
    assert!(mean > 1.0 - d);
    assert!((c.overlap_m - (1.0 - d)).abs() < 1e-12, "{}", c.overlap_m);
}

/// Faces of a block: outward normal, plane offset and vertex loop of each.
type Faces = [([f64; 3], f64, &'static [[f64; 3]])];

fn build(faces: &Faces) -> ConvexPolyhedron {
    ConvexPolyhedron {
        faces: faces
            .iter()
            .map(|(n, d, v)| Face {
                verts: v.iter().map(|x| DVec3::from_array(*x)).collect(),
                normal: DVec3::from_array(*n),
                offset: *d,
                tag: FaceTag::Other,
            })
            .collect(),
    }
}

/// Blocks 129 and 131 of demo grain 52 (world frame) at step 17,462, the step before the
/// blow-up, written out by stepping the crusher (all digits, so the clipping sees exactly the
/// same numbers). The old depth was 9.43e-3 m (energy 0.5 kn d^2 = 4.3 J).
#[test]
fn grain_52_pair_before_the_blow_up() {
    let (a, b) = (build(BLOCK_A), build(BLOCK_B));
    let (av, bv) = (a.vertices(), b.vertices());
    let (gap, _) = sat_axis(&a, &av, &b, &bv);
    assert!((gap + 6.221e-7).abs() < 1e-10, "{gap}");
    let c = contact_or_gap(&a, &av, &b, &bv)
        .touching()
        .expect("the blocks overlap");
    // Mean thickness of the overlap sliver: its volume over its projection, at most the
    // penetration.
    assert!((c.volume_m3 - 3.0324e-21).abs() < 1e-24, "{c:?}");
    assert!(c.overlap_m <= -gap, "{c:?}");
    assert!(
        (c.overlap_m - c.volume_m3 / c.area_m2).abs() < 1e-12 * c.overlap_m,
        "{c:?}"
    );
    assert!(c.overlap_m > 5e-8 && c.overlap_m < 2e-7, "{c:?}");
}

/// The same pair as the only two blocks of a crusher, unbonded, at rest, platens off. Pushing
/// the blocks apart along a fixed normal, a linear spring on any depth d <= h (h the extent of
/// the overlap along n, shrinking at most as fast as they separate, h <= the separating-axis
/// penetration g) does at most the work kn g^2 / 2: kinetic plus stored energy must stay
/// below it at every step. Before the fix the first step found 4.3 J in the contact (the bound
/// is 2e-8 J) and threw the small block off at ~90 m/s (the grain-52 blow-up). The mean
/// thickness is not an exact potential for a sliver (the energy here rises from 4.5e-10 to
/// 6.8e-10 J as the blocks part), hence the bound and not conservation.
#[test]
fn crusher_steps_the_grain_52_pair_without_creating_energy() {
    use grainbreak_dem::model::block::Block;
    use grainbreak_dem::model::bond::linear_stiffness;
    use grainbreak_dem::model::{BlockModel, ModelReport};
    use grainbreak_dem::run::Crusher;
    use grainbreak_dem::Params;

    let p = Params::default();
    let (pa, pb) = (build(BLOCK_A), build(BLOCK_B));
    let gap = sat_axis(&pa, &pa.vertices(), &pb, &pb.vertices()).0;
    let blocks = vec![
        Block::from_world(&pa, p.density_kg_m3, 0),
        Block::from_world(&pb, p.density_kg_m3, 1),
    ];
    let (kn, _) = linear_stiffness(&blocks[0], &blocks[1], &p);
    let bound = 0.5 * kn * gap * gap;
    let model = BlockModel {
        blocks,
        bonds: Vec::new(),
        report: ModelReport::default(),
    };
    let mut c = Crusher::new(model, p).unwrap();
    c.platens_enabled = false;
    // No bonds and no platens: step at half the platen-based bound, fixed.
    c.dt_s = 0.5 * c.dt_crit_s;
    assert_eq!(c.n_near_pairs(), 1);
    c.step().unwrap();
    let e0 = c.strain_j;
    assert!(
        e0 > 0.0 && e0 <= bound,
        "contact energy {e0} J, bound {bound} J"
    );
    for _ in 0..2000 {
        c.step().unwrap();
        let e = c.strain_j + c.kinetic_j();
        assert!(
            e <= bound,
            "step {}: energy {e} J from {e0} J, bound {bound} J",
            c.step_count
        );
    }
    // The contact pushed the blocks apart: they fly off with what it gave them (no force, so
    // no local damping), and it no longer stores energy.
    assert!(c.strain_j == 0.0 && c.kinetic_j() > 0.0);
}

/// Block A (world frame, m): per face its outward normal, offset and vertex loop.
const BLOCK_A: &Faces = &[
    (
        [
            -0.7015005329496952,
            0.25614807653884325,
            -0.6650452354214295,
        ],
        -4.3749196652994324e-4,
        &[
            [
                0.000215881270770913,
                -0.0002608442863896325,
                0.0003296563393263195,
            ],
            [
                0.00024424234014467,
                -0.00014629826023115892,
                0.0003438590408748266,
            ],
            [
                0.00026787064354026965,
                -0.00013666433775167417,
                0.0003226461128502747,
            ],
        ],
    ),
    (
        [
            -0.7293897277471744,
            -0.6026370753216527,
            -0.32375790415782557,
        ],
        -7.390183390800975e-5,
        &[
            [
                0.0002011428504945065,
                -0.00031714024088279943,
                0.00036542975680455225,
            ],
            [
                0.00020457879467396963,
                -0.00030558169726996787,
                0.0003361741025462691,
            ],
            [
                0.0002304942268889566,
                -0.0003513531493315803,
                0.00036298773039723195,
            ],
        ],
    ),
    (
        [
            0.31965701870265173,
            0.9475305197075353,
            0.002303175395065798,
        ],
        -2.4438863592973485e-5,
        &[
            [
                0.00036858862958951755,
                -0.00015106419772881524,
                0.00038083583638946815,
            ],
            [
                0.0002926594341864443,
                -0.00012533206566371576,
                0.00033278034134280685,
            ],
            [
                0.0002901115098828687,
                -0.00012459235135848877,
                0.00038208618532563934,
            ],
        ],
    ),
    (
        [
            -0.9700021761568427,
            0.24241802703096005,
            -0.018146030458658036,
        ],
        -2.7862061368246876e-4,
        &[
            [
                0.00024386754538388854,
                -0.00014510082532220446,
                0.0003798906976708708,
            ],
            [
                0.00024424234014467,
                -0.00014629826023115892,
                0.0003438590408748266,
            ],
            [
                0.00021588127077091306,
                -0.00026084428638963237,
                0.00032965633932631943,
            ],
            [
                0.00020457879467396963,
                -0.0003055816972699678,
                0.0003361741025462691,
            ],
            [
                0.00020114285049450647,
                -0.0003171402408827994,
                0.00036542975680455225,
            ],
        ],
    ),
    (
        [
            -0.40379053312435986,
            0.9141976380266981,
            -0.034581555568708844,
        ],
        -2.44259449219114e-4,
        &[
            [
                0.00024424234014467,
                -0.00014629826023115892,
                0.0003438590408748266,
            ],
            [
                0.00024386754538388854,
                -0.00014510082532220443,
                0.00037989069767087086,
            ],
            [
                0.00029011150988286863,
                -0.00012459235135848875,
                0.00038208618532563934,
            ],
            [
                0.00029265943418644436,
                -0.00012533206566371576,
                0.0003327803413428068,
            ],
            [
                0.00026787064354026965,
                -0.00013666433775167417,
                0.0003226461128502747,
            ],
        ],
    ),
    (
        [
            0.45953242927835314,
            -0.2406515944360898,
            -0.8549366973857787,
        ],
        -1.1985826380366444e-4,
        &[
            [
                0.00020457879467396963,
                -0.00030558169726996787,
                0.0003361741025462691,
            ],
            [
                0.000215881270770913,
                -0.0002608442863896325,
                0.0003296563393263195,
            ],
            [
                0.00026787064354026965,
                -0.00013666433775167417,
                0.0003226461128502747,
            ],
            [
                0.00029265943418644436,
                -0.00012533206566371576,
                0.0003327803413428068,
            ],
            [
                0.00036858862958951766,
                -0.00015106419772881527,
                0.0003808358363894682,
            ],
            [
                0.0002304942268889566,
                -0.0003513531493315803,
                0.00036298773039723195,
            ],
        ],
    ),
    (
        [
            -0.011422601989262315,
            -0.08093798023300078,
            0.9966536848472476,
        ],
        3.8757802949556725e-4,
        &[
            [
                0.0002011428504945065,
                -0.00031714024088279943,
                0.00036542975680455225,
            ],
            [
                0.0002304942268889566,
                -0.0003513531493315803,
                0.00036298773039723195,
            ],
            [
                0.00036858862958951755,
                -0.00015106419772881524,
                0.00038083583638946815,
            ],
            [
                0.0002901115098828687,
                -0.00012459235135848877,
                0.00038208618532563934,
            ],
            [
                0.00024386754538388854,
                -0.00014510082532220446,
                0.0003798906976708708,
            ],
        ],
    ),
];
/// Block B (world frame, m): per face its outward normal, offset and vertex loop.
const BLOCK_B: &Faces = &[
    (
        [
            0.8365163286629178,
            0.5461598355912716,
            -0.044157285550961295,
        ],
        4.2007926699759923e-4,
        &[
            [
                0.0006472621136150731,
                -0.0001986040135623525,
                0.0002920588168042458,
            ],
            [
                0.0005678501655249137,
                -8.645445078768662e-5,
                0.00017480060137951646,
            ],
            [
                0.0005103893695790528,
                1.495681748633329e-5,
                0.00034056866093364665,
            ],
            [
                0.0005397487048743193,
                -2.486347206364003e-5,
                0.00040423472519217617,
            ],
        ],
    ),
    (
        [
            -0.0941342375190602,
            -0.7505383935784237,
            -0.6540878114530376,
        ],
        -1.0290170054186747e-4,
        &[
            [
                0.0005678501655249136,
                -8.645445078768658e-5,
                0.0001748006013795165,
            ],
            [
                0.0006472621136150731,
                -0.00019860401356235253,
                0.00029205881680424586,
            ],
            [
                0.0005598677955037609,
                -0.00021517215575436976,
                0.0003236475789895288,
            ],
            [
                0.0004152912899113264,
                -0.0001663281490738445,
                0.00028840811604705774,
            ],
        ],
    ),
    (
        [
            -0.3180319553838414,
            -0.9480348942282484,
            -0.009247414793547605,
        ],
        2.294195875111285e-5,
        &[
            [
                0.0004152912899113264,
                -0.0001663281490738445,
                0.00028840811604705774,
            ],
            [
                0.0005598677955037609,
                -0.00021517215575436982,
                0.0003236475789895288,
            ],
            [
                0.0003966390476297533,
                -0.00016130266848659344,
                0.0004146788797350736,
            ],
            [
                0.00036077713703596217,
                -0.00014885632834197898,
                0.0003720365606234003,
            ],
        ],
    ),
    (
        [-0.5217525859409652, 0.5941237386153497, 0.6122019456663266],
        -4.8913976235327885e-5,
        &[
            [
                0.00036077713703596217,
                -0.00014885632834197898,
                0.0003720365606234003,
            ],
            [
                0.00039663904762975323,
                -0.00016130266848659344,
                0.00041467887973507366,
            ],
            [
                0.0005397487048743193,
                -2.4863472063640127e-5,
                0.0004042347251921761,
            ],
            [
                0.0005103893695790529,
                1.4956817486333208e-5,
                0.00034056866093364676,
            ],
        ],
    ),
    (
        [-0.6695838305796187, 0.5073316005895305, -0.5424685621025336],
        -5.189081948086525e-4,
        &[
            [
                0.0004152912899113264,
                -0.0001663281490738445,
                0.00028840811604705774,
            ],
            [
                0.00036077713703596217,
                -0.00014885632834197898,
                0.0003720365606234003,
            ],
            [
                0.0005103893695790529,
                1.4956817486333208e-5,
                0.00034056866093364676,
            ],
            [
                0.0005678501655249136,
                -8.645445078768658e-5,
                0.0001748006013795165,
            ],
        ],
    ),
    (
        [0.37547804949002617, -0.3274636860931741, 0.8670546514732722],
        5.612992738969077e-4,
        &[
            [
                0.0003966390476297533,
                -0.00016130266848659344,
                0.0004146788797350736,
            ],
            [
                0.0005598677955037609,
                -0.00021517215575436982,
                0.0003236475789895288,
            ],
            [
                0.0006472621136150731,
                -0.00019860401356235253,
                0.00029205881680424586,
            ],
            [
                0.0005397487048743193,
                -2.486347206364003e-5,
                0.00040423472519217617,
            ],
        ],
    ),
];
