//! The plants behind one abstraction: their parameter layout, regressor Y, mass matrix M(x) and
//! dynamics, evaluated lane by lane (`R` = [`Lanes`](crate::lanes::Lanes)) in the engine's fused
//! passes. The plant is chosen once per closed loop; a pass branches on it once per block, never per
//! robot, and the default plant does exactly Appendix C's arithmetic (bitwise the seed's results).
//!
//! Every plant's regressor is three vectors, the columns of Y that multiply the mass, damping and
//! drag parameters ([`Regressor`]): with isotropic parameters Y theta = y_m m + y_eta eta + y_c c and
//! Y^T s = [y_m . s, y_eta . s, y_c . s]; per axis (theta = [m_1..m_n, eta_1..eta_n, c_1..c_n]),
//! (Y theta)_k = y_m,k m_k + y_eta,k eta_k + y_c,k c_k and Y^T s = [y_m,k s_k, y_eta,k s_k, y_c,k s_k].
//!
//! - [`Plant::MassDamper`]: M = diag(m), D(x') = diag(eta + c |x'|), g = -M a (gravity a), C = 0:
//!   y_m = xr'' - a, y_eta = xr', y_c = |x'| xr'.
//! - [`Plant::Terrain`]: 2-D robots on z = h(x), h = sum_k a_k exp(-|x - c_k|^2 / (2 w_k^2)), with
//!   M(x) = m (I + grad h grad h^T), C(x, x') = m grad h (H_h x')^T, D = eta I,
//!   g(x) = m a0 grad h: y_m = (I + grad h grad h^T) xr'' + grad h (x'^T H_h xr') + a0 grad h,
//!   y_eta = xr'.
//!
//! The arithmetic of each family lives in its own module ([`super::mass_damper`], [`super::terrain`]),
//! with the structure as arguments; [`Plant`] passes its fields at run time.
//!
//! Theory: docs/theory.md, section 19.

pub use super::terrain::{terrain_at, Hill};
use crate::error::{Error, Result};
use crate::lanes::{dot, Real};
use nalgebra::SVector;

/// The robots' plant (the seed's eq. (1)): which M(x), C, D, g and Y, and theta's layout.
#[derive(Debug, Clone, PartialEq)]
pub enum Plant<const D: usize> {
    /// M = diag(m), D(x') = diag(eta + c |x'|), g = -M a: Appendix C's M x'' + eta x' when isotropic
    /// without drag or gravity.
    MassDamper {
        /// one mass, damping (and drag) per axis, each estimated
        per_axis: bool,
        /// the quadratic drag force c |x'| x' (c estimated)
        drag: bool,
        /// a, the gravitational acceleration on every robot (None: none)
        gravity: Option<SVector<f64, D>>,
    },
    /// 2-D ground robots on the terrain z = h(x), theta = [m, eta].
    Terrain {
        /// the hills of h
        hills: Vec<Hill>,
        /// a0, the gravitational acceleration along -z. Unit: m/s^2.
        gravity: f64,
    },
}

/// How many parameters of each group theta holds: [mass, damping, drag].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// 1 or n
    pub mass: usize,
    /// 1 or n
    pub damping: usize,
    /// 0, 1 or n
    pub drag: usize,
}

impl Layout {
    /// p, the number of parameters.
    pub fn count(&self) -> usize {
        self.mass + self.damping + self.drag
    }

    /// The groups in theta's order: (name, count).
    pub fn groups(&self) -> [(&'static str, usize); 3] {
        [("mass", self.mass), ("damping", self.damping), ("drag", self.drag)]
    }
}

/// The columns of Y multiplying the mass, damping and drag parameters (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Regressor<R, const D: usize> {
    /// y_m
    pub mass: SVector<R, D>,
    /// y_eta
    pub damping: SVector<R, D>,
    /// y_c (zero without drag)
    pub drag: SVector<R, D>,
}

/// theta[k], or 0 past its P slots (never reached for a plant that fits: checked once by
/// [`Plant::check_slots`]; with P and k known when compiled, this is a plain load).
#[inline(always)]
pub(super) fn slot<R: Real, const P: usize>(theta: &SVector<R, P>, k: usize) -> R {
    if k < P {
        theta[k]
    } else {
        R::zero()
    }
}

