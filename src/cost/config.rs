//! TOML configuration of a [`CostStack`]: a list of `[[cost]]` tables, one per term (schema
//! on [`CostConfig`]).

use super::stack::CostStack;
use super::terms::{
    ControlTermConfig, CorridorCentre, CorridorTerm, CorridorTermConfig, EffortTerm, FootprintTerm,
    FootprintTermConfig, GoalTerm, GoalTermConfig, ObstacleTerm, ObstacleTermConfig, PaperTerm,
    PathTerm, PathTermConfig, SmoothnessTerm,
};
use super::{PathCostParams, Polyline};
use crate::dynamics::State;
use crate::error::{Error, Result};
use crate::world::Costmap;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;

/// Most terms a cost list may hold.
pub const MAX_COST_TERMS: usize = 32;

/// One `[[cost]]` entry: the term's `kind` and its fields.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum CostTermConfig {
    /// The paper's J as one term ([`PaperTerm`]); fields of [`PathCostParams`].
    Paper(PathCostParams),
    /// Goal norm, terminal term and goal-tolerance stop ([`GoalTerm`]).
    Goal(GoalTermConfig),
    /// Costmap cost with J's collision rule ([`ObstacleTerm`]).
    Obstacle(ObstacleTermConfig),
    /// Rectangle footprint as circles against the distance field ([`FootprintTerm`]).
    Footprint(FootprintTermConfig),
    /// Reference polyline following and progress ([`PathTerm`]).
    Path(PathTermConfig),
    /// Control effort, sum of weighted u^2 ([`EffortTerm`]).
    Effort(ControlTermConfig),
    /// Control smoothness, sum of weighted (u_t - u_{t-1})^2 ([`SmoothnessTerm`]).
    Smoothness(ControlTermConfig),
    /// Lane band around a centre line ([`CorridorTerm`]).
    Corridor(CorridorTermConfig),
}

impl CostTermConfig {
    /// The `kind` string.
    pub fn kind(&self) -> &'static str {
        match self {
            CostTermConfig::Paper(_) => "paper",
            CostTermConfig::Goal(_) => "goal",
            CostTermConfig::Obstacle(_) => "obstacle",
            CostTermConfig::Footprint(_) => "footprint",
            CostTermConfig::Path(_) => "path",
            CostTermConfig::Effort(_) => "effort",
            CostTermConfig::Smoothness(_) => "smoothness",
            CostTermConfig::Corridor(_) => "corridor",
        }
    }

    /// Check the fields (not the polyline files); `field` names the entry, e.g. `cost[2]`.
    pub fn validate(&self, field: &str) -> Result<()> {
        match self {
            CostTermConfig::Paper(p) => p.validate().map_err(|e| match e {
                Error::Config { field: f, message } => Error::Config {
                    field: f.replacen("cost", field, 1),
                    message,
                },
                e => e,
            }),
            CostTermConfig::Goal(c) => c.validate(field),
            CostTermConfig::Obstacle(c) => c.validate(field),
            CostTermConfig::Footprint(c) => c.validate(field),
            CostTermConfig::Path(c) => c.validate(field),
            CostTermConfig::Effort(c) | CostTermConfig::Smoothness(c) => c.validate(field),
            CostTermConfig::Corridor(c) => c.validate(field),
        }
    }

    /// Resolve a relative polyline `file` against `base`.
    pub fn rebase(&mut self, base: &Path) {
        match self {
            CostTermConfig::Path(c) => c.rebase(base),
            CostTermConfig::Corridor(c) => c.rebase(base),
            _ => {}
        }
    }
}

