//! Gaussian pre-smoothing of binary masks and Taubin smoothing of meshes.

use crate::TriMesh;

/// Separable Gaussian filter of a (z, y, x) f32 field, standard deviation `sigma_vox` voxels
/// in every axis, kernel truncated at 4 sigma (scipy.ndimage.gaussian_filter's default),
/// values outside the array taken as 0 (`mode='constant'`). Callers that crop a grain pad it
/// by more than the kernel radius, where this equals scipy's default `reflect` mode. spam
/// (and hence the Sand Atlas) smooths binary grains with sigma 0.75 before marching cubes,
/// which removes the +9 % staircase area bias of the binary surface.
pub fn gaussian_filter(field: &mut [f32], shape: [usize; 3], sigma_vox: f64) {
    if !(sigma_vox > 0.0) {
        return;
    }
    let radius = (4.0 * sigma_vox + 0.5) as usize;
    let mut k: Vec<f64> = (0..=2 * radius)
        .map(|i| {
            let x = i as f64 - radius as f64;
            (-0.5 * x * x / (sigma_vox * sigma_vox)).exp()
        })
        .collect();
    let s: f64 = k.iter().sum();
    k.iter_mut().for_each(|w| *w /= s);
    let [nz, ny, nx] = shape;
    let kf: Vec<f32> = k.iter().map(|&w| w as f32).collect();
    let r = radius as isize;
    let mut src = field.to_vec();
    // Every pass is a sum of shifted, weighted copies of contiguous runs (planes for z, rows
    // for y, the row itself for x), which the compiler vectorises; zeros beyond the array.
    // Axis 0 (z): runs are whole planes; axis 1 (y): rows within a plane; axis 2 (x): voxels.
    for axis in 0..3 {
        let (outer, n, inner) = match axis {
            0 => (1, nz, ny * nx),
            1 => (nz, ny, nx),
            _ => (nz * ny, nx, 1),
        };
        field.fill(0.0);
        for o in 0..outer {
            let base = o * n * inner;
            if inner == 1 {
                let line = &src[base..base + n];
                let out = &mut field[base..base + n];
                for (j, &w) in kf.iter().enumerate() {
                    let off = j as isize - r;
                    let lo = (-off).max(0) as usize;
                    let hi = (n as isize - off).min(n as isize).max(0) as usize;
                    if lo >= hi {
                        continue;
                    }
                    let s0 = (lo as isize + off) as usize;
                    for (d, &v) in out[lo..hi].iter_mut().zip(&line[s0..s0 + (hi - lo)]) {
                        *d += w * v;
                    }
                }
            } else {
                for i in 0..n {
                    let out = &mut field[base + i * inner..base + (i + 1) * inner];
                    for (j, &w) in kf.iter().enumerate() {
                        let si = i as isize + j as isize - r;
                        if si < 0 || si >= n as isize {
                            continue;
                        }
                        let run =
                            &src[base + si as usize * inner..base + (si as usize + 1) * inner];
                        for (d, &v) in out.iter_mut().zip(run) {
                            *d += w * v;
                        }
                    }
                }
            }
        }
        if axis < 2 {
            src.copy_from_slice(field);
        }
    }
}

/// Taubin's lambda|mu smoothing (Taubin 1995, "A signal processing approach to fair surface
/// design"): alternating shrink (lambda > 0) and inflate (mu < -lambda) steps of the uniform
/// umbrella Laplacian, which removes staircase noise with little volume loss, unlike plain
/// Laplacian smoothing. Common values: lambda 0.5, mu -0.53. Connectivity is unchanged.
pub fn taubin_smooth(mesh: &mut TriMesh, iterations: usize, lambda: f64, mu: f64) {
    if iterations == 0 || mesh.vertices.is_empty() {
        return;
    }
    let n = mesh.vertices.len();
    let mut nbr: Vec<Vec<u32>> = vec![Vec::new(); n];
    for t in &mesh.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            nbr[a as usize].push(b);
            nbr[b as usize].push(a);
        }
    }
    for l in &mut nbr {
        l.sort_unstable();
        l.dedup();
    }
    let mut next = mesh.vertices.clone();
    for _ in 0..iterations {
        for factor in [lambda, mu] {
            for (i, l) in nbr.iter().enumerate() {
                if l.is_empty() {
                    continue;
                }
                let p = mesh.vertices[i];
                let mut c = [0.0; 3];
                for &j in l {
                    let q = mesh.vertices[j as usize];
                    for k in 0..3 {
                        c[k] += q[k];
                    }
                }
                let m = l.len() as f64;
                for k in 0..3 {
                    next[i][k] = p[k] + factor * (c[k] / m - p[k]);
                }
            }
            std::mem::swap(&mut mesh.vertices, &mut next);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::ball_mask;

    #[test]
    fn taubin_reduces_staircase_area_keeps_volume() {
        let l: Vec<u32> = ball_mask(48, 20.0).into_iter().map(u32::from).collect();
        let mut m = crate::label_to_mesh(&l, [48; 3], [1.0; 3], 1, 0.0).unwrap();
        let (a0, v0) = (m.area(), m.signed_volume());
        taubin_smooth(&mut m, 20, 0.5, -0.53);
        let (a1, v1) = (m.area(), m.signed_volume());
        let exact = 4.0 * std::f64::consts::PI * 400.0;
        assert!(
            a1 < a0 && (a1 / exact - 1.0).abs() < (a0 / exact - 1.0).abs() / 2.0,
            "area {a0} -> {a1}"
        );
        assert!((v1 / v0 - 1.0).abs() < 0.01, "volume {v0} -> {v1}");
        assert!(m.check_closed().is_ok());
    }

    #[test]
    fn gaussian_preserves_mass_and_matches_1d_kernel() {
        // A delta in the middle: the filtered field sums to 1 and is separable.
        let n = 15;
        let mut f = vec![0f32; n * n * n];
        f[(7 * n + 7) * n + 7] = 1.0;
        gaussian_filter(&mut f, [n; 3], 1.0);
        let s: f64 = f.iter().map(|&v| v as f64).sum();
        assert!((s - 1.0).abs() < 1e-5);
        let w = |d: f64| (-0.5 * d * d).exp();
        let norm: f64 = (-4..=4).map(|d| w(d as f64)).sum();
        let expect = (w(1.0) / norm) * (w(0.0) / norm) * (w(2.0) / norm);
        let got = f[(7 * n + 8) * n + 9] as f64;
        assert!((got / expect - 1.0).abs() < 1e-5, "{got} vs {expect}");
    }
}
