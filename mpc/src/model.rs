//! Robot models, eq. (1)–(2): the continuous kinematics behind a trait, their one-period
//! discretisation (RK4 or forward Euler, with the input held over the period) and the
//! Jacobians of that discrete map, which the SQP uses to linearise the dynamics.
//!
//! The pose is planar for every model (`[x, y, θ]`); the input dimension is a const
//! parameter of [`Model`]: the unicycle of eq. (1) is `Model<2>` with `[v, ω]`, the
//! three-wheel omnidirectional robot of the paper's case study 2 ([`Omni3`]) is
//! `Model<3>` with the body-frame velocities `[v_x, ω, v_y]`. The discretisation and its
//! Jacobians ([`discretise`]) are generic.
//!
//! The controller carries every input as an [`Input`] of three components in that order,
//! `[v, ω, v_y]`: forward speed, turn rate and lateral speed (body frame), the last one
//! always 0 for a unicycle. `u[0]` and `u[1]` mean the same for both models (trace,
//! commands), and a unicycle's problem has only its two input columns ([`RobotModel::nu`]),
//! so its numbers are those of a two-input controller. [`RobotModel`] is the runtime
//! choice (scenario key `model`), with the input set U each model has ([`InputSet`]).
//!
//! The simulator uses [`RobotModel::step`] ([`step`] for the unicycle) for the true plant
//! and adds the disturbance itself; the controller uses [`RobotModel::discretise`] for the
//! nominal model (d = 0).

/// Discretisation of the continuous model, eq. (2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Integrator {
    /// Classic fourth-order Runge–Kutta over one sampling period.
    Rk4,
    /// Forward Euler over one sampling period.
    Euler,
}

impl Integrator {
    /// The scenario file's name of this integrator (`"rk4"`, `"euler"`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Rk4 => "rk4",
            Self::Euler => "euler",
        }
    }
}

/// Planar pose `[x, y, theta]` [m, m, rad].
pub type State = [f64; 3];
/// Input `[v, omega, v_y]` [m/s, rad/s, m/s]: forward (body x) speed, turn rate and
/// lateral (body y) speed; `v_y` is 0 for a unicycle.
pub type Input = [f64; 3];

/// A 3×3 matrix, row-major.
pub type Mat3 = [[f64; 3]; 3];

/// Continuous-time kinematics ẋ = f_c(x, u) of a planar robot with `NU` inputs.
pub trait Model<const NU: usize> {
    /// ẋ = f_c(x, u).
    fn rhs(&self, x: &State, u: &[f64; NU]) -> State;
    /// (∂f_c/∂x, ∂f_c/∂u) at (x, u), row-major.
    fn rhs_jacobians(&self, x: &State, u: &[f64; NU]) -> (Mat3, [[f64; NU]; 3]);
}

/// The unicycle of eq. (1): ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Unicycle;

impl Model<2> for Unicycle {
    fn rhs(&self, x: &State, u: &[f64; 2]) -> State {
        [u[0] * x[2].cos(), u[0] * x[2].sin(), u[1]]
    }

    fn rhs_jacobians(&self, x: &State, u: &[f64; 2]) -> (Mat3, [[f64; 2]; 3]) {
        let (s, c) = x[2].sin_cos();
        (
            [[0.0, 0.0, -u[0] * s], [0.0, 0.0, u[0] * c], [0.0, 0.0, 0.0]],
            [[c, 0.0], [s, 0.0], [0.0, 1.0]],
        )
    }
}

/// The three-wheel omnidirectional robot: ṗ = R(θ)(v_x, v_y), θ̇ = ω, input
/// `[v_x, ω, v_y]` (the [`Input`] order). Three omni wheels of radius
/// [`Omni3::wheel_radius`] sit at angles α_i = 0°, 120°, 240° around the body centre, at
/// distance [`Omni3::base_radius`] L, each rolling along the tangent (−sin α_i, cos α_i)
/// of its circle: its speed is ω_i = (−sin α_i v_x + cos α_i v_y + L ω)/r
/// ([`Omni3::wheel_speeds`]), and |ω_i| ≤ [`Omni3::wheel_speed_max`] gives six linear rows
/// on the body velocities ([`Omni3::wheel_rows`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Omni3 {
    /// Wheel radius r \[m\] (scenario key `wheel_radius`).
    pub wheel_radius: f64,
    /// Distance L from the body centre to each wheel \[m\] (scenario key `base_radius`).
    pub base_radius: f64,
    /// Largest wheel speed |ω_i| \[rad/s\] (scenario key `wheel_speed_max`).
    pub wheel_speed_max: f64,
}