/// Writes `value` to out[k] when k < P.
#[inline(always)]
fn set_slot<R: Real, const P: usize>(out: &mut SVector<R, P>, k: usize, value: R) {
    if k < P {
        out[k] = value;
    }
}

impl<const D: usize> Plant<D> {
    /// Appendix C's plant M x'' + eta x', theta = [M, eta] (the default).
    pub const SEED: Plant<D> = Plant::MassDamper { per_axis: false, drag: false, gravity: None };

    /// A mass-damper plant; `gravity` (if given) has n finite components.
    pub fn mass_damper(per_axis: bool, drag: bool, gravity: Option<&[f64]>) -> Result<Self> {
        let gravity = match gravity {
            None => None,
            Some(a) => {
                if a.len() != D {
                    return Err(Error::invalid("gravity", format!("None or {D} components (the dimension)"), a.len()));
                }
                if let Some(k) = a.iter().position(|g| crate::error::check_finite("", *g).is_err()) {
                    return Err(Error::invalid(format!("gravity[{k}]"), "a finite number", a[k]));
                }
                Some(SVector::from_column_slice(a))
            }
        };
        Ok(Plant::MassDamper { per_axis, drag, gravity })
    }

    /// Ground robots on the hills' terrain (2-D only): finite heights and centres, widths > 0, a
    /// finite gravity.
    pub fn terrain(hills: Vec<Hill>, gravity: f64) -> Result<Self> {
        if D != 2 {
            return Err(Error::invalid(
                "hills",
                "a 2-D swarm (the terrain is z = h(x) over the plane)",
                format!("{D}-D"),
            ));
        }
        for (k, hill) in hills.iter().enumerate() {
            crate::error::check_finite(&format!("hills[{k}] height"), hill.height)?;
            crate::error::check_finite(&format!("hills[{k}] centre x"), hill.center[0])?;
            crate::error::check_finite(&format!("hills[{k}] centre y"), hill.center[1])?;
            crate::error::check_positive(&format!("hills[{k}] width"), hill.width)?;
        }
        crate::error::check_finite("gravity", gravity)?;
        Ok(Plant::Terrain { hills, gravity })
    }

    /// Whether this is Appendix C's plant (the default).
    pub fn is_seed(&self) -> bool {
        *self == Self::SEED
    }

    /// theta's layout.
    pub fn layout(&self) -> Layout {
        match self {
            Plant::MassDamper { per_axis, drag, .. } => {
                let k = if *per_axis { D } else { 1 };
                Layout { mass: k, damping: k, drag: if *drag { k } else { 0 } }
            }
            Plant::Terrain { .. } => Layout { mass: 1, damping: 1, drag: 0 },
        }
    }

    /// p = theta's length.
    pub fn parameter_count(&self) -> usize {
        self.layout().count()
    }

    /// The name of each of theta's parameters: "mass", "damping", "drag", or per axis "mass_x",
    /// "mass_y", ("mass_z"), ...
    pub fn parameter_names(&self) -> Vec<String> {
        let axes = ["x", "y", "z"];
        let mut names = vec![];
        for (group, count) in self.layout().groups() {
            if count == 1 {
                names.push(group.to_string());
            } else {
                names.extend((0..count).map(|k| format!("{group}_{}", axes[k])));
            }
        }
        names
    }

    /// The value rule of theta's parameter k: a mass > 0, a damping or drag >= 0.
    pub fn rule(&self, k: usize) -> fn(&str, f64) -> Result<f64> {
        if k < self.layout().mass {
            crate::error::check_positive
        } else {
            crate::error::check_non_negative
        }
    }

    /// Err unless theta's p parameters fit in P slots.
    pub fn check_slots<const P: usize>(&self) -> Result<()> {
        let p = self.parameter_count();
        if p > P {
            return Err(Error::invalid("plant", format!("at most {P} parameters in this state"), p));
        }
        Ok(())
    }

    /// Y's columns at (x, x', xr', xr'') (see the module doc).
    #[inline(always)]
    pub fn regressor<R: Real>(
        &self,
        x: &SVector<R, D>,
        v: &SVector<R, D>,
        xr_dot: &SVector<R, D>,
        xr_ddot: &SVector<R, D>,
    ) -> Regressor<R, D> {
        match self {
            Plant::MassDamper { drag, gravity, .. } => {
                super::mass_damper::regressor(*drag, gravity.as_ref(), v, xr_dot, xr_ddot)
            }
            Plant::Terrain { hills, gravity } => super::terrain::regressor(hills, *gravity, x, v, xr_dot, xr_ddot),
        }
    }

