//! Synthetic micro-CT sand: the built-in demo and test data.
//!
//! Grains are angular random polytopes (some with a second lobe, so mildly non-convex) with
//! volume-equivalent diameters drawn uniformly from a range in millimetres (default the paper's
//! Fujian sand, 1.2–2.0 mm), scaled down as a whole when the requested number of grains would
//! not fit the box. A dense packing relaxes random positions and then separates every pair
//! that still overlaps by one shared plane, so most grains touch neighbours along real contact
//! faces, the hard case for segmentation. Because every grain is an exact union of convex
//! polytopes, its volume, surface area and principal dimensions are known exactly: they are the
//! ground truth in `grains.csv`.

pub mod packing;
pub mod render;
pub mod shape;
pub mod spheres;

use crate::error::{Result, VolumeError};
use crate::polytope::{scale, Solid, V3};
use crate::volume::Volume;
use rand::{Rng, SeedableRng};

/// How closely the grains of a phantom are packed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Packing {
    /// Grains pressed together: most touch neighbours along contact faces.
    Dense,
    /// Grains apart: few contacts.
    Sparse,
}

/// Everything that defines a phantom. Equal parameters give identical output.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PhantomParams {
    /// (z, y, x) voxels.
    pub shape: [usize; 3],
    /// Isotropic voxel size in metres.
    pub voxel_size_m: f64,
    /// Grains asked for (fewer when the box is full).
    pub n_grains: usize,
    /// Dense or sparse packing.
    pub packing: Packing,
    /// Seed of every random choice.
    pub seed: u64,
    /// Volume-equivalent diameter range before fitting to the box, metres.
    pub d_min_m: f64,
    /// Largest volume-equivalent diameter, m.
    pub d_max_m: f64,
    /// Fraction of grains with a second lobe (non-convex).
    pub lobe_probability: f64,
    /// Point-spread blur, sigma in voxels.
    pub blur_sigma_vox: f64,
    /// Noise standard deviation as a fraction of the grain-pore contrast.
    pub noise_sd: f64,
    /// Ring-artefact amplitude as a fraction of the contrast (0 = none).
    pub rings: f64,
    /// Supersampling per axis for partial-volume grey values.
    pub supersample: usize,
    /// Gap left between touching grains, metres (0 = touching).
    pub gap_m: f64,
    /// Grey values of pore and grain before blur and noise (u16 output).
    pub pore_grey: f64,
    /// Grey value of grain before blur and noise.
    pub grain_grey: f64,
}

impl Default for PhantomParams {
    fn default() -> Self {
        PhantomParams {
            shape: [96, 256, 256],
            voxel_size_m: 20e-6,
            n_grains: 100,
            packing: Packing::Dense,
            seed: 1,
            d_min_m: 1.2e-3,
            d_max_m: 2.0e-3,
            lobe_probability: 0.3,
            blur_sigma_vox: 1.0,
            noise_sd: 0.06,
            rings: 0.0,
            supersample: 4,
            gap_m: 0.0,
            pore_grey: 10000.0,
            grain_grey: 30000.0,
        }
    }
}

/// Exact geometry of one phantom grain (SI units; positions in (x, y, z) metres of the volume
/// frame whose origin is the corner of voxel (0, 0, 0)).
#[derive(Clone, Debug, serde::Serialize)]
pub struct GrainTruth {
    /// Label in the truth volume.
    pub label: u32,
    /// Centroid (x, y, z), m.
    pub centroid_m: V3,
    /// Exact volume, m³.
    pub volume_m3: f64,
    /// Exact surface area, m².
    pub area_m2: f64,
    /// Volume-equivalent diameter (6 V / pi)^(1/3), m.
    pub d_eq_m: f64,
    /// Extents along the principal axes of inertia, a >= b >= c.
    pub a_m: f64,
    /// Intermediate extent.
    pub b_m: f64,
    /// Smallest extent.
    pub c_m: f64,
    /// Unit principal axes (major, intermediate, minor), (x, y, z).
    pub axes: [V3; 3],
    /// Elongation index b / a.
    pub ei: f64,
    /// Flatness index c / b.
    pub fi: f64,
    /// Wadell sphericity (36 pi V²)^(1/3) / A.
    pub si: f64,
    /// Whether the grain is one convex polytope (no second lobe).
    pub convex: bool,
    /// Whether it reaches the volume's border.
    pub touches_border: bool,
    /// Voxels labelled with this grain in `labels`.
    pub n_voxels: u64,
}

