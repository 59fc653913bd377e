//! Every agent's gains and plant, one column per parameter: a column is one value shared by every
//! agent (8 bytes at any N) or one value each. Agent i's [`Gains`] and [`PlantParams`] are read
//! from the columns at i, or precomputed once when every column is uniform. The plant's true
//! parameters theta are one column each, in the plant's layout ([`crate::plant::Plant::layout`]).
//!
//! Rules: the gains k_g, k_s, k_theta, k_beta, k_delta, alpha, sigma_theta, sigma_beta, delta_min
//! are >= 0, every mass > 0, every damping and drag >= 0, the disturbance's amplitude a and frequency
//! w finite (d_i(t) = a sin(w i t), [`crate::plant::disturbance`]).

use crate::error::{check_finite, check_non_negative, Error, Result};
use crate::law::Gains;
use crate::plant::{Plant, PlantParams};
use nalgebra::SVector;

/// One per-agent parameter: a single value shared by every agent (8 bytes at any N), or one each.
#[derive(Debug, Clone, PartialEq)]
pub enum PerAgent {
    /// every agent has this value
    Uniform(f64),
    /// agent i has `values[i]`
    Each(Vec<f64>),
}

impl PerAgent {
    /// A column from one value per agent, kept as one value when all are equal (bitwise).
    pub fn from_values(values: Vec<f64>) -> Self {
        match values.first() {
            Some(&first) if values.iter().all(|v| v.to_bits() == first.to_bits()) => PerAgent::Uniform(first),
            _ => PerAgent::Each(values),
        }
    }

    /// Agent i's value.
    #[inline(always)]
    pub fn at(&self, i: usize) -> f64 {
        match self {
            PerAgent::Uniform(v) => *v,
            PerAgent::Each(values) => values[i],
        }
    }

    fn len_for(&self, n: usize) -> usize {
        match self {
            PerAgent::Uniform(_) => n,
            PerAgent::Each(values) => values.len(),
        }
    }

    /// Checks every value against `rule`, naming `name[i]` for the first that fails.
    pub(crate) fn check(&self, name: &str, rule: fn(&str, f64) -> Result<f64>) -> Result<()> {
        match self {
            PerAgent::Uniform(v) => rule(name, *v).map(|_| ()),
            // The names are formatted only for an error: a million agents are checked here.
            PerAgent::Each(values) => match values.iter().position(|&v| rule("", v).is_err()) {
                Some(i) => rule(&format!("{name}[{i}]"), values[i]).map(|_| ()),
                None => Ok(()),
            },
        }
    }
}

/// The per-agent parameter columns: the gains and the disturbance ([`AgentParams::FIXED_NAMES`]),
/// and the plant's true theta, one column per parameter (`theta_names`), stored in P slots.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentParams<const P: usize = 2> {
    /// the columns of [`AgentParams::FIXED_NAMES`], in that order
    fixed: [PerAgent; 11],
    /// theta's columns (p <= P), in the plant's layout
    theta: Vec<PerAgent>,
    /// their names ("mass", "damping", "drag", per axis "mass_x", ...)
    theta_names: Vec<String>,
    /// every column uniform: the values of every agent, precomputed
    pub(super) uniform: Option<(Gains, PlantParams<f64, P>)>,
}

/// A column's value rule.
type Rule = fn(&str, f64) -> Result<f64>;

impl<const P: usize> AgentParams<P> {
    /// The names of the gains' and the disturbance's columns, in their order.
    pub const FIXED_NAMES: [&'static str; 11] = [
        "k_g",
        "k_s",
        "k_theta",
        "k_beta",
        "k_delta",
        "alpha",
        "sigma_theta",
        "sigma_beta",
        "delta_min",
        "disturbance_amplitude",
        "disturbance_frequency",
    ];

    /// The value rule of each fixed column: gains >= 0, disturbance finite.
    const FIXED_RULES: [Rule; 11] = [
        check_non_negative,
        check_non_negative,
        check_non_negative,
        check_non_negative,
        check_non_negative,
        check_non_negative,
        check_non_negative,
        check_non_negative,
        check_non_negative,
        check_finite,
        check_finite,
    ];

    /// Validates every column (one value each, or `n` values): the fixed ones in
    /// [`AgentParams::FIXED_NAMES`] order and theta's in `plant`'s layout (a mass > 0, a damping or
    /// drag >= 0), which must fit in P slots.
    pub fn for_plant<const D: usize>(
        fixed: Vec<PerAgent>,
        theta: Vec<PerAgent>,
        plant: &Plant<D>,
        n: usize,
    ) -> Result<Self> {
        plant.check_slots::<P>()?;
        let count = fixed.len();
        let Ok(fixed) = <[PerAgent; 11]>::try_from(fixed) else {
            return Err(Error::invalid("agent parameters", format!("{} columns", Self::FIXED_NAMES.len()), count));
        };
        let theta_names = plant.parameter_names();
        if theta.len() != theta_names.len() {
            return Err(Error::invalid("plant parameters", format!("{} columns", theta_names.len()), theta.len()));
        }
        let mut params = Self { fixed, theta, theta_names, uniform: None };
        for ((column, name), rule) in params.fixed.iter().zip(Self::FIXED_NAMES).zip(Self::FIXED_RULES) {
            if column.len_for(n) != n {
                return Err(Error::invalid(name, format!("one value or {n}, one per agent"), column.len_for(n)));
            }
            column.check(name, rule)?;
        }
        for (k, (column, name)) in params.theta.iter().zip(&params.theta_names).enumerate() {
            if column.len_for(n) != n {
                return Err(Error::invalid(name, format!("one value or {n}, one per agent"), column.len_for(n)));
            }
            column.check(name, plant.rule(k))?;
        }
        if params.columns().all(|c| matches!(c, PerAgent::Uniform(_))) {
            params.uniform = Some((params.gains_of(0), params.plant_of(0)));
        }
        Ok(params)
    }