    /// Y theta from Y's columns.
    #[inline(always)]
    pub fn product<R: Real, const P: usize>(&self, y: &Regressor<R, D>, theta: &SVector<R, P>) -> SVector<R, D> {
        let layout = self.layout();
        product(layout.mass != 1, layout.drag != 0, y, theta)
    }

    /// Y^T s from Y's columns (the unused slots 0).
    #[inline(always)]
    pub fn transpose_product<R: Real, const P: usize>(&self, y: &Regressor<R, D>, s: &SVector<R, D>) -> SVector<R, P> {
        let layout = self.layout();
        transpose_product(layout.mass != 1, layout.drag != 0, y, s)
    }

    /// x'' = M(x)^-1 (tau - C(x, x') x' - D(x, x') x' - g(x) - tau_d) of the true plant theta, with
    /// tau_d = d 1_n.
    #[inline(always)]
    pub fn acceleration<R: Real, const P: usize>(
        &self,
        theta: &SVector<R, P>,
        x: &SVector<R, D>,
        v: &SVector<R, D>,
        tau: &SVector<R, D>,
        disturbance: R,
    ) -> SVector<R, D> {
        match self {
            Plant::MassDamper { per_axis, drag, gravity } => {
                super::mass_damper::acceleration(*per_axis, *drag, gravity.as_ref(), theta, v, tau, disturbance)
            }
            Plant::Terrain { hills, gravity } => {
                super::terrain::acceleration(hills, *gravity, theta, x, v, tau, disturbance)
            }
        }
    }

    /// s^T M(x) s / 2 of the true plant theta (the Lyapunov function's kinetic term).
    pub fn kinetic<const P: usize>(&self, theta: &SVector<f64, P>, x: &SVector<f64, D>, s: &SVector<f64, D>) -> f64 {
        match self {
            Plant::MassDamper { per_axis: false, .. } => 0.5 * slot(theta, 0) * s.norm_squared(),
            Plant::MassDamper { per_axis: true, .. } => 0.5 * (0..D).map(|k| slot(theta, k) * s[k] * s[k]).sum::<f64>(),
            Plant::Terrain { hills, .. } => {
                let (_, grad, _) = terrain_at(hills, x);
                0.5 * slot(theta, 0) * (s.norm_squared() + grad.dot(s).powi(2))
            }
        }
    }

    /// The potential energy of gravity at x: -m . (a x) for a mass-damper (per axis: -sum_k m_k a_k
    /// x_k), m a0 h(x) on the terrain; 0 without gravity.
    pub fn potential_energy<const P: usize>(&self, theta: &SVector<f64, P>, x: &SVector<f64, D>) -> f64 {
        match self {
            Plant::MassDamper { gravity: None, .. } => 0.0,
            Plant::MassDamper { per_axis, gravity: Some(a), .. } => {
                -(0..D).map(|k| slot(theta, if *per_axis { k } else { 0 }) * a[k] * x[k]).sum::<f64>()
            }
            Plant::Terrain { hills, gravity } => slot(theta, 0) * gravity * terrain_at(hills, x).0,
        }
    }
}

/// Y theta from Y's columns: isotropic y_m m + y_eta eta (+ y_c c), or per axis
/// (Y theta)_k = y_m,k m_k + y_eta,k eta_k (+ y_c,k c_k).
#[inline(always)]
pub(super) fn product<R: Real, const D: usize, const P: usize>(
    per_axis: bool,
    drag: bool,
    y: &Regressor<R, D>,
    theta: &SVector<R, P>,
) -> SVector<R, D> {
    if !per_axis {
        let out = y.mass * slot(theta, 0) + y.damping * slot(theta, 1);
        if drag {
            out + y.drag * slot(theta, 2)
        } else {
            out
        }
    } else {
        SVector::from_fn(|k, _| {
            let out = y.mass[k] * slot(theta, k) + y.damping[k] * slot(theta, D + k);
            if drag {
                out + y.drag[k] * slot(theta, 2 * D + k)
            } else {
                out
            }
        })
    }
}

