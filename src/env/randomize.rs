//! Per-episode randomization of the robots and obstacles (`randomize_mass`,
//! `randomize_spring`, `randomize_radius`): every mass, link stiffness and damping, and
//! obstacle radius of an episode's scenario multiplied by its own log-uniform factor
//! exp(U(−ln f, ln f)), drawn from the episode's generator.
//!
//! The generator is the PCG64 of [`crate::presets::rng`] seeded by the episode seed mixed
//! with [`RANDOMIZE_SALT`] (a stream of its own: the perturbations' draws do not depend on
//! the randomization, nor the randomization on them). The draws, in this order, each one
//! number of U(−ln f, ln f) (`rand_distr::Uniform`) turned into a factor by libm's `exp`
//! (the same bits on every platform):
//!
//! 1. the mass of each robot, in agent order;
//! 2. the stiffness K of each link of the X chain, then of the Y chain, in chain order;
//! 3. the damping C of each link, likewise;
//! 4. the radius of each obstacle, in obstacle order.
//!
//! Every draw is made whenever any factor is above 1, so that the values of one kind do not
//! depend on the other kinds' factors; a kind whose factor is 1 keeps its values (and its
//! form: a scalar mass stays a scalar). The spec gives each link of each axis its own K and C,
//! so each link is drawn apart (the two chains' links are different springs).
//!
//! A grown obstacle could swallow a robot's start or goal position (the scenario's
//! validation refuses both). Its drawn radius r·f is therefore capped at (r + d)/2, d the
//! distance from its centre to the nearest start or goal position: it keeps at least half
//! of its clearance from every one of them, and never becomes smaller than r by the cap.
//! Masses, K, C and radii are kept within the scenario's bounds (`scenario::limits`).

use super::config::Randomize;
use crate::presets::{self, FieldRng};
use crate::scenario::{PerAgent, PerLink, Scenario, limits};
use rand_distr::{Distribution, Uniform};

/// Mixed into an episode seed to seed the episode's randomization (see the module doc).
pub const RANDOMIZE_SALT: u64 = 0xA076_1D64_78BD_642F;

/// The log-uniform distribution of a factor within [1/f, f]: exp(U(−ln f, ln f)).
#[derive(Debug, Clone, Copy)]
pub struct LogUniform {
    ln: Uniform<f64>,
}

impl LogUniform {
    /// The factors within [1/f, f], f ≥ 1 and finite (f = 1: always 1).
    pub fn new(f: f64) -> Self {
        let h = libm::log(f);
        LogUniform {
            ln: Uniform::new_inclusive(-h, h).expect("a finite factor >= 1"),
        }
    }
}

impl Distribution<f64> for LogUniform {
    fn sample<R: rand::Rng + ?Sized>(&self, rng: &mut R) -> f64 {
        libm::exp(self.ln.sample(rng))
    }
}

/// Randomize scenario `s` for the episode of seed `seed` (nothing when no factor is above
/// 1: the scenario's own bits).
pub(super) fn randomize(s: &mut Scenario, r: &Randomize, seed: u64) {
    if !r.any() {
        return;
    }
    let mut rng = presets::rng(seed ^ RANDOMIZE_SALT);
    let n = s.n();
    let masses = draw(&mut rng, r.mass, (0..n).map(|i| s.mass.get(i)));
    if r.mass > 1.0 {
        let bounded = masses
            .into_iter()
            .map(|m| m.clamp(limits::MIN_MASS, limits::MAX_MASS));
        s.mass = PerAgent::List(bounded.collect());
    }
    for link in [&mut s.stiffness, &mut s.damping] {
        let x = draw(&mut rng, r.spring, (0..n - 1).map(|k| link.get(0, k)));
        let y = draw(&mut rng, r.spring, (0..n - 1).map(|k| link.get(1, k)));
        if r.spring > 1.0 {
            let bound = |v: Vec<f64>| v.into_iter().map(|z| z.min(limits::MAX_LINK)).collect();
            *link = PerLink::PerAxis {
                x: bound(x),
                y: bound(y),
            };
        }
    }
    let radii = draw(&mut rng, r.radius, s.obstacles.iter().map(|o| o.radius));
    if r.radius > 1.0 {
        let points: Vec<[f64; 2]> = s.start_positions().into_iter().chain(s.goals()).collect();
        for (o, drawn) in s.obstacles.iter_mut().zip(radii) {
            let d = points
                .iter()
                .map(|&p| crate::geometry::dist(p, o.center))
                .fold(f64::INFINITY, f64::min);
            o.radius = drawn.min(0.5 * (o.radius + d)).min(limits::MAX_LENGTH);
        }
    }
}