/// A generated phantom: grey volume, truth labels and the exact grains behind them.
pub struct Phantom {
    /// The synthetic scan (blurred, noisy, u16).
    pub grey: Volume<u16>,
    /// Truth labels of voxel centres (0 = pore).
    pub labels: Volume<u32>,
    /// Exact geometry of each grain, label order.
    pub grains: Vec<GrainTruth>,
    /// The analytic grains, label i + 1 = `solids[i]`.
    pub solids: Vec<Solid>,
    /// Factor applied to the requested diameter range to fit the box.
    pub size_scale: f64,
    /// Grain pairs in contact.
    pub n_contacts: usize,
    /// The parameters it was made from.
    pub params: PhantomParams,
}

/// The checks [`generate`] makes before any work: shape, memory, sizes, counts.
pub fn validate(p: &PhantomParams) -> Result<()> {
    let bad = |m: String| Err(VolumeError::invalid("phantom", m));
    if p.shape.iter().any(|&n| n < 8) {
        return bad(format!(
            "phantom shape {:?}: each dimension must be at least 8 voxels",
            p.shape
        ));
    }
    // Checked: a shape such as 4294967296x4294967296x8 wraps to 0 in a plain product.
    let voxels = p.shape.iter().try_fold(1usize, |a, &n| a.checked_mul(n));
    if voxels.is_none_or(|v| v > 2_000_000_000) {
        return bad(format!("phantom shape {:?} is over 2e9 voxels", p.shape));
    }
    // Grey (f32), coverage fraction (f32) and labels (u32) are held at once.
    let bytes = voxels.unwrap_or(0) as u64 * 12;
    if bytes > crate::budget::memory_limit() {
        return bad(format!(
            "phantom shape {:?} needs {} of memory, more than the budget of {} (--memory-limit)",
            p.shape,
            crate::budget::format_bytes(bytes),
            crate::budget::format_bytes(crate::budget::memory_limit())
        ));
    }
    // Below 0.1 nm the grain radii underflow towards 0 and the packing grid's cell count
    // overflows (1e-300 m panicked with "capacity overflow").
    if !(p.voxel_size_m >= *crate::units::VOXEL_SIZE_RANGE_M.start() && p.voxel_size_m < 1e-2) {
        return bad(format!(
            "voxel size {} m must be in [0.1 nm, 10 mm)",
            p.voxel_size_m
        ));
    }
    if p.n_grains == 0 || p.n_grains > 100_000 {
        return bad(format!("grain count {} must be 1..=100000", p.n_grains));
    }
    // A grain needs a few voxels across to exist at all: at most one per 4^3 voxels.
    let room = p.shape.iter().product::<usize>() / 64;
    if p.n_grains > room.max(1) {
        return bad(format!(
            "grain count {} does not fit in {:?} voxels (at most {} grains, one per 4^3 voxels)",
            p.n_grains,
            p.shape,
            room.max(1)
        ));
    }
    if !(p.d_min_m > 0.0 && p.d_max_m >= p.d_min_m && p.d_max_m.is_finite()) {
        return bad(format!(
            "diameter range {}..{} m is not valid",
            p.d_min_m, p.d_max_m
        ));
    }
    if !(0.0..=10.0).contains(&p.blur_sigma_vox) {
        return bad(format!(
            "blur sigma {} voxels must be in [0, 10]",
            p.blur_sigma_vox
        ));
    }
    if !(0.0..=2.0).contains(&p.noise_sd) || !(0.0..=2.0).contains(&p.rings) {
        return bad("noise and ring amplitudes are fractions of the contrast, in [0, 2]".into());
    }
    if !(1..=16).contains(&p.supersample) {
        return bad("supersampling must be 1..=16".into());
    }
    if !(0.0..=1.0).contains(&p.lobe_probability) || p.gap_m < 0.0 || !p.gap_m.is_finite() {
        return bad("lobe probability must be in [0, 1] and the gap non-negative".into());
    }
    Ok(())
}