/// The cost as a list of terms; the default is the paper's J (one `paper` term with
/// [`PathCostParams::default`]). Deserialises from a sequence of [`CostTermConfig`] (TOML
/// `[[cost]]` entries) or, for old configs, from a map of [`PathCostParams`] fields (a
/// `[cost]` table, read as one `paper` term). Serialises as the sequence. The rules that
/// combine the terms are on [`CostStack`].
///
/// # Schema
///
/// ```toml
/// [[cost]]
/// kind = "goal"            # weight, weights = { x, y, heading }, terminal_weight, tolerance,
///                          # heading_tolerance_deg, stop_at_goal, include_initial
/// [[cost]]
/// kind = "obstacle"        # weight, collision_cost, include_initial
/// [[cost]]
/// kind = "footprint"       # weight, collision_cost, length, width, center_offset, circles,
///                          # padding, clearance, cost_scaling, max_inflated, include_initial
/// [[cost]]
/// kind = "path"            # file = "ref.csv" | points = [[x, y], ...]; weight,
/// file = "ref.csv"         # progress_weight, include_initial
/// [[cost]]
/// kind = "effort"          # weights = [per control dimension]
/// weights = [0.1]
/// [[cost]]
/// kind = "smoothness"      # weights = [per control dimension]
/// weights = [1.0]
/// [[cost]]
/// kind = "corridor"        # file | points | origin = [x, y] + heading_deg; half_width,
/// origin = [0.0, 0.0]      # hard_limit, weight, collision_cost, include_initial
/// half_width = 0.5
/// [[cost]]
/// kind = "paper"           # the paper's J: every field of PathCostParams
/// ```
///
/// Every field is optional (defaults in each term's config type). Unknown kinds and unknown
/// fields are errors. Without any `[[cost]]` the stack is the paper's J (one `paper` term);
/// a legacy `[cost]` table (the fields of [`PathCostParams`]) reads as that single term too.
///
/// # Embedding
///
/// A config struct embeds the list as a field named `cost`:
///
/// ```ignore
/// #[derive(serde::Deserialize)]
/// #[serde(default, deny_unknown_fields)]
/// struct ControllerConfig {
///     // ... other sections ...
///     cost: cuniform::cost::CostConfig, // `[[cost]]` entries, or a legacy `[cost]` table
/// }
/// ```
///
/// then calls [`CostConfig::rebase`] with the config file's directory (so that relative
/// polyline files resolve next to it), [`CostConfig::prepare`] once (validation and file
/// loading), and [`CostPlan::build`] per problem (cheap: no I/O).
///
/// # Example
///
/// ```
/// use cuniform::cost::{Cost, CostConfig, TrajView};
/// use cuniform::world::Costmap;
/// use std::path::Path;
///
/// let toml = r#"
///     [[cost]]
///     kind = "goal"
///     tolerance = 0.2
///
///     [[cost]]
///     kind = "obstacle"
///
///     [[cost]]
///     kind = "effort"
///     weights = [0.5]
///
///     [[cost]]
///     kind = "corridor"
///     origin = [0.0, 0.0]
///     heading_deg = 0.0
///     half_width = 0.5
///     hard_limit = 1.0
/// "#;
/// let cfg = CostConfig::from_toml_str(toml, Path::new("<doc>"))?;
/// let costmap = Costmap::empty(-5.0, -5.0, 0.1, 100, 100)?;
/// let plan = cfg.prepare()?; // once: validation, polyline files
/// let stack = plan.build(&costmap, &[2.0, 0.0, 0.0])?; // per goal / costmap
///
/// // Three states along the x axis and the two steering commands between them.
/// let x = [0.0, 0.5, 1.0];
/// let zero = [0.0; 3];
/// let one = [1.0; 3];
/// let u = [0.1, -0.1];
/// let traj = TrajView::states(&x, &zero, &zero, &one, &zero).with_controls(&u, 1);
/// let e = stack.evaluate(&traj);
/// assert!(!e.collided && e.cost > 0.0);
///
/// // Leaving the corridor's hard limit is a collision.
/// let y = [0.0, 0.6, 1.2];
/// let off = TrajView::states(&x, &y, &zero, &one, &zero);
/// assert!(stack.evaluate(&off).collided);
/// # Ok::<(), cuniform::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct CostConfig {
    /// The terms, scored in this order.
    pub terms: Vec<CostTermConfig>,
}