/// Y^T s from Y's columns (the unused slots 0): [y_m . s, y_eta . s (, y_c . s)], or per axis
/// [y_m,k s_k, y_eta,k s_k (, y_c,k s_k)].
#[inline(always)]
pub(super) fn transpose_product<R: Real, const D: usize, const P: usize>(
    per_axis: bool,
    drag: bool,
    y: &Regressor<R, D>,
    s: &SVector<R, D>,
) -> SVector<R, P> {
    let mut out: SVector<R, P> = crate::lanes::zeros();
    if !per_axis {
        set_slot(&mut out, 0, dot(&y.mass, s));
        set_slot(&mut out, 1, dot(&y.damping, s));
        if drag {
            set_slot(&mut out, 2, dot(&y.drag, s));
        }
    } else {
        for k in 0..D {
            set_slot(&mut out, k, y.mass[k] * s[k]);
            set_slot(&mut out, D + k, y.damping[k] * s[k]);
            if drag {
                set_slot(&mut out, 2 * D + k, y.drag[k] * s[k]);
            }
        }
    }
    out
}

/// The plant's structure as the law reads it: Y's columns, Y theta, Y^T s and the true plant's
/// x'' = M(x)^-1 (tau - C x' - D x' - g - tau_d). Implemented by a [`Plant`] chosen at run time and by
/// the kinds known when compiled ([`MassDamper`](super::MassDamper), [`Terrain`](super::Terrain)):
/// the engine picks one once per chunk, so a kernel of one kind of plant has none of the other
/// plants' branches in it. Both call the same arithmetic (bitwise the same results).
pub trait Model<const D: usize>: Copy {
    /// Y's columns at (x, x', xr', xr''), see [`Plant::regressor`].
    fn regressor<R: Real>(
        self,
        x: &SVector<R, D>,
        v: &SVector<R, D>,
        xr_dot: &SVector<R, D>,
        xr_ddot: &SVector<R, D>,
    ) -> Regressor<R, D>;
    /// Y theta, see [`Plant::product`].
    fn product<R: Real, const P: usize>(self, y: &Regressor<R, D>, theta: &SVector<R, P>) -> SVector<R, D>;
    /// Y^T s, see [`Plant::transpose_product`].
    fn transpose_product<R: Real, const P: usize>(self, y: &Regressor<R, D>, s: &SVector<R, D>) -> SVector<R, P>;
    /// x'' of the true plant theta, see [`Plant::acceleration`].
    fn acceleration<R: Real, const P: usize>(
        self,
        theta: &SVector<R, P>,
        x: &SVector<R, D>,
        v: &SVector<R, D>,
        tau: &SVector<R, D>,
        disturbance: R,
    ) -> SVector<R, D>;
}

