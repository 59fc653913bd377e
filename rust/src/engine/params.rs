//! Every agent's gains and plant, one column per parameter: a column is one value shared by every
//! agent (8 bytes at any N) or one value each. Agent i's [`Gains`] and [`PlantParams`] are read
//! from the columns at i, or precomputed once when every column is uniform.
//!
//! Rules: the gains k_g, k_s, k_theta, k_beta, k_delta, alpha, sigma_theta, sigma_beta, delta_min
//! are >= 0, the mass M > 0, the damping eta >= 0, the disturbance's amplitude a and frequency w
//! finite (d_i(t) = a sin(w i t), [`crate::plant::disturbance`]).

use crate::error::{check_finite, check_non_negative, check_positive, Error, Result};
use crate::law::Gains;
use crate::plant::PlantParams;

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

/// The per-agent parameter columns, one named field each; [`AgentParams::NAMES`] is their order
/// everywhere else (bindings, Python, saved files).
#[derive(Debug, Clone, PartialEq)]
pub struct AgentParams {
    k_g: PerAgent,
    k_s: PerAgent,
    k_theta: PerAgent,
    k_beta: PerAgent,
    k_delta: PerAgent,
    alpha: PerAgent,
    sigma_theta: PerAgent,
    sigma_beta: PerAgent,
    delta_min: PerAgent,
    mass: PerAgent,
    damping: PerAgent,
    disturbance_amplitude: PerAgent,
    disturbance_frequency: PerAgent,
    /// every column uniform: the values of every agent, precomputed
    pub(super) uniform: Option<(Gains, PlantParams)>,
}

/// A column's value rule.
type Rule = fn(&str, f64) -> Result<f64>;

impl AgentParams {
    /// The parameters' names, the column order everywhere (bindings, Python, saved files).
    pub const NAMES: [&'static str; 13] = [
        "k_g",
        "k_s",
        "k_theta",
        "k_beta",
        "k_delta",
        "alpha",
        "sigma_theta",
        "sigma_beta",
        "delta_min",
        "mass",
        "damping",
        "disturbance_amplitude",
        "disturbance_frequency",
    ];

    /// The value rule of each column, in [`AgentParams::NAMES`] order: gains >= 0, mass > 0,
    /// damping >= 0, disturbance finite.
    const RULES: [Rule; 13] = [
        check_non_negative,
        check_non_negative,
        check_non_negative,
        check_non_negative,
        check_non_negative,
        check_non_negative,
        check_non_negative,
        check_non_negative,
        check_non_negative,
        check_positive,
        check_non_negative,
        check_finite,
        check_finite,
    ];

    /// Validates every column (one value each, or `n` values, in [`AgentParams::NAMES`] order)
    /// against its rule.
    pub fn new(columns: Vec<PerAgent>, n: usize) -> Result<Self> {
        let count = columns.len();
        let Ok(columns) = <[PerAgent; 13]>::try_from(columns) else {
            return Err(Error::invalid("agent parameters", format!("{} columns", Self::NAMES.len()), count));
        };
        let [k_g, k_s, k_theta, k_beta, k_delta, alpha, sigma_theta, sigma_beta, delta_min, mass, damping, disturbance_amplitude, disturbance_frequency] =
            columns;
        let mut params = Self {
            k_g,
            k_s,
            k_theta,
            k_beta,
            k_delta,
            alpha,
            sigma_theta,
            sigma_beta,
            delta_min,
            mass,
            damping,
            disturbance_amplitude,
            disturbance_frequency,
            uniform: None,
        };
        for ((column, name), rule) in params.columns().into_iter().zip(Self::NAMES).zip(Self::RULES) {
            if column.len_for(n) != n {
                return Err(Error::invalid(name, format!("one value or {n}, one per agent"), column.len_for(n)));
            }
            column.check(name, rule)?;
        }
        if params.columns().iter().all(|c| matches!(c, PerAgent::Uniform(_))) {
            params.uniform = Some((params.gains_of(0), params.plant_of(0)));
        }
        Ok(params)
    }

    /// Columns from one [`Gains`] and one [`PlantParams`] per agent.
    pub fn from_rows(gains: &[Gains], plant: &[PlantParams]) -> Result<Self> {
        if gains.len() != plant.len() {
            return Err(Error::invalid("mass", format!("{} values, one per agent", gains.len()), plant.len()));
        }
        let pick = |f: &dyn Fn(usize) -> f64| PerAgent::from_values((0..gains.len()).map(f).collect());
        let columns = vec![
            pick(&|i| gains[i].k_g),
            pick(&|i| gains[i].k_s),
            pick(&|i| gains[i].k_theta),
            pick(&|i| gains[i].k_beta),
            pick(&|i| gains[i].k_delta),
            pick(&|i| gains[i].alpha),
            pick(&|i| gains[i].sigma_theta),
            pick(&|i| gains[i].sigma_beta),
            pick(&|i| gains[i].delta_min),
            pick(&|i| plant[i].mass),
            pick(&|i| plant[i].damping),
            pick(&|i| plant[i].disturbance_amplitude),
            pick(&|i| plant[i].disturbance_frequency),
        ];
        Self::new(columns, gains.len())
    }

    /// The columns in [`AgentParams::NAMES`] order.
    fn columns(&self) -> [&PerAgent; 13] {
        [
            &self.k_g,
            &self.k_s,
            &self.k_theta,
            &self.k_beta,
            &self.k_delta,
            &self.alpha,
            &self.sigma_theta,
            &self.sigma_beta,
            &self.delta_min,
            &self.mass,
            &self.damping,
            &self.disturbance_amplitude,
            &self.disturbance_frequency,
        ]
    }

    /// The column called `name`.
    pub fn column(&self, name: &str) -> Option<&PerAgent> {
        Self::NAMES.iter().position(|&n| n == name).map(|k| self.columns()[k])
    }

    /// The name of the first column that holds other than `n` values (one value counts as `n`).
    pub(super) fn name_of_other_count(&self, n: usize) -> Option<&'static str> {
        self.columns().iter().zip(Self::NAMES).find(|(c, _)| c.len_for(n) != n).map(|(_, name)| name)
    }

    fn gains_of(&self, i: usize) -> Gains {
        Gains {
            k_g: self.k_g.at(i),
            k_s: self.k_s.at(i),
            k_theta: self.k_theta.at(i),
            k_beta: self.k_beta.at(i),
            k_delta: self.k_delta.at(i),
            alpha: self.alpha.at(i),
            sigma_theta: self.sigma_theta.at(i),
            sigma_beta: self.sigma_beta.at(i),
            delta_min: self.delta_min.at(i),
        }
    }

    fn plant_of(&self, i: usize) -> PlantParams {
        PlantParams {
            mass: self.mass.at(i),
            damping: self.damping.at(i),
            disturbance_amplitude: self.disturbance_amplitude.at(i),
            disturbance_frequency: self.disturbance_frequency.at(i),
        }
    }

    /// Agent i's gains and plant.
    #[inline(always)]
    pub fn agent(&self, i: usize) -> (Gains, PlantParams) {
        match &self.uniform {
            Some(both) => *both,
            None => (self.gains_of(i), self.plant_of(i)),
        }
    }

    /// Bytes held for per-agent columns (uniform ones cost nothing per agent).
    pub fn per_agent_bytes(&self) -> usize {
        self.columns().iter().map(|c| if let PerAgent::Each(v) = c { 8 * v.len() } else { 0 }).sum()
    }
}