fn truth(label: u32, s: &Solid, extent: V3) -> GrainTruth {
    use nalgebra::{Matrix3, SymmetricEigen, Vector3};
    let m = s.moments();
    let c = m.centroid();
    let cov = m.central_second();
    let eig = SymmetricEigen::new(Matrix3::from_fn(|i, j| cov[i][j]));
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| eig.eigenvalues[j].total_cmp(&eig.eigenvalues[i]));
    let verts = s.vertices();
    let mut axes = [[0.0; 3]; 3];
    let mut ext = [0.0; 3];
    for (k, &o) in order.iter().enumerate() {
        let v: Vector3<f64> = eig.eigenvectors.column(o).into();
        axes[k] = [v[0], v[1], v[2]];
        let proj: Vec<f64> = verts
            .iter()
            .map(|p| p[0] * v[0] + p[1] * v[1] + p[2] * v[2])
            .collect();
        ext[k] = proj.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
            - proj.iter().cloned().fold(f64::INFINITY, f64::min);
    }
    // Extents along the sorted axes need not be sorted themselves for odd shapes; the paper's
    // a >= b >= c are the sorted dimensions.
    let mut dims = ext;
    dims.sort_by(|a, b| b.total_cmp(a));
    let area = s.area();
    let tb = verts
        .iter()
        .any(|p| (0..3).any(|k| p[k] <= 0.0 || p[k] >= extent[k]));
    GrainTruth {
        label,
        centroid_m: c,
        volume_m3: m.volume,
        area_m2: area,
        d_eq_m: (6.0 * m.volume / std::f64::consts::PI).cbrt(),
        a_m: dims[0],
        b_m: dims[1],
        c_m: dims[2],
        axes,
        ei: dims[1] / dims[0],
        fi: dims[2] / dims[1],
        si: (36.0 * std::f64::consts::PI * m.volume * m.volume).cbrt() / area,
        convex: s.parts.len() == 1,
        touches_border: tb,
        n_voxels: 0,
    }
}

/// Build a phantom.
pub fn generate(p: &PhantomParams) -> Result<Phantom> {
    validate(p)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(p.seed);
    let [nz, ny, nx] = p.shape;
    let h = p.voxel_size_m;
    let extent = [nx as f64 * h, ny as f64 * h, nz as f64 * h];
    let box_volume = extent[0] * extent[1] * extent[2];
    let d: Vec<f64> = (0..p.n_grains)
        .map(|_| rng.random_range(p.d_min_m..=p.d_max_m))
        .collect();
    let solid_fraction = match p.packing {
        Packing::Dense => 0.80,
        Packing::Sparse => 0.22,
    };
    let sphere_volume: f64 = d
        .iter()
        .map(|d| std::f64::consts::PI / 6.0 * d * d * d)
        .sum();
    let size_scale = (solid_fraction * box_volume / sphere_volume)
        .cbrt()
        .min(1.0);
    let d: Vec<f64> = d.iter().map(|x| x * size_scale).collect();
    // Grain shapes at their final size, centred on their centroid.
    let mut grains: Vec<Solid> = d
        .iter()
        .map(|&di| {
            let g = shape::random_grain(&mut rng, p.lobe_probability);
            let m = g.moments();
            let c = m.centroid();
            let s = di / (6.0 * m.volume / std::f64::consts::PI).cbrt();
            Solid {
                parts: g
                    .parts
                    .iter()
                    .map(|q| q.translate(scale(c, -1.0)).scaled(s))
                    .collect(),
            }
        })
        .collect();
    let radii: Vec<f64> = match p.packing {
        // Spheres of the grains' own volume: elongated grains then overlap their neighbours and
        // are cut against them, giving contacts everywhere.
        Packing::Dense => d.iter().map(|x| 0.5 * x).collect(),
        // Bounding spheres plus a margin: grains stay apart.
        Packing::Sparse => grains
            .iter()
            .map(|g| {
                1.1 * g
                    .vertices()
                    .iter()
                    .map(|v| crate::polytope::norm(*v))
                    .fold(0.0, f64::max)
            })
            .collect(),
    };
    let centres = packing::relax_spheres(&mut rng, &radii, [0.0; 3], extent, 800, 0.005);
    for (g, c) in grains.iter_mut().zip(&centres) {
        for part in g.parts.iter_mut() {
            *part = part.translate(*c);
        }
    }
    let v0: Vec<f64> = grains.iter().map(|g| g.moments().volume).collect();
    let n_contacts = packing::separate(&mut grains, &centres, p.gap_m);
    // Grains cut down to small wedges by their neighbours are not sand any more: drop them.
    let keep: Vec<Solid> = grains
        .into_iter()
        .zip(&v0)
        .filter(|(g, v)| !g.is_empty() && g.moments().volume > 0.3 * **v)
        .map(|(g, _)| g)
        .collect();
    let r = render::rasterize(&keep, p.shape, [h; 3], p.supersample);
    let mut grains_truth: Vec<GrainTruth> = keep
        .iter()
        .enumerate()
        .map(|(i, g)| truth(i as u32 + 1, g, extent))
        .collect();
    for &l in &r.labels {
        if l > 0 {
            grains_truth[l as usize - 1].n_voxels += 1;
        }
    }
    let mut grey = r.fraction;
    let contrast = p.grain_grey - p.pore_grey;
    grey.iter_mut()
        .for_each(|f| *f = (p.pore_grey + contrast * *f as f64) as f32);
    render::gaussian_blur(&mut grey, p.shape, [p.blur_sigma_vox; 3]);
    render::add_rings_and_noise(
        &mut grey,
        p.shape,
        p.rings * contrast,
        p.noise_sd * contrast,
        p.seed,
    );
    let grey: Vec<u16> = grey
        .iter()
        .map(|&v| v.round().clamp(0.0, 65535.0) as u16)
        .collect();
    Ok(Phantom {
        grey: Volume::new(p.shape, [h; 3], grey)?,
        labels: Volume::new(p.shape, [h; 3], r.labels)?,
        grains: grains_truth,
        solids: keep,
        size_scale,
        n_contacts,
        params: p.clone(),
    })
}

