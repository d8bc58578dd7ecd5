//! Random formations and obstacle fields, drawn from a seed with a named portable RNG
//! (PCG-XSL-RR 128/64, `rand_pcg::Pcg64`, seeded by `seed_from_u64`; trigonometry through the
//! pure-Rust `libm`), so a field is a function of its seed on every platform.
//!
//! ## Formation presets (`size` s = nearest-neighbour spacing scale, default 1 m)
//! | name | n (default) | shape |
//! |---|---|---|
//! | `pentagon` | 5 (fixed) | regular pentagon of circumradius s (the paper's five robots) |
//! | `wedge` | 5 | a V pointing +x: apex, then pairs at (−k·s·0.8, ±k·s·0.6) |
//! | `line` | 4 | abreast along y, spacing s (collinear: every agent is a co-leader) |
//! | `grid` | 9 | ⌈√n⌉ columns, spacing s (interior agents from n = 9) |
//! | `ring` | 8 | ⌈2n/3⌉ on a circle of radius R = max(s, s·n_out/2π·1.2), the rest on 0.45 R |
//! | `random` | 6 | n points in a disc of radius s·√n·0.75, pairwise ≥ 0.6 s apart |
//!
//! ## Field presets
//! Goal centroid uniform in [−2, 2]²; start centroid at distance U[d_min, d_max] from it in a
//! heading U[h_min, h_max]. Obstacles: centre at a fraction U[0.2, 0.8] along the start→goal
//! segment plus a lateral offset U[−w, w]; radius U[r_min, r_max]; rejected if any start or
//! goal agent position is within `margin` of it or it is within `min_gap` of another
//! obstacle (up to 200 tries each; a field may end with fewer obstacles, never more).
//!
//! | preset | obstacles | radius | lateral w | margin | min_gap | distance | duration |
//! |---|---|---|---|---|---|---|---|
//! | `empty` | 0 | — | — | — | — | 15–25 m | 30 s |
//! | `sparse` | 2 | 0.5–1.5 m | 2.5 m | 1.5 m | 0.5 m | 15–25 m | 30 s |
//! | `medium` | 4 | 0.5–1.5 m | 3 m | 1.5 m | 0.3 m | 15–25 m | 30 s |
//! | `dense` | 8 | 0.4–1.2 m | 4 m | 1.5 m | 0 m | 15–25 m | 30 s |
//! | `gap` | 2 | 1–2 m | (placed) | 1.5 m | — | 15–25 m | 30 s |
//!
//! Bounds: `n_obstacles` ≤ 1000 (and agents × obstacles ≤ 1e6); radius, lateral, margin,
//! min_gap and distance ≤ 1e6 m; |heading| ≤ 1e3 rad; gap_factor in [0, 1e3]; duration
//! ≤ 1e6 s; formation `size` ≤ 1e3 m, the formation within 1e5 m of its origin; the
//! `random` formation ≤ 2000 agents, the others ≤ 100 000.
//!
//! `gap` puts two obstacles at mid-path, one each side of the path, their boundaries a gap
//! of U[0.9, 1.3] × the formation's width (perpendicular to the path) apart (the paper's Fig. 5).

mod field;
mod formation_spec;
mod gains;

pub use field::FieldSpec;
pub use formation_spec::FormationSpec;
pub use gains::{tuned_gains, tuned_presets};

use crate::error::{Error, Result};
use crate::geometry::Obstacle;
use crate::model::formation;
use crate::scenario::limits;
use crate::scenario::{
    CoLeaders, DEFAULT_DAMPING, DEFAULT_MASS, DEFAULT_STIFFNESS, Gains, PerAgent, PerLink,
    Scenario, Sim, Start,
};
use rand::RngExt;
use rand::SeedableRng;
use rand_pcg::Pcg64;

