//! Exact test objects shared by the unit tests.

use crate::TriMesh;

pub fn splitmix(state: &mut u64) -> f64 {
    *state = state.wrapping_add(0x9E3779B97F4A7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

/// Uniform random rotation (Shoemake's quaternion method), deterministic in `seed`.
pub fn random_rotation(seed: u64) -> [[f64; 3]; 3] {
    let mut s = seed.wrapping_mul(7919).wrapping_add(17);
    let (u1, u2, u3) = (splitmix(&mut s), splitmix(&mut s), splitmix(&mut s));
    let tau = std::f64::consts::TAU;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    let (w, x, y, z) = (
        a * (tau * u2).sin(),
        a * (tau * u2).cos(),
        b * (tau * u3).sin(),
        b * (tau * u3).cos(),
    );
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - z * w),
            2.0 * (x * z + y * w),
        ],
        [
            2.0 * (x * y + z * w),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - x * w),
        ],
        [
            2.0 * (x * z - y * w),
            2.0 * (y * z + x * w),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

pub fn det3(m: &[[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

/// Axis-aligned box with edge lengths `size` centred on `center`, outward CCW.
pub fn box_mesh(size: [f64; 3], center: [f64; 3]) -> TriMesh {
    let mut v = Vec::new();
    for i in 0..8 {
        let s = |b: usize, k: usize| {
            if i >> b & 1 == 1 {
                0.5 * size[k]
            } else {
                -0.5 * size[k]
            }
        };
        v.push([
            center[0] + s(0, 0),
            center[1] + s(1, 1),
            center[2] + s(2, 2),
        ]);
    }
    // Corner i has x bit 0, y bit 1, z bit 2.
    let t = vec![
        [0, 2, 1],
        [1, 2, 3], // z-
        [4, 5, 6],
        [5, 7, 6], // z+
        [0, 1, 4],
        [1, 5, 4], // y-
        [2, 6, 3],
        [3, 6, 7], // y+
        [0, 4, 2],
        [2, 4, 6], // x-
        [1, 3, 5],
        [3, 7, 5], // x+
    ];
    TriMesh::new(v, t)
}

/// Binary (0/1) ellipsoid with semi-axes `semi` (voxels, along x, y, z of the body frame)
/// rotated by `rot`, in a cube of side `n` (z, y, x order).
pub fn ellipsoid_mask(n: usize, semi: [f64; 3], rot: &[[f64; 3]; 3]) -> Vec<u8> {
    let c = (n as f64 - 1.0) / 2.0;
    let mut out = vec![0u8; n * n * n];
    for z in 0..n {
        for y in 0..n {
            for x in 0..n {
                let p = [x as f64 - c, y as f64 - c, z as f64 - c];
                // body = Rᵀ p
                let b = [0, 1, 2].map(|k| rot[0][k] * p[0] + rot[1][k] * p[1] + rot[2][k] * p[2]);
                let r =
                    (b[0] / semi[0]).powi(2) + (b[1] / semi[1]).powi(2) + (b[2] / semi[2]).powi(2);
                if r <= 1.0 {
                    out[(z * n + y) * n + x] = 1;
                }
            }
        }
    }
    out
}

/// Binary ball of radius `r` centred on voxel (c, c, c) of an `n`^3 cube: x²+y²+z² <= r².
pub fn ball_mask(n: usize, r: f64) -> Vec<u8> {
    let c = (n / 2) as f64;
    let mut out = vec![0u8; n * n * n];
    for z in 0..n {
        for y in 0..n {
            for x in 0..n {
                let d2 = (x as f64 - c).powi(2) + (y as f64 - c).powi(2) + (z as f64 - c).powi(2);
                if d2 <= r * r {
                    out[(z * n + y) * n + x] = 1;
                }
            }
        }
    }
    out
}