impl<const D: usize> Model<D> for &Plant<D> {
    #[inline(always)]
    fn regressor<R: Real>(
        self,
        x: &SVector<R, D>,
        v: &SVector<R, D>,
        xr_dot: &SVector<R, D>,
        xr_ddot: &SVector<R, D>,
    ) -> Regressor<R, D> {
        Plant::regressor(self, x, v, xr_dot, xr_ddot)
    }
    #[inline(always)]
    fn product<R: Real, const P: usize>(self, y: &Regressor<R, D>, theta: &SVector<R, P>) -> SVector<R, D> {
        Plant::product(self, y, theta)
    }
    #[inline(always)]
    fn transpose_product<R: Real, const P: usize>(self, y: &Regressor<R, D>, s: &SVector<R, D>) -> SVector<R, P> {
        Plant::transpose_product(self, y, s)
    }
    #[inline(always)]
    fn acceleration<R: Real, const P: usize>(
        self,
        theta: &SVector<R, P>,
        x: &SVector<R, D>,
        v: &SVector<R, D>,
        tau: &SVector<R, D>,
        disturbance: R,
    ) -> SVector<R, D> {
        Plant::acceleration(self, theta, x, v, tau, disturbance)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lanes::Lanes;
    use nalgebra::{Vector2, Vector3};

    fn hills() -> Vec<Hill> {
        vec![
            Hill { height: 0.8, center: [0.3, -0.2], width: 0.7 },
            Hill { height: -0.4, center: [-0.5, 0.6], width: 1.1 },
        ]
    }

    /// grad h and H_h against central differences of h and grad h.
    #[test]
    fn terrain_derivatives_match_finite_differences() {
        let hills = hills();
        let x = Vector2::new(0.1, 0.25);
        let (_, grad, hess) = terrain_at(&hills, &x);
        let e = 1e-6;
        for k in 0..2 {
            let mut up = x;
            up[k] += e;
            let mut down = x;
            down[k] -= e;
            let (hu, gu, _) = terrain_at(&hills, &up);
            let (hd, gd, _) = terrain_at(&hills, &down);
            assert!(((hu - hd) / (2.0 * e) - grad[k]).abs() < 1e-8, "grad {k}");
            for r in 0..2 {
                assert!(((gu[r] - gd[r]) / (2.0 * e) - hess[(r, k)]).abs() < 1e-8, "hess {r} {k}");
            }
        }
    }

    /// The regressor identity Y(x, x', x', x'') theta = M x'' + C x' + D x' + g for x'' the plant's
    /// acceleration under tau with no disturbance, for every plant: tau = Y theta.
    #[test]
    fn regressor_identity_holds_for_every_plant() {
        let plants3 = [
            Plant::<3>::SEED,
            Plant::mass_damper(true, false, None).unwrap(),
            Plant::mass_damper(false, true, Some(&[0.0, 0.0, -9.81])).unwrap(),
            Plant::mass_damper(true, true, Some(&[0.1, 0.2, -9.81])).unwrap(),
        ];
        let theta = SVector::<f64, 9>::from_fn(|k, _| 0.7 + 0.13 * k as f64);
        let x = Vector3::new(0.3, -0.1, 0.5);
        let v = Vector3::new(0.4, -0.7, 0.2);
        let tau = Vector3::new(1.3, -0.2, 0.9);
        for plant in &plants3 {
            let a = plant.acceleration(&theta, &x, &v, &tau, 0.0);
            let y = plant.regressor(&x, &v, &v, &a);
            let back = plant.product(&y, &theta);
            assert!((back - tau).amax() < 1e-12, "{plant:?}: {back} vs {tau}");
        }
        let terrain = Plant::<2>::terrain(hills(), 9.81).unwrap();
        let theta2 = Vector2::new(1.7, 0.3);
        let (x, v, tau) = (Vector2::new(0.1, 0.2), Vector2::new(-0.3, 0.8), Vector2::new(0.5, -1.5));
        let a = terrain.acceleration(&theta2, &x, &v, &tau, 0.0);
        let back = terrain.product(&terrain.regressor(&x, &v, &v, &a), &theta2);
        assert!((back - tau).amax() < 1e-12, "terrain: {back} vs {tau}");
    }

    /// Y^T s is the transpose of Y theta: s . (Y theta) = theta . (Y^T s).
    #[test]
    fn transpose_product_is_the_transpose() {
        let plant = Plant::<3>::mass_damper(true, true, Some(&[0.1, 0.2, -9.81])).unwrap();
        let theta = SVector::<f64, 9>::from_fn(|k, _| 0.5 - 0.11 * k as f64);
        let (x, v, xr, xrr, s) = (
            Vector3::new(0.1, 0.2, 0.3),
            Vector3::new(0.3, -0.2, 0.1),
            Vector3::new(-0.4, 0.5, 0.6),
            Vector3::new(0.7, -0.8, 0.9),
            Vector3::new(0.2, 0.1, -0.3),
        );
        let y = plant.regressor(&x, &v, &xr, &xrr);
        let lhs = s.dot(&plant.product(&y, &theta));
        let rhs = theta.dot(&plant.transpose_product::<f64, 9>(&y, &s));
        assert!((lhs - rhs).abs() < 1e-12);
    }

    /// One model's four terms at pseudo-random states (masses > 0), as bits, in f64 and in 4 lanes.
    fn terms<const D: usize, const P: usize, M: Model<D>>(model: M, seed: u64) -> Vec<u64> {
        let mut state = seed;
        let mut next = move || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let mut bits = vec![];
        for _ in 0..16 {
            let mut vector = || SVector::<f64, D>::from_fn(|_, _| next());
            let (x, v, xr, xrr, tau) = (vector(), vector(), vector(), vector(), vector());
            let theta = SVector::<f64, P>::from_fn(|_, _| 0.2 + next().abs());
            let y = model.regressor(&x, &v, &xr, &xrr);
            let terms = [model.product(&y, &theta), model.acceleration(&theta, &x, &v, &tau, 0.3)];
            bits.extend(terms.iter().flat_map(|t| t.iter().map(|z| z.to_bits())));
            bits.extend(model.transpose_product::<f64, P>(&y, &v).iter().map(|z| z.to_bits()));
            // The same states in lane 2 of four, the other lanes shifted.
            let lanes = |u: &SVector<f64, D>| u.map(|z| Lanes::<4>::from_fn(|l| z + (l as f64 - 2.0) * 0.125));
            let theta4 = theta.map(|z| Lanes::<4>::from_fn(|l| z + l as f64 * 0.0625));
            let (x4, v4, xr4, xrr4, tau4) = (lanes(&x), lanes(&v), lanes(&xr), lanes(&xrr), lanes(&tau));
            let y4 = model.regressor(&x4, &v4, &xr4, &xrr4);
            let d4 = Lanes::<4>::from_fn(|l| 0.3 - l as f64 * 0.01);
            for t in [
                model.product(&y4, &theta4).as_slice().to_vec(),
                model.transpose_product::<Lanes<4>, P>(&y4, &v4).as_slice().to_vec(),
                model.acceleration(&theta4, &x4, &v4, &tau4, d4).as_slice().to_vec(),
            ] {
                bits.extend(t.iter().flat_map(|z| z.0.map(f64::to_bits)));
            }
        }
        bits
    }

    /// The kernels compiled for one kind of plant ([`MassDamper`], [`Terrain`]) do the general
    /// `&Plant` model's arithmetic bit for bit: the same terms at the same states, in f64 and lanes.
    #[test]
    fn each_kind_gives_the_general_plants_bits() {
        use crate::plant::{MassDamper, Terrain};
        fn both<const D: usize, const P: usize, const G: bool>(gravity: Option<&[f64]>) {
            type Kind<const D: usize, const P: usize, const G: bool> = MassDamper<D, P, G>;
            let plant = Plant::<D>::mass_damper(Kind::<D, P, G>::PER_AXIS, Kind::<D, P, G>::DRAG, gravity).unwrap();
            assert_eq!(plant.parameter_count(), P, "{plant:?}");
            let kind = Kind::<D, P, G> { gravity: gravity.map_or(SVector::zeros(), SVector::from_column_slice) };
            assert_eq!(terms::<D, P, _>(kind, 7), terms::<D, P, _>(&plant, 7), "{plant:?}");
        }
        both::<2, 2, false>(None);
        both::<2, 3, true>(Some(&[0.5, -9.81]));
        both::<2, 4, false>(None);
        both::<2, 6, true>(Some(&[0.5, -9.81]));
        both::<3, 2, true>(Some(&[0.0, 0.0, -9.81]));
        both::<3, 3, false>(None);
        both::<3, 6, true>(Some(&[0.1, 0.2, -9.81]));
        both::<3, 9, false>(None);
        let plant = Plant::<2>::terrain(hills(), 9.81).unwrap();
        let Plant::Terrain { hills, gravity } = &plant else { unreachable!() };
        let kind = Terrain { hills, gravity: *gravity };
        assert_eq!(terms::<2, 2, _>(kind, 11), terms::<2, 2, _>(&plant, 11));
    }

    /// Bad plants are refused naming the argument.
    #[test]
    fn bad_plants_are_refused() {
        let e = Plant::<3>::mass_damper(false, false, Some(&[0.0, -9.81])).unwrap_err().to_string();
        assert!(e.starts_with("gravity:"), "{e}");
        let e = Plant::<3>::terrain(hills(), 9.81).unwrap_err().to_string();
        assert!(e.starts_with("hills:"), "{e}");
        let e = Plant::<2>::terrain(vec![Hill { height: 1.0, center: [0.0, 0.0], width: 0.0 }], 9.81)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("hills[0] width"), "{e}");
        assert!(Plant::<2>::mass_damper(true, true, None).unwrap().check_slots::<4>().is_err());
    }
}