/// Largest |heading| of a field's heading range (rad).
pub const MAX_HEADING: f64 = 1e3;
/// Largest gap factor of the `gap` field.
pub const MAX_GAP_FACTOR: f64 = 1e3;
/// Largest obstacle count of a random field (each is placed by up to 200 tries).
pub const MAX_FIELD_OBSTACLES: usize = 1000;
/// Largest formation spacing `size` (m).
pub const MAX_FORMATION_SIZE: f64 = 1e3;
/// Largest |coordinate| of a preset formation before it is placed (m).
pub const MAX_FORMATION_EXTENT: f64 = 1e5;
/// Largest agent count of the `random` formation (placement by rejection is O(n²)).
pub const MAX_RANDOM_AGENTS: usize = 2000;

/// The named portable RNG of the project.
pub type FieldRng = Pcg64;

/// The formation presets, by name.
pub const FORMATION_PRESETS: [&str; 6] = ["pentagon", "wedge", "line", "grid", "ring", "random"];
/// The field presets, by name.
pub const FIELD_PRESETS: [&str; 5] = ["empty", "sparse", "medium", "dense", "gap"];

/// A new RNG for `seed`.
pub fn rng(seed: u64) -> FieldRng {
    Pcg64::seed_from_u64(seed)
}

fn width_across(shape: &[[f64; 2]], dir: [f64; 2]) -> f64 {
    let perp = [-dir[1], dir[0]];
    let proj: Vec<f64> = shape
        .iter()
        .map(|p| p[0] * perp[0] + p[1] * perp[1])
        .collect();
    let lo = proj.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = proj.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    hi - lo
}

/// The random scenario of a formation preset (of `n` agents, or its default) in a field
/// preset at the preset's tuned gains: what the tests step.
#[cfg(test)]
pub(crate) fn preset_scenario(
    formation: &str,
    n: Option<usize>,
    field: &str,
    seed: u64,
) -> Scenario {
    let mut f = FormationSpec::preset(formation);
    f.n = n;
    let gains = tuned_gains(Some(formation), Some(field));
    random_scenario(seed, &f, &FieldSpec::preset(field).unwrap(), gains).unwrap()
}