    /// Every column, the fixed ones then theta's.
    fn columns(&self) -> impl Iterator<Item = &PerAgent> {
        self.fixed.iter().chain(&self.theta)
    }

    /// Every column's name, in [`AgentParams::columns`]'s order.
    fn names(&self) -> impl Iterator<Item = &str> {
        Self::FIXED_NAMES.iter().copied().chain(self.theta_names.iter().map(String::as_str))
    }

    /// The column called `name` (a gain, the disturbance's, or one of theta's).
    pub fn column(&self, name: &str) -> Option<&PerAgent> {
        self.names().position(|n| n == name).and_then(|k| self.columns().nth(k))
    }

    /// theta's column names, in its layout.
    pub fn theta_names(&self) -> &[String] {
        &self.theta_names
    }

    /// The name of the first column that holds other than `n` values (one value counts as `n`).
    pub(super) fn name_of_other_count(&self, n: usize) -> Option<String> {
        self.columns().zip(self.names()).find(|(c, _)| c.len_for(n) != n).map(|(_, name)| name.to_string())
    }

    fn gains_of(&self, i: usize) -> Gains {
        let f = &self.fixed;
        Gains {
            k_g: f[0].at(i),
            k_s: f[1].at(i),
            k_theta: f[2].at(i),
            k_beta: f[3].at(i),
            k_delta: f[4].at(i),
            alpha: f[5].at(i),
            sigma_theta: f[6].at(i),
            sigma_beta: f[7].at(i),
            delta_min: f[8].at(i),
        }
    }

    fn plant_of(&self, i: usize) -> PlantParams<f64, P> {
        let theta = &self.theta;
        PlantParams {
            theta: SVector::from_fn(|k, _| theta.get(k).map_or(0.0, |c| c.at(i))),
            disturbance_amplitude: self.fixed[9].at(i),
            disturbance_frequency: self.fixed[10].at(i),
        }
    }

    /// Agent i's gains and plant.
    #[inline(always)]
    pub fn agent(&self, i: usize) -> (Gains, PlantParams<f64, P>) {
        match &self.uniform {
            Some(both) => *both,
            None => (self.gains_of(i), self.plant_of(i)),
        }
    }

    /// Bytes held for per-agent columns (uniform ones cost nothing per agent).
    pub fn per_agent_bytes(&self) -> usize {
        self.columns().map(|c| if let PerAgent::Each(v) = c { 8 * v.len() } else { 0 }).sum()
    }
}

impl AgentParams {
    /// The columns of Appendix C's plant, in the order [`AgentParams::new`] takes them: the fixed
    /// columns ([`AgentParams::FIXED_NAMES`]) with theta = [mass, damping] before the disturbance's.
    pub const NAMES: [&'static str; 13] = {
        let fixed = Self::FIXED_NAMES;
        let mut names = [""; 13];
        let mut k = 0;
        while k < fixed.len() {
            // The disturbance's two columns come last, after theta's two.
            names[if k < 9 { k } else { k + 2 }] = fixed[k];
            k += 1;
        }
        names[9] = "mass";
        names[10] = "damping";
        names
    };

    /// Appendix C's plant's columns in [`AgentParams::NAMES`] order (theta = [mass, damping]),
    /// validated as [`AgentParams::for_plant`] does.
    pub fn new(columns: Vec<PerAgent>, n: usize) -> Result<Self> {
        let count = columns.len();
        if count != Self::NAMES.len() {
            return Err(Error::invalid("agent parameters", format!("{} columns", Self::NAMES.len()), count));
        }
        let mut fixed = columns;
        let theta: Vec<PerAgent> = fixed.drain(9..11).collect();
        Self::for_plant::<2>(fixed, theta, &Plant::SEED, n)
    }

    /// Columns from one [`Gains`] and one [`PlantParams`] per agent (Appendix C's plant).
    pub fn from_rows(gains: &[Gains], plant: &[PlantParams]) -> Result<Self> {
        Self::from_plant_rows(gains, plant, &Plant::<2>::SEED)
    }
}

impl<const P: usize> AgentParams<P> {
    /// Columns from one [`Gains`] and one [`PlantParams`] per agent, theta in `model`'s layout.
    pub fn from_plant_rows<const D: usize>(
        gains: &[Gains],
        plant: &[PlantParams<f64, P>],
        model: &Plant<D>,
    ) -> Result<Self> {
        if gains.len() != plant.len() {
            return Err(Error::invalid("mass", format!("{} values, one per agent", gains.len()), plant.len()));
        }
        let pick = |f: &dyn Fn(usize) -> f64| PerAgent::from_values((0..gains.len()).map(f).collect());
        let fixed = vec![
            pick(&|i| gains[i].k_g),
            pick(&|i| gains[i].k_s),
            pick(&|i| gains[i].k_theta),
            pick(&|i| gains[i].k_beta),
            pick(&|i| gains[i].k_delta),
            pick(&|i| gains[i].alpha),
            pick(&|i| gains[i].sigma_theta),
            pick(&|i| gains[i].sigma_beta),
            pick(&|i| gains[i].delta_min),
            pick(&|i| plant[i].disturbance_amplitude),
            pick(&|i| plant[i].disturbance_frequency),
        ];
        let theta = (0..model.parameter_count().min(P)).map(|k| pick(&|i| plant[i].theta[k])).collect();
        Self::for_plant(fixed, theta, model, gains.len())
    }
}