/// Wheel angles α_i of [`Omni3`] \[rad\]: 0°, 120°, 240°.
pub const OMNI3_WHEEL_ANGLES: [f64; 3] = [
    0.0,
    2.0 * std::f64::consts::FRAC_PI_3,
    4.0 * std::f64::consts::FRAC_PI_3,
];

impl Omni3 {
    /// The three wheel speeds ω_i [rad/s] of body velocities `u` = `[v_x, ω, v_y]`.
    pub fn wheel_speeds(&self, u: &Input) -> [f64; 3] {
        self.wheel_rows_a()
            .map(|a| (a[0] * u[0] + a[1] * u[1] + a[2] * u[2]) / self.wheel_radius)
    }

    /// Row i: r·ω_i = aᵢᵀu with aᵢ = (−sin α_i, L, cos α_i) in the [`Input`] order.
    fn wheel_rows_a(&self) -> [[f64; 3]; 3] {
        OMNI3_WHEEL_ANGLES.map(|a| [-a.sin(), self.base_radius, a.cos()])
    }

    /// The six rows ±aᵢᵀu ≤ r ω_max of |ω_i| ≤ ω_max, as (a, b) with aᵀu ≤ b.
    pub fn wheel_rows(&self) -> Vec<([f64; 3], f64)> {
        let b = self.wheel_radius * self.wheel_speed_max;
        self.wheel_rows_a()
            .iter()
            .flat_map(|a| [(*a, b), (a.map(|v| -v), b)])
            .collect()
    }
}

impl Model<3> for Omni3 {
    fn rhs(&self, x: &State, u: &[f64; 3]) -> State {
        let (s, c) = x[2].sin_cos();
        [c * u[0] - s * u[2], s * u[0] + c * u[2], u[1]]
    }

    fn rhs_jacobians(&self, x: &State, u: &[f64; 3]) -> (Mat3, [[f64; 3]; 3]) {
        let (s, c) = x[2].sin_cos();
        (
            [
                [0.0, 0.0, -s * u[0] - c * u[2]],
                [0.0, 0.0, c * u[0] - s * u[2]],
                [0.0, 0.0, 0.0],
            ],
            [[c, 0.0, -s], [s, 0.0, c], [0.0, 1.0, 0.0]],
        )
    }
}

/// Which robot the controller plans for and the simulator drives (scenario key `model`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum RobotModel {
    /// The differential-drive robot of eq. (1) (`"unicycle"`, the default).
    #[default]
    Unicycle,
    /// The three-wheel omnidirectional robot (`"omni3"`).
    Omni3(Omni3),
}

/// The input set U: a box on `[v, ω, v_y]` and linear rows aᵀu ≤ b (the wheel limits of
/// [`Omni3`]; none for a unicycle). It contains u = 0 (every goal is a steady state).
#[derive(Debug, Clone, PartialEq)]
pub struct InputSet {
    /// `[lo, hi]` of each input component (`[0, 0]` for a unicycle's v_y).
    pub boxes: [[f64; 2]; 3],
    /// Rows aᵀu ≤ b.
    pub rows: Vec<([f64; 3], f64)>,
}

impl InputSet {
    /// The nearest input of U in direction: the box clamps each component (non-finite
    /// ones become 0), then, when a row is violated, the input is scaled towards 0 (which
    /// is in U) until every row holds, so that its direction stays.
    pub fn saturate(&self, u: Input) -> Input {
        let c = |v: f64, b: [f64; 2]| {
            let v = if v.is_finite() { v } else { 0.0 };
            v.max(b[0]).min(b[1])
        };
        let mut out = [
            c(u[0], self.boxes[0]),
            c(u[1], self.boxes[1]),
            c(u[2], self.boxes[2]),
        ];
        let mut scale: f64 = 1.0;
        for (a, b) in &self.rows {
            let v = a[0] * out[0] + a[1] * out[1] + a[2] * out[2];
            if v > *b && v > 0.0 {
                scale = scale.min((b / v).max(0.0));
            }
        }
        if scale < 1.0 {
            out = out.map(|v| v * scale);
        }
        out
    }