/// Draw a random scenario: formation, start, goal, obstacles. Gains are `controller`.
pub fn random_scenario(
    seed: u64,
    formation: &FormationSpec,
    field: &FieldSpec,
    controller: Gains,
) -> Result<Scenario> {
    let mut rng = rng(seed);
    let shape = formation.shape(&mut rng)?;
    let n = shape.len();
    let extent = shape
        .iter()
        .flat_map(|p| p.iter())
        .fold(0.0f64, |a, &x| a.max(x.abs()));
    if extent > MAX_FORMATION_EXTENT {
        return Err(Error::value(
            "formation_size",
            format!(
                "the {} formation of {n} agents at size {} m reaches {extent:e} m from its origin, more than {MAX_FORMATION_EXTENT:e} m",
                formation.preset, formation.size
            ),
        ));
    }
    if n.saturating_mul(field.n_obstacles) > limits::MAX_AGENT_OBSTACLE_PAIRS {
        return Err(Error::value(
            "field.n_obstacles",
            format!(
                "{} obstacles with {n} agents: more than {} agent-obstacle pairs",
                field.n_obstacles,
                limits::MAX_AGENT_OBSTACLE_PAIRS
            ),
        ));
    }
    let mean = {
        let (sx, sy) = shape
            .iter()
            .fold((0.0, 0.0), |(a, b), p| (a + p[0], b + p[1]));
        [sx / n as f64, sy / n as f64]
    };
    let goal = [rng.random_range(-2.0..=2.0), rng.random_range(-2.0..=2.0)];
    let dist = rng.random_range(field.distance[0]..=field.distance[1]);
    let heading = rng.random_range(field.heading[0]..=field.heading[1]);
    let dir = [libm::cos(heading), libm::sin(heading)];
    let start = [goal[0] - dist * dir[0], goal[1] - dist * dir[1]];
    let place = |c: [f64; 2]| -> Vec<[f64; 2]> {
        shape
            .iter()
            .map(|p| [p[0] - mean[0] + c[0], p[1] - mean[1] + c[1]])
            .collect()
    };
    let pts: Vec<[f64; 2]> = place(start).into_iter().chain(place(goal)).collect();
    let clear_of_formations =
        |o: &Obstacle, margin: f64| pts.iter().all(|p| o.clearance(*p) > margin);
    let mut obstacles: Vec<Obstacle> = Vec::new();
    let perp = [-dir[1], dir[0]];
    if field.gap {
        let width = width_across(&shape, dir);
        let gap = width * rng.random_range(field.gap_factor[0]..=field.gap_factor[1]);
        let frac = rng.random_range(0.4..=0.6);
        let mid = [
            start[0] + frac * dist * dir[0],
            start[1] + frac * dist * dir[1],
        ];
        let shift = rng.random_range(-0.25..=0.25) * width;
        for sign in [-1.0, 1.0] {
            let r = rng.random_range(field.radius[0]..=field.radius[1]);
            let off = shift + sign * (gap / 2.0 + r);
            let o = Obstacle {
                center: [mid[0] + off * perp[0], mid[1] + off * perp[1]],
                radius: r,
            };
            if clear_of_formations(&o, field.margin) {
                obstacles.push(o);
            }
        }
    } else {
        for _ in 0..field.n_obstacles {
            for _try in 0..200 {
                let frac = rng.random_range(0.2..=0.8);
                let lat = if field.lateral > 0.0 {
                    rng.random_range(-field.lateral..=field.lateral)
                } else {
                    0.0
                };
                let r = rng.random_range(field.radius[0]..=field.radius[1]);
                let o = Obstacle {
                    center: [
                        start[0] + frac * dist * dir[0] + lat * perp[0],
                        start[1] + frac * dist * dir[1] + lat * perp[1],
                    ],
                    radius: r,
                };
                let apart = obstacles.iter().all(|q| {
                    crate::geometry::norm(q.center[0] - o.center[0], q.center[1] - o.center[1])
                        - q.radius
                        - o.radius
                        >= field.min_gap
                });
                if apart && clear_of_formations(&o, field.margin) {
                    obstacles.push(o);
                    break;
                }
            }
        }
    }
    let name = format!(
        "random seed={seed} formation={}{} field={}",
        formation.preset,
        formation.n.map(|n| format!(" n={n}")).unwrap_or_default(),
        field.preset
    );
    let scn = Scenario {
        name,
        shape,
        mass: PerAgent::Scalar(DEFAULT_MASS),
        stiffness: PerLink::Scalar(DEFAULT_STIFFNESS),
        damping: PerLink::Scalar(DEFAULT_DAMPING),
        coleaders: CoLeaders::Hull,
        start: Start::Center(start),
        velocities: None,
        goal,
        controller,
        obstacles,
        sensing: Default::default(),
        actuator: Default::default(),
        sim: Sim {
            duration: field.duration,
            ..Sim::default()
        },
    };
    // Validate through the ordinary path so a random scenario is an ordinary one.
    Scenario::from_value(&scn.to_value())
}

/// Why a random scenario drawn from `field` has none of its obstacles, if it has none of
/// the `n_obstacles` ≥ 1 the field asks for: every candidate came within the margin of a
/// start or goal position (a formation as large as the path leaves no room), named with the
/// sizes that decide it. The bindings warn with it; None when the field got an obstacle.
pub fn obstacle_note(
    scn: &Scenario,
    formation: &FormationSpec,
    field: &FieldSpec,
) -> Option<String> {
    if !scn.obstacles.is_empty() || field.n_obstacles == 0 {
        return None;
    }
    let shape = &scn.shape;
    let ([x0, x1], [y0, y1]) = crate::geometry::bounds(
        &shape.iter().map(|p| p[0]).collect::<Vec<_>>(),
        &shape.iter().map(|p| p[1]).collect::<Vec<_>>(),
    );
    let across = (x1 - x0).max(y1 - y0);
    Some(format!(
        "field {:?}: none of its {} obstacles could be placed in {:?}: every candidate \
         (radius {}–{} m, at 0.2–0.8 of the {}–{} m path, ±{} m aside) came within the \
         margin of {} m of a start or goal position of the {} formation of {} agents, {} m \
         across; the scenario has no obstacles (use a smaller formation, or a field with a \
         longer distance or a smaller margin)",
        field.preset,
        field.n_obstacles,
        scn.name,
        limits::num(field.radius[0]),
        limits::num(field.radius[1]),
        limits::num(field.distance[0]),
        limits::num(field.distance[1]),
        limits::num(field.lateral),
        limits::num(field.margin),
        formation.preset,
        shape.len(),
        limits::num((across * 10.0).round() / 10.0),
    ))
}