impl Default for CostConfig {
    fn default() -> Self {
        PathCostParams::default().into()
    }
}

impl From<PathCostParams> for CostConfig {
    /// The single `paper` term with `params`.
    fn from(params: PathCostParams) -> Self {
        Self {
            terms: vec![CostTermConfig::Paper(params)],
        }
    }
}

impl Serialize for CostConfig {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        self.terms.serialize(s)
    }
}

impl<'de> Deserialize<'de> for CostConfig {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = CostConfig;

            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a list of cost terms (`[[cost]]` tables) or a `[cost]` table")
            }

            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                seq: A,
            ) -> std::result::Result<CostConfig, A::Error> {
                let terms = Vec::deserialize(serde::de::value::SeqAccessDeserializer::new(seq))?;
                Ok(CostConfig { terms })
            }

            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                map: A,
            ) -> std::result::Result<CostConfig, A::Error> {
                let p =
                    PathCostParams::deserialize(serde::de::value::MapAccessDeserializer::new(map))?;
                Ok(p.into())
            }
        }
        d.deserialize_any(V)
    }
}

/// A TOML document holding only the cost list.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CostDocument {
    #[serde(default)]
    cost: CostConfig,
}

impl CostConfig {
    /// The parameters of the paper's J when the list is exactly one `paper` term (the
    /// default), for code that tunes J itself (the experiments' scenario rules).
    pub fn paper(&self) -> Option<&PathCostParams> {
        match self.terms.as_slice() {
            [CostTermConfig::Paper(p)] => Some(p),
            _ => None,
        }
    }

    /// Mutable [`CostConfig::paper`].
    pub fn paper_mut(&mut self) -> Option<&mut PathCostParams> {
        match self.terms.as_mut_slice() {
            [CostTermConfig::Paper(p)] => Some(p),
            _ => None,
        }
    }

    /// Check the list: 1 to [`MAX_COST_TERMS`] terms, each valid (errors name `cost[i].field`).
    /// Polyline files are checked by [`CostConfig::prepare`].
    pub fn validate(&self) -> Result<()> {
        if self.terms.is_empty() {
            return Err(Error::config("cost", "needs at least one term"));
        }
        if self.terms.len() > MAX_COST_TERMS {
            return Err(Error::config(
                "cost",
                format!(
                    "{} terms, more than the limit {MAX_COST_TERMS}",
                    self.terms.len()
                ),
            ));
        }
        for (i, t) in self.terms.iter().enumerate() {
            t.validate(&format!("cost[{i}]"))?;
        }
        Ok(())
    }

    /// Parse and validate a TOML document whose only top-level key is `cost` (`[[cost]]`
    /// entries or a legacy `[cost]` table; none = the paper's J). `origin` names the source
    /// in errors. Relative polyline files stay relative to the working directory.
    pub fn from_toml_str(text: &str, origin: &Path) -> Result<Self> {
        let doc: CostDocument = toml::from_str(text).map_err(|e| Error::Parse {
            path: origin.to_path_buf(),
            message: e.to_string(),
        })?;
        doc.cost.validate()?;
        Ok(doc.cost)
    }