    /// How far `u` is outside U: the largest box or row excess (0 inside).
    pub fn violation(&self, u: &Input) -> f64 {
        let mut v: f64 = 0.0;
        for (bx, x) in self.boxes.iter().zip(u) {
            v = v.max(bx[0] - x).max(x - bx[1]);
        }
        for (a, b) in &self.rows {
            v = v.max(a[0] * u[0] + a[1] * u[1] + a[2] * u[2] - b);
        }
        v
    }

    /// The largest translational speed ‖(v, v_y)‖ over U \[m/s\]: a vertex of U (the
    /// maximum of a convex function over a polytope), found by intersecting every three
    /// of its planes.
    pub fn max_speed(&self) -> f64 {
        let mut planes: Vec<([f64; 3], f64)> = self.rows.clone();
        for c in 0..3 {
            let mut e = [0.0; 3];
            e[c] = 1.0;
            planes.push((e, self.boxes[c][1]));
            planes.push((e.map(|v| -v), -self.boxes[c][0]));
        }
        let tol = 1e-9;
        let mut best: f64 = 0.0;
        for i in 0..planes.len() {
            for j in i + 1..planes.len() {
                for k in j + 1..planes.len() {
                    let m = [planes[i].0, planes[j].0, planes[k].0];
                    let b = [planes[i].1, planes[j].1, planes[k].1];
                    let Some(p) = solve3(&m, &b) else { continue };
                    if self.violation(&p) <= tol {
                        best = best.max(p[0].hypot(p[2]));
                    }
                }
            }
        }
        best
    }
}

fn solve3(m: &Mat3, b: &[f64; 3]) -> Option<[f64; 3]> {
    let det = |m: &Mat3| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(m);
    if !d.is_finite() || d.abs() < 1e-12 {
        return None;
    }
    let mut out = [0.0; 3];
    for c in 0..3 {
        let mut mc = *m;
        for r in 0..3 {
            mc[r][c] = b[r];
        }
        out[c] = det(&mc) / d;
    }
    Some(out)
}

impl RobotModel {
    /// The scenario file's name (`"unicycle"`, `"omni3"`).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Unicycle => "unicycle",
            Self::Omni3(_) => "omni3",
        }
    }

    /// Inputs the model has: 2 (`[v, ω]`) or 3 (`[v_x, ω, v_y]`).
    pub fn nu(&self) -> usize {
        match self {
            Self::Unicycle => 2,
            Self::Omni3(_) => 3,
        }
    }

    /// One sampling period with d = 0 (a unicycle ignores `u[2]`).
    pub fn step(&self, x: &State, u: &Input, dt: f64, integrator: Integrator) -> State {
        match self {
            Self::Unicycle => step(x, u, dt, integrator),
            Self::Omni3(m) => step_model(m, x, u, dt, integrator),
        }
    }

    /// [`discretise`] of the model, with ∂x⁺/∂u over the three [`Input`] components (a
    /// unicycle's v_y column is 0).
    pub fn discretise(
        &self,
        x: &State,
        u: &Input,
        dt: f64,
        integrator: Integrator,
    ) -> (State, Mat3, [[f64; 3]; 3]) {
        match self {
            Self::Unicycle => {
                let (f, a, b) = discretise(&Unicycle, x, &[u[0], u[1]], dt, integrator);
                (f, a, b.map(|r| [r[0], r[1], 0.0]))
            }
            Self::Omni3(m) => discretise(m, x, u, dt, integrator),
        }
    }

    /// The input set U of `v_bounds` × `omega_bounds`: a unicycle's box (v_y = 0), or,
    /// for the omni robot, the box v_x, v_y ∈ `v_bounds`, ω ∈ `omega_bounds` cut by the
    /// wheel-speed rows.
    pub fn input_set(&self, v_bounds: [f64; 2], omega_bounds: [f64; 2]) -> InputSet {
        match self {
            Self::Unicycle => InputSet {
                boxes: [v_bounds, omega_bounds, [0.0, 0.0]],
                rows: Vec::new(),
            },
            Self::Omni3(m) => InputSet {
                boxes: [v_bounds, omega_bounds, v_bounds],
                rows: m.wheel_rows(),
            },
        }
    }

    /// The translational speed of input `u` \[m/s\]: |v| for a unicycle, ‖(v_x, v_y)‖.
    pub fn speed(&self, u: &Input) -> f64 {
        match self {
            Self::Unicycle => u[0].abs(),
            Self::Omni3(_) => u[0].hypot(u[2]),
        }
    }
}