/// Co-leader count of a formation spec (for fixed-size spaces); None if it varies by seed.
pub fn fixed_coleader_count(f: &FormationSpec) -> Option<usize> {
    if f.preset == "random" {
        return None;
    }
    let mut r = rng(0);
    f.shape(&mut r)
        .ok()
        .map(|s| formation::hull_boundary(&s).len())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_field() {
        for preset in ["empty", "sparse", "medium", "dense", "gap"] {
            let f = FieldSpec::preset(preset).unwrap();
            let a = random_scenario(7, &FormationSpec::preset("pentagon"), &f, Gains::default())
                .unwrap();
            let b = random_scenario(7, &FormationSpec::preset("pentagon"), &f, Gains::default())
                .unwrap();
            let c = random_scenario(8, &FormationSpec::preset("pentagon"), &f, Gains::default())
                .unwrap();
            assert_eq!(a, b);
            assert_ne!(a, c);
            assert!(a.name.starts_with("random seed=7 formation=pentagon"));
        }
    }

    #[test]
    fn obstacles_keep_their_margin_and_count() {
        let f = FieldSpec::preset("medium").unwrap();
        for seed in 0..50 {
            let s = random_scenario(seed, &FormationSpec::preset("grid"), &f, Gains::default())
                .unwrap();
            assert!(s.obstacles.len() <= 4);
            let pts: Vec<_> = s.start_positions().into_iter().chain(s.goals()).collect();
            for o in &s.obstacles {
                for p in &pts {
                    assert!(o.clearance(*p) > f.margin);
                }
            }
        }
    }

    #[test]
    fn presets_scale_to_many_agents() {
        for p in ["wedge", "line", "grid", "ring", "random"] {
            for n in [2usize, 3, 7, 50, 200] {
                let mut f = FormationSpec::preset(p);
                f.n = Some(n);
                let s = random_scenario(
                    1,
                    &f,
                    &FieldSpec::preset("sparse").unwrap(),
                    Gains::default(),
                )
                .unwrap();
                assert_eq!(s.n(), n, "{p} {n}");
            }
        }
    }

    #[test]
    fn portable_first_draws() {
        // The first draws of the named RNG, written down: a change of the algorithm, of its
        // seeding or of the float conversion changes every seeded field and fails here.
        use rand::Rng;
        let pinned: [(u64, [u64; 2], f64, f64); 2] = [
            (
                0,
                [2354861276966075475, 6411218084291373563],
                7.09750523336854e-1,
                -1.8442919527293267,
            ),
            (
                42,
                [4178418447715145737, 4410739922618931473],
                7.608334106867409e-1,
                1.1135862943260655e-1,
            ),
        ];
        for (seed, raw, x, y) in pinned {
            let mut r = rng(seed);
            assert_eq!([r.next_u64(), r.next_u64()], raw, "seed {seed}");
            // a half-open and a closed range, as the field draws use both
            assert_eq!(r.random_range(0.0..1.0), x, "seed {seed}");
            assert_eq!(r.random_range(-2.0..=2.0), y, "seed {seed}");
        }
    }

    #[test]
    fn tuned_gains_cover_every_preset_and_fall_back_to_default() {
        let d = tuned_gains(None, None);
        assert!(d.nu_gain > 0.0 && d.alpha > 0.0 && d.b > 0.0);
        for name in tuned_presets() {
            let (f, fd) = name.split_once('/').unwrap();
            let c = tuned_gains(Some(f), Some(fd));
            assert!(c.nu_gain >= 0.0 && c.alpha > 0.0 && c.b > 0.0, "{name}");
        }
        assert_eq!(tuned_gains(Some("pentagon"), Some("no-such-field")), d);
    }
}
