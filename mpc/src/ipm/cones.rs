//! The second-order cone algebra of [`super::Ipm`]: Jordan product and its inverse,
//! the Nesterov-Todd scaling of a pair of interior points, and the step to the cone's
//! boundary, for the 3-dimensional cones of our QPs.

// Index loops mirror the 3×3 algebra.
#![allow(clippy::needless_range_loop)]

/// One cone row block as the solver iterates on it.
#[derive(Debug, Clone, Copy)]
pub(super) struct Soc {
    /// W (symmetric) and W⁻¹.
    pub(super) w: [[f64; 3]; 3],
    pub(super) winv: [[f64; 3]; 3],
}

/// Jordan product of two vectors of one second-order cone.
pub(super) fn soc_prod(a: &[f64], b: &[f64], out: &mut [f64]) {
    out[0] = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    out[1] = a[0] * b[1] + b[0] * a[1];
    out[2] = a[0] * b[2] + b[0] * a[2];
}

/// u with λ ∘ u = d (λ in the interior of the cone).
pub(super) fn soc_div(l: &[f64], d: &[f64], out: &mut [f64]) {
    let det = l[0] * l[0] - l[1] * l[1] - l[2] * l[2];
    let u0 = (l[0] * d[0] - l[1] * d[1] - l[2] * d[2]) / det;
    out[0] = u0;
    out[1] = (d[1] - u0 * l[1]) / l[0];
    out[2] = (d[2] - u0 * l[2]) / l[0];
}

pub(super) fn mat3_vec(m: &[[f64; 3]; 3], v: &[f64], out: &mut [f64]) {
    for i in 0..3 {
        out[i] = m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2];
    }
}

pub(super) fn mat3_mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    c
}

/// β H(w̄) with H(w) = [[w₀, w₁ᵀ], [w₁, I + w₁w₁ᵀ/(1 + w₀)]].
fn hyperbolic(beta: f64, w: [f64; 3]) -> [[f64; 3]; 3] {
    let c = 1.0 / (1.0 + w[0]);
    [
        [beta * w[0], beta * w[1], beta * w[2]],
        [
            beta * w[1],
            beta * (1.0 + w[1] * w[1] * c),
            beta * w[1] * w[2] * c,
        ],
        [
            beta * w[2],
            beta * w[1] * w[2] * c,
            beta * (1.0 + w[2] * w[2] * c),
        ],
    ]
}

/// The Nesterov-Todd scaling of (s, z) in the interior of one cone: W (symmetric) with
/// W² z = s, and W⁻¹. None when either is not strictly inside.
pub(super) fn soc_scaling(s: &[f64], z: &[f64]) -> Option<Soc> {
    let js = s[0] * s[0] - s[1] * s[1] - s[2] * s[2];
    let jz = z[0] * z[0] - z[1] * z[1] - z[2] * z[2];
    if !(js > 0.0 && jz > 0.0 && s[0] > 0.0 && z[0] > 0.0) {
        return None;
    }
    let (sn, zn) = (js.sqrt(), jz.sqrt());
    let sb = [s[0] / sn, s[1] / sn, s[2] / sn];
    let zb = [z[0] / zn, z[1] / zn, z[2] / zn];
    let gamma = ((1.0 + sb[0] * zb[0] + sb[1] * zb[1] + sb[2] * zb[2]) / 2.0).sqrt();
    let w = [
        (sb[0] + zb[0]) / (2.0 * gamma),
        (sb[1] - zb[1]) / (2.0 * gamma),
        (sb[2] - zb[2]) / (2.0 * gamma),
    ];
    let beta = (sn / zn).sqrt();
    Some(Soc {
        w: hyperbolic(beta, w),
        winv: hyperbolic(1.0 / beta, [w[0], -w[1], -w[2]]),
    })
}

/// The largest α ≤ `cap` with x + α d in the cone (x strictly inside).
pub(super) fn soc_step(x: &[f64], d: &[f64], cap: f64) -> f64 {
    let a = d[0] * d[0] - d[1] * d[1] - d[2] * d[2];
    let b = x[0] * d[0] - x[1] * d[1] - x[2] * d[2];
    let c = (x[0] * x[0] - x[1] * x[1] - x[2] * x[2]).max(0.0);
    // f(α) = a α² + 2 b α + c; its smallest positive root, if any.
    let disc = b * b - a * c;
    let root = if a.abs() < 1e-300 {
        if b < 0.0 {
            -c / (2.0 * b)
        } else {
            f64::INFINITY
        }
    } else if a < 0.0 {
        (-b - disc.max(0.0).sqrt()) / a
    } else if b < 0.0 && disc >= 0.0 {
        c / (-b + disc.sqrt())
    } else {
        f64::INFINITY
    };
    // The first component must stay positive too (it does while f > 0 if it starts so).
    let lin = if d[0] < 0.0 {
        -x[0] / d[0]
    } else {
        f64::INFINITY
    };
    cap.min(root.max(0.0)).min(lin)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_soc_scaling_maps_z_to_s_and_inverts() {
        let s = [2.0, 0.5, -1.2];
        let z = [1.5, -0.9, 0.3];
        let Some(sc) = soc_scaling(&s, &z) else {
            panic!("{s:?} and {z:?} are interior");
        };
        let (mut wz, mut wwz) = ([0.0; 3], [0.0; 3]);
        mat3_vec(&sc.w, &z, &mut wz);
        mat3_vec(&sc.w, &wz, &mut wwz);
        let id = mat3_mul(&sc.w, &sc.winv);
        for i in 0..3 {
            assert!((wwz[i] - s[i]).abs() < 1e-12, "{wwz:?} {s:?}");
            for j in 0..3 {
                let e = if i == j { 1.0 } else { 0.0 };
                assert!((id[i][j] - e).abs() < 1e-12, "{id:?}");
            }
        }
        // λ ⋄ (λ ∘ u) = u.
        let mut lu = [0.0; 3];
        soc_prod(&wz, &[0.3, -0.2, 0.7], &mut lu);
        let mut u = [0.0; 3];
        soc_div(&wz, &lu, &mut u);
        assert!(
            (u[0] - 0.3).abs() < 1e-12 && (u[1] + 0.2).abs() < 1e-12 && (u[2] - 0.7).abs() < 1e-12
        );
    }

    #[test]
    fn the_step_to_the_cone_boundary_lands_on_it() {
        let x = [2.0, 0.5, 0.0];
        let d = [-1.0, 1.0, 0.5];
        let a = soc_step(&x, &d, 10.0);
        let p = [x[0] + a * d[0], x[1] + a * d[1], x[2] + a * d[2]];
        assert!((p[0] - p[1].hypot(p[2])).abs() < 1e-12, "{p:?}");
        assert_eq!(soc_step(&x, &[1.0, 0.0, 0.0], 10.0), 10.0);
    }
}