/// One sampling period of the discrete model (2) with d = 0, and its Jacobians:
/// returns `(x⁺, ∂x⁺/∂x, ∂x⁺/∂u)`. The Jacobians are those of the integrator itself
/// (forward-mode chain rule through the RK4 stages), so the linearisation is exact to
/// first order for the discrete map the controller predicts with.
pub fn discretise<M: Model<NU>, const NU: usize>(
    m: &M,
    x: &State,
    u: &[f64; NU],
    dt: f64,
    integrator: Integrator,
) -> (State, Mat3, [[f64; NU]; 3]) {
    let eye = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    match integrator {
        Integrator::Euler => {
            let f = m.rhs(x, u);
            let (fx, fu) = m.rhs_jacobians(x, u);
            let mut a = eye;
            let mut b = [[0.0; NU]; 3];
            for r in 0..3 {
                for c in 0..3 {
                    a[r][c] += dt * fx[r][c];
                }
                for c in 0..NU {
                    b[r][c] = dt * fu[r][c];
                }
            }
            (add(x, &f, dt), a, b)
        }
        Integrator::Rk4 => {
            // Stage j: k_j = f(x_j, u), x_j = x + c_j·dt·k_{j−1}; dk_j = Fx(x_j)·dx_j + Fu(x_j).
            let mut xs = *x;
            let mut dxs_dx = eye;
            let mut dxs_du = [[0.0; NU]; 3];
            let coef = [0.5, 0.5, 1.0];
            let weight = [1.0, 2.0, 2.0, 1.0];
            let mut acc = [0.0; 3];
            let mut acc_dx = [[0.0; 3]; 3];
            let mut acc_du = [[0.0; NU]; 3];
            for j in 0..4 {
                let k = m.rhs(&xs, u);
                let (fx, fu) = m.rhs_jacobians(&xs, u);
                let dk_dx = mul3(&fx, &dxs_dx);
                let mut dk_du = mul3n(&fx, &dxs_du);
                for r in 0..3 {
                    for c in 0..NU {
                        dk_du[r][c] += fu[r][c];
                    }
                }
                for r in 0..3 {
                    acc[r] += weight[j] * k[r];
                    for c in 0..3 {
                        acc_dx[r][c] += weight[j] * dk_dx[r][c];
                    }
                    for c in 0..NU {
                        acc_du[r][c] += weight[j] * dk_du[r][c];
                    }
                }
                if j < 3 {
                    let h = coef[j] * dt;
                    xs = add(x, &k, h);
                    for r in 0..3 {
                        for c in 0..3 {
                            dxs_dx[r][c] = eye[r][c] + h * dk_dx[r][c];
                        }
                        for c in 0..NU {
                            dxs_du[r][c] = h * dk_du[r][c];
                        }
                    }
                }
            }
            let mut a = eye;
            let mut b = [[0.0; NU]; 3];
            for r in 0..3 {
                for c in 0..3 {
                    a[r][c] += dt / 6.0 * acc_dx[r][c];
                }
                for c in 0..NU {
                    b[r][c] = dt / 6.0 * acc_du[r][c];
                }
            }
            (add(x, &acc, dt / 6.0), a, b)
        }
    }
}

/// One sampling period of model `m` with d = 0, without Jacobians.
pub fn step_model<M: Model<NU>, const NU: usize>(
    m: &M,
    x: &State,
    u: &[f64; NU],
    dt: f64,
    integrator: Integrator,
) -> State {
    match integrator {
        Integrator::Euler => add(x, &m.rhs(x, u), dt),
        Integrator::Rk4 => {
            let k1 = m.rhs(x, u);
            let k2 = m.rhs(&add(x, &k1, dt / 2.0), u);
            let k3 = m.rhs(&add(x, &k2, dt / 2.0), u);
            let k4 = m.rhs(&add(x, &k3, dt), u);
            [
                x[0] + dt / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
                x[1] + dt / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
                x[2] + dt / 6.0 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
            ]
        }
    }
}

/// One sampling period of the disturbance-free unicycle, eq. (2) with d = 0, from
/// `[v, ω]` or an [`Input`] (`u[2]`, v_y, is ignored).
///
/// # Panics
/// When `u` has fewer than two components.
pub fn step<const N: usize>(x: &State, u: &[f64; N], dt: f64, integrator: Integrator) -> State {
    step_model(&Unicycle, x, &[u[0], u[1]], dt, integrator)
}