/// Each of `values` times its factor drawn from `rng`, in order (drawn whatever `f`).
fn draw(rng: &mut FieldRng, f: f64, values: impl Iterator<Item = f64>) -> Vec<f64> {
    let dist = LogUniform::new(f);
    values.map(|x| x * dist.sample(rng)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::presets::preset_scenario;

    fn factors(r: Randomize, seed: u64) -> (Scenario, Scenario) {
        let base = preset_scenario("pentagon", None, "dense", 3);
        let mut s = base.clone();
        randomize(&mut s, &r, seed);
        (base, s)
    }

    #[test]
    fn factor_one_keeps_the_scenario() {
        let (base, s) = factors(Randomize::default(), 9);
        assert_eq!(base, s);
    }

    #[test]
    fn every_value_is_within_its_factor_and_each_kind_draws_alone() {
        let f = 1.5;
        let all = Randomize {
            mass: f,
            spring: f,
            radius: f,
        };
        let (base, s) = factors(all, 9);
        let within = |a: f64, b: f64| b >= a / f * (1.0 - 1e-12) && b <= a * f * (1.0 + 1e-12);
        for i in 0..s.n() {
            assert!(within(base.mass.get(i), s.mass.get(i)));
        }
        for (b, l) in [(&base.stiffness, &s.stiffness), (&base.damping, &s.damping)] {
            for axis in 0..2 {
                for k in 0..s.n() - 1 {
                    assert!(within(b.get(axis, k), l.get(axis, k)));
                }
            }
        }
        assert_ne!(s.stiffness.get(0, 0), s.stiffness.get(1, 0));
        for (a, b) in base.obstacles.iter().zip(&s.obstacles) {
            assert!(b.radius <= a.radius * f * (1.0 + 1e-12) && b.radius >= a.radius / f);
        }
        // the masses alone are the same draws as with every kind on
        let (_, m) = factors(
            Randomize {
                mass: f,
                ..Randomize::default()
            },
            9,
        );
        assert_eq!(m.mass, s.mass);
        assert_eq!(m.stiffness, base.stiffness);
        assert_eq!(m.obstacles, base.obstacles);
        // another seed, other draws
        let (_, t) = factors(all, 10);
        assert_ne!(t.mass, s.mass);
    }

    #[test]
    fn a_grown_obstacle_keeps_half_its_clearance_from_starts_and_goals() {
        let base = preset_scenario("pentagon", None, "dense", 3);
        let big = Randomize {
            radius: MAX_FACTOR_FOR_TEST,
            ..Randomize::default()
        };
        let points: Vec<[f64; 2]> = base
            .start_positions()
            .into_iter()
            .chain(base.goals())
            .collect();
        let clear = |s: &Scenario, k: usize| {
            points
                .iter()
                .map(|&p| s.obstacles[k].clearance(p))
                .fold(f64::INFINITY, f64::min)
        };
        let mut capped = 0;
        for seed in 0..20 {
            let mut s = base.clone();
            randomize(&mut s, &big, seed);
            for k in 0..s.obstacles.len() {
                let (c0, c) = (clear(&base, k), clear(&s, k));
                assert!(
                    c >= 0.5 * c0 - 1e-12,
                    "seed {seed} obstacle {k}: {c} < {c0}/2"
                );
                capped += usize::from(c <= 0.5 * c0 + 1e-12);
            }
        }
        assert!(capped > 0, "the cap never acted");
    }

    const MAX_FACTOR_FOR_TEST: f64 = super::super::config::MAX_RANDOMIZE_FACTOR;
}