/// Grains that share a face with another grain (their labels are 6-adjacent in the volume).
pub fn touching_fraction(labels: &Volume<u32>) -> f64 {
    let [nz, ny, nx] = labels.shape();
    let d = labels.data();
    let n = d.iter().cloned().max().unwrap_or(0) as usize;
    if n == 0 {
        return 0.0;
    }
    let mut touch = vec![false; n + 1];
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let a = d[(z * ny + y) * nx + x];
                if a == 0 {
                    continue;
                }
                let mut nb = |b: u32| {
                    if b != 0 && b != a {
                        touch[a as usize] = true;
                        touch[b as usize] = true;
                    }
                };
                if x + 1 < nx {
                    nb(d[(z * ny + y) * nx + x + 1]);
                }
                if y + 1 < ny {
                    nb(d[(z * ny + y + 1) * nx + x]);
                }
                if z + 1 < nz {
                    nb(d[((z + 1) * ny + y) * nx + x]);
                }
            }
        }
    }
    let present: std::collections::BTreeSet<u32> = d.iter().cloned().filter(|&l| l > 0).collect();
    present.iter().filter(|&&l| touch[l as usize]).count() as f64 / present.len().max(1) as f64
}

/// Write `grey.tif`, `labels.tif` and `grains.csv` into `dir` (created if missing), each
/// atomically.
///
/// The three files appear together or not at all: when one fails, those written before it in
/// this call are removed (a grey.tif without its labels.tif would pass for a phantom).
pub fn write_dir(ph: &Phantom, dir: &std::path::Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| VolumeError::io(dir, e))?;
    let r = write_files(ph, dir);
    if r.is_err() {
        for name in ["grey.tif", "labels.tif", "grains.csv"] {
            let _ = std::fs::remove_file(dir.join(name));
        }
    }
    r
}

fn write_files(ph: &Phantom, dir: &std::path::Path) -> Result<()> {
    crate::io::write_volume_with(
        &dir.join("grey.tif"),
        &crate::AnyVolume::U16(ph.grey.clone()),
        &crate::io::WriteOptions {
            tiff_compression: crate::io::TiffCompression::Deflate,
            ..Default::default()
        },
    )?;
    crate::io::write_labels(&dir.join("labels.tif"), &ph.labels)?;
    let mut buf = Vec::new();
    {
        let mut w = csv::Writer::from_writer(&mut buf);
        w.write_record([
            "label",
            "volume_m3",
            "area_m2",
            "d_eq_m",
            "a_m",
            "b_m",
            "c_m",
            "ei",
            "fi",
            "si",
            "centroid_x_m",
            "centroid_y_m",
            "centroid_z_m",
            "convex",
            "touches_border",
            "n_voxels",
        ])
        .map_err(|e| VolumeError::io(dir, e.into()))?;
        for g in &ph.grains {
            w.write_record([
                g.label.to_string(),
                format!("{:.9e}", g.volume_m3),
                format!("{:.9e}", g.area_m2),
                format!("{:.9e}", g.d_eq_m),
                format!("{:.9e}", g.a_m),
                format!("{:.9e}", g.b_m),
                format!("{:.9e}", g.c_m),
                format!("{:.6}", g.ei),
                format!("{:.6}", g.fi),
                format!("{:.6}", g.si),
                format!("{:.9e}", g.centroid_m[0]),
                format!("{:.9e}", g.centroid_m[1]),
                format!("{:.9e}", g.centroid_m[2]),
                g.convex.to_string(),
                g.touches_border.to_string(),
                g.n_voxels.to_string(),
            ])
            .map_err(|e| VolumeError::io(dir, e.into()))?;
        }
        w.flush().map_err(|e| VolumeError::io(dir, e))?;
    }
    crate::atomic::write_atomic_bytes(&dir.join("grains.csv"), &buf)
}