    /// Read a TOML file (see [`CostConfig::from_toml_str`]); relative polyline files are
    /// resolved against the file's directory.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let mut cfg = Self::from_toml_str(&text, path)?;
        cfg.rebase(path.parent().unwrap_or(Path::new(".")));
        Ok(cfg)
    }

    /// Resolve every relative polyline `file` against `base` (e.g. the config's directory).
    pub fn rebase(&mut self, base: &Path) {
        for t in &mut self.terms {
            t.rebase(base);
        }
    }

    /// Validate and load the polyline files: everything that does not depend on the costmap
    /// or the goal, done once.
    pub fn prepare(&self) -> Result<CostPlan> {
        self.validate()?;
        let mut terms = Vec::with_capacity(self.terms.len());
        for (i, t) in self.terms.iter().enumerate() {
            let field = format!("cost[{i}]");
            terms.push(match t {
                CostTermConfig::Paper(p) => Prepared::Paper(*p),
                CostTermConfig::Goal(c) => Prepared::Goal(*c),
                CostTermConfig::Obstacle(c) => Prepared::Obstacle(*c),
                CostTermConfig::Footprint(c) => Prepared::Footprint(*c),
                CostTermConfig::Path(c) => Prepared::Path(Arc::new(c.polyline(&field)?), c.clone()),
                CostTermConfig::Effort(c) => Prepared::Effort(c.clone()),
                CostTermConfig::Smoothness(c) => Prepared::Smoothness(c.clone()),
                CostTermConfig::Corridor(c) => Prepared::Corridor(c.centre(&field)?, c.clone()),
            });
        }
        Ok(CostPlan { terms })
    }

    /// [`CostConfig::prepare`] then [`CostPlan::build`]. Reads the polyline files on every
    /// call: controllers should prepare once and build per problem.
    pub fn build<'a>(&self, costmap: &'a Costmap, goal: &State) -> Result<CostStack<'a>> {
        self.prepare()?.build(costmap, goal)
    }
}

#[derive(Debug, Clone)]
enum Prepared {
    Paper(PathCostParams),
    Goal(GoalTermConfig),
    Obstacle(ObstacleTermConfig),
    Footprint(FootprintTermConfig),
    Path(Arc<Polyline>, PathTermConfig),
    Effort(ControlTermConfig),
    Smoothness(ControlTermConfig),
    Corridor(CorridorCentre, CorridorTermConfig),
}

/// A validated cost list with its polylines loaded, ready to build a [`CostStack`] per
/// costmap and goal without I/O.
#[derive(Debug, Clone)]
pub struct CostPlan {
    terms: Vec<Prepared>,
}

impl CostPlan {
    /// The stack for reaching `goal` (x, y, heading) on `costmap`. Errors on a non-finite
    /// goal.
    pub fn build<'a>(&self, costmap: &'a Costmap, goal: &State) -> Result<CostStack<'a>> {
        self.build_routed(costmap, goal, None)
    }

    /// Whether a goal term measures along the route ([`GoalTermConfig::route`]), so that a
    /// caller with a larger map than the costmap may give its own route field.
    pub fn routes(&self) -> bool {
        self.terms
            .iter()
            .any(|t| matches!(t, Prepared::Goal(c) if c.route))
    }

    /// [`CostPlan::build`] with `route` (computed for this `goal`) as the route field of the
    /// goal terms that measure along the route, instead of one from `costmap`.
    pub fn build_routed<'a>(
        &self,
        costmap: &'a Costmap,
        goal: &State,
        route: Option<&Arc<crate::world::RouteField>>,
    ) -> Result<CostStack<'a>> {
        if goal.iter().any(|v| !v.is_finite()) {
            return Err(Error::Input(format!("goal {goal:?} is not finite")));
        }
        if let [Prepared::Paper(p)] = self.terms.as_slice() {
            return Ok(CostStack::paper(PaperTerm::new(costmap, goal, p)?));
        }
        let mut stack = CostStack::new();
        for t in &self.terms {
            match t {
                Prepared::Paper(p) => stack.push(PaperTerm::new(costmap, goal, p)?),
                Prepared::Goal(c) => stack.push(GoalTerm::on_map(costmap, goal, c, route)?),
                Prepared::Obstacle(c) => stack.push(ObstacleTerm::new(costmap, c)?),
                Prepared::Footprint(c) => stack.push(FootprintTerm::new(costmap, c)?),
                Prepared::Path(line, c) => stack.push(PathTerm::new(line.clone(), c)?),
                Prepared::Effort(c) => stack.push(EffortTerm::new(c)?),
                Prepared::Smoothness(c) => stack.push(SmoothnessTerm::new(c)?),
                Prepared::Corridor(centre, c) => stack.push(CorridorTerm::new(centre.clone(), c)?),
            }
        }
        Ok(stack)
    }
}