fn add(a: &State, b: &State, s: f64) -> State {
    [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]]
}

fn mul3(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut m = [[0.0; 3]; 3];
    for r in 0..3 {
        for c in 0..3 {
            m[r][c] = (0..3).map(|i| a[r][i] * b[i][c]).sum();
        }
    }
    m
}

fn mul3n<const NU: usize>(a: &Mat3, b: &[[f64; NU]; 3]) -> [[f64; NU]; 3] {
    let mut m = [[0.0; NU]; 3];
    for r in 0..3 {
        for c in 0..NU {
            m[r][c] = (0..3).map(|i| a[r][i] * b[i][c]).sum();
        }
    }
    m
}

/// Wraps an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut r = a % two_pi;
    if r <= -std::f64::consts::PI {
        r += two_pi;
    } else if r > std::f64::consts::PI {
        r -= two_pi;
    }
    r
}

/// The representative of angle `a` (mod 2π) nearest to `reference`: `reference + wrap(a − reference)`.
pub fn nearest_angle(a: f64, reference: f64) -> f64 {
    reference + wrap_angle(a - reference)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_line_matches_the_analytic_solution() {
        let x0 = [0.3, -0.2, 0.7];
        let u = [0.4, 0.0];
        for integ in [Integrator::Rk4, Integrator::Euler] {
            let mut x = x0;
            for _ in 0..10 {
                x = step(&x, &u, 0.2, integ);
            }
            let d = 0.4 * 2.0;
            assert!((x[0] - (x0[0] + d * 0.7f64.cos())).abs() < 1e-12);
            assert!((x[1] - (x0[1] + d * 0.7f64.sin())).abs() < 1e-12);
            assert!((x[2] - 0.7).abs() < 1e-12);
        }
    }

    #[test]
    fn arc_matches_the_analytic_solution() {
        // Constant (v, ω): a circle of radius v/ω.
        let (v, w, dt) = (0.5, 1.5, 0.2);
        let x0 = [0.1, 0.2, 0.3];
        let exact = |t: f64| {
            [
                x0[0] + v / w * ((x0[2] + w * t).sin() - x0[2].sin()),
                x0[1] - v / w * ((x0[2] + w * t).cos() - x0[2].cos()),
                x0[2] + w * t,
            ]
        };
        let err = |integ: Integrator, steps: usize| {
            let h = dt / steps as f64;
            let mut x = x0;
            for _ in 0..steps * 10 {
                x = step(&x, &[v, w], h, integ);
            }
            let e = exact(2.0);
            (x[0] - e[0]).hypot(x[1] - e[1])
        };
        // RK4 is accurate at h = 0.2 and converges at 4th order; Euler at 1st order.
        assert!(err(Integrator::Rk4, 1) < 1e-4);
        let r = err(Integrator::Rk4, 1) / err(Integrator::Rk4, 2);
        assert!(r > 12.0 && r < 20.0, "rk4 ratio {r}");
        let r = err(Integrator::Euler, 1) / err(Integrator::Euler, 2);
        assert!(r > 1.7 && r < 2.3, "euler ratio {r}");
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let x = [0.3, -0.1, 1.1];
        let u = [0.35, -2.0];
        for integ in [Integrator::Rk4, Integrator::Euler] {
            let (f0, a, b) = discretise(&Unicycle, &x, &u, 0.2, integ);
            assert_eq!(f0, step(&x, &u, 0.2, integ));
            let h = 1e-6;
            for c in 0..3 {
                let mut xp = x;
                xp[c] += h;
                let mut xm = x;
                xm[c] -= h;
                let (fp, fm) = (step(&xp, &u, 0.2, integ), step(&xm, &u, 0.2, integ));
                for r in 0..3 {
                    assert!((a[r][c] - (fp[r] - fm[r]) / (2.0 * h)).abs() < 1e-7);
                }
            }
            for c in 0..2 {
                let mut up = u;
                up[c] += h;
                let mut um = u;
                um[c] -= h;
                let (fp, fm) = (step(&x, &up, 0.2, integ), step(&x, &um, 0.2, integ));
                for r in 0..3 {
                    assert!((b[r][c] - (fp[r] - fm[r]) / (2.0 * h)).abs() < 1e-7);
                }
            }
        }
    }

    fn omni() -> Omni3 {
        Omni3 {
            wheel_radius: 0.03,
            base_radius: 0.15,
            wheel_speed_max: 20.0,
        }
    }

    #[test]
    fn omni_jacobians_match_finite_differences() {
        let m = RobotModel::Omni3(omni());
        let x = [0.3, -0.1, 1.1];
        let u = [0.35, -2.0, -0.2];
        for integ in [Integrator::Rk4, Integrator::Euler] {
            let (f0, a, b) = m.discretise(&x, &u, 0.2, integ);
            assert_eq!(f0, m.step(&x, &u, 0.2, integ));
            let h = 1e-6;
            for c in 0..3 {
                let (mut xp, mut xm, mut up, mut um) = (x, x, u, u);
                xp[c] += h;
                xm[c] -= h;
                up[c] += h;
                um[c] -= h;
                let (fp, fm) = (m.step(&xp, &u, 0.2, integ), m.step(&xm, &u, 0.2, integ));
                let (gp, gm) = (m.step(&x, &up, 0.2, integ), m.step(&x, &um, 0.2, integ));
                for r in 0..3 {
                    assert!((a[r][c] - (fp[r] - fm[r]) / (2.0 * h)).abs() < 1e-7);
                    assert!((b[r][c] - (gp[r] - gm[r]) / (2.0 * h)).abs() < 1e-7);
                }
            }
        }
    }

    /// RK4 of the omni model is Simpson's rule on the exact displacement:
    /// Δp = R(θ + ωh/2)·h(2 + cos(ωh/2))/3·(v_x, v_y) (the tube's law relies on it).
    #[test]
    fn omni_rk4_displacement_is_closed_form() {
        let m = RobotModel::Omni3(omni());
        let (x, u, h) = ([0.2, 0.4, 0.7], [0.3, 2.5, -0.1], 0.2);
        let n = m.step(&x, &u, h, Integrator::Rk4);
        let (s, c) = (x[2] + u[1] * h / 2.0).sin_cos();
        let g = h * (2.0 + (u[1] * h / 2.0).cos()) / 3.0;
        assert!((n[0] - x[0] - g * (c * u[0] - s * u[2])).abs() < 1e-15);
        assert!((n[1] - x[1] - g * (s * u[0] + c * u[2])).abs() < 1e-15);
        assert!((n[2] - x[2] - u[1] * h).abs() < 1e-15);
    }

    #[test]
    fn omni_wheel_rows_bound_the_wheel_speeds() {
        let o = omni();
        // Pure rotation: every wheel turns at L ω / r.
        let w = o.wheel_speeds(&[0.0, 1.0, 0.0]);
        assert!(w.iter().all(|v| (v - 0.15 / 0.03).abs() < 1e-12), "{w:?}");
        // Pure lateral motion: wheel 1 (α = 0) takes it all, the others half, opposite.
        let w = o.wheel_speeds(&[0.0, 0.0, 0.3]);
        assert!(
            (w[0] - 10.0).abs() < 1e-12 && (w[1] + 5.0).abs() < 1e-12,
            "{w:?}"
        );
        let set = RobotModel::Omni3(o).input_set([-10.0, 10.0], [-100.0, 100.0]);
        // b = r ω_max = 0.6 m/s: the hexagon at ω = 0 reaches 2b/√3 along x; turning
        // while driving lets a robot go 4b/3 along a wheel's direction.
        assert!((set.max_speed() - 0.8).abs() < 1e-9, "{}", set.max_speed());
        let u = set.saturate([1.0, 0.0, 0.0]);
        assert!((u[0] - 0.6 / (3f64.sqrt() / 2.0)).abs() < 1e-12, "{u:?}");
        assert!(set.violation(&u) <= 1e-12);
        let box_only = RobotModel::Omni3(o).input_set([-0.3, 0.3], [-1.0, 1.0]);
        assert!((box_only.max_speed() - 0.3 * 2f64.sqrt()).abs() < 1e-9);
        let uni = RobotModel::Unicycle.input_set([0.0, 0.5], [-1.0, 1.0]);
        assert_eq!(uni.max_speed(), 0.5);
        assert_eq!(uni.saturate([0.7, f64::NAN, 0.2]), [0.5, 0.0, 0.0]);
    }

    #[test]
    fn angles_wrap_into_the_half_open_interval() {
        use std::f64::consts::PI;
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((nearest_angle(-3.0, 3.0) - (std::f64::consts::TAU - 3.0)).abs() < 1e-12);
    }
}
