//! The co-leader law of Theorems 1-3 (eq. 31), as fixed by fvsa-model.md.
//!
//! For an agent j with error e_j = q_j − C_j and R_j = q̇_j + α e_j:
//!
//! ```text
//! u_a,j = −(b + α) q̇_j − b α e_j                      (attract; linear, integrated implicitly)
//! u_r,j = ν_j R_j^⊥,   v^⊥ = (−v_y, v_x)                (regulate; integrated explicitly)
//! ν_j   = g Σ_k [c_jk ≤ ρ] s_jk / max(d_jk, d_min),   c_jk = ‖q_j − O_k‖ − r_k,  d_jk = |c_jk|
//! s_jk  = sign((O_k − C_j) × (q_j(t0) − C_j)),  a × b = a_x b_y − a_y b_x,  sign(0) = +1
//! ```
//!
//! ρ is the sensing range (`sensing.range`, +∞ by default): an obstacle whose clearance c_jk
//! exceeds it is not sensed and adds nothing to ν_j.
//!
//! A learned residual Δν_j is added to ν_j: the term stays perpendicular to R_j, so it never
//! adds to ‖R_j‖ and the Lyapunov decrease of the attract law is kept.

use crate::geometry::{Obstacle, clearance};
use crate::simd::Real;

/// The attract law on one axis, u_a = −(b+α) q̇ − bα (q − C), with `damp` = b + α and
/// `spring` = bα precomputed (0 on agents that are not co-leaders). Linear in (q, q̇): the
/// integrator treats it implicitly together with u_f.
#[inline(always)]
pub fn attract<T: Real>(damp: T, spring: T, q: T, v: T, goal: T) -> T {
    -damp * v - spring * (q - goal)
}

/// R = q̇ + α (q − C), the combined error whose Lyapunov function V = ½‖R‖² the law
/// decreases.
#[inline(always)]
pub fn combined_error<T: Real>(q: [T; 2], v: [T; 2], goal: [T; 2], alpha: T) -> [T; 2] {
    [
        v[0] + alpha * (q[0] - goal[0]),
        v[1] + alpha * (q[1] - goal[1]),
    ]
}

/// The regulating force u_r = ν R^⊥ with R^⊥ = (−R_y, R_x): perpendicular to R, so it
/// never changes ‖R‖.
#[inline(always)]
pub fn regulate<T: Real>(nu: T, r: [T; 2]) -> [T; 2] {
    [-nu * r[1], nu * r[0]]
}

/// s_jk: the side of the line (C_j, O_k) on which agent j started.
#[inline]
pub fn side(goal: [f64; 2], start: [f64; 2], obstacle: [f64; 2]) -> f64 {
    let a = [obstacle[0] - goal[0], obstacle[1] - goal[1]];
    let b = [start[0] - goal[0], start[1] - goal[1]];
    let c = a[0] * b[1] - a[1] * b[0];
    if c < 0.0 { -1.0 } else { 1.0 }
}

/// The explicit acceleration of an agent, ((ν + Δν) R^⊥)/m + a_res with R = q̇ + α(q − C):
/// `residual` = (Δν, a_x, a_y) for a co-leader, `None` for an agent without one.
#[inline(always)]
pub fn explicit_accel<T: Real>(
    nu: T,
    residual: Option<(T, T, T)>,
    q: [T; 2],
    v: [T; 2],
    goal: [T; 2],
    alpha: T,
    inv_mass: T,
) -> (T, T) {
    let (mut nu, mut ax, mut ay) = (nu, T::splat(0.0), T::splat(0.0));
    if let Some((dnu, rx, ry)) = residual {
        nu += dnu;
        ax = rx;
        ay = ry;
    }
    let u = regulate(nu, combined_error(q, v, goal, alpha));
    (u[0] * inv_mass + ax, u[1] * inv_mass + ay)
}

/// The actuator limit on one agent's explicit term. With `implicit` the acceleration the
/// implicit part gives it ((u_f + u_a)/m at the stage) and `explicit` its explicit one
/// ((ν + Δν)R^⊥/m + a_res), the commanded acceleration is a = implicit + explicit; where
/// ‖a‖ > u_max the explicit term becomes a·u_max/‖a‖ − implicit, so that the two parts add
/// up to the saturated a. Where ‖a‖ ≤ u_max (always, when u_max = +∞) `explicit` passes
/// through unchanged, bit for bit (a select, lane by lane). Returns the explicit term and 1
/// where saturated, 0 elsewhere.
#[inline(always)]
pub fn saturate<T: Real>(implicit: [T; 2], explicit: [T; 2], u_max: T) -> ([T; 2], T) {
    let a = [implicit[0] + explicit[0], implicit[1] + explicit[1]];
    let norm = crate::geometry::norm(a[0], a[1]);
    let scale = u_max / norm;
    let out = [
        norm.select_le(u_max, explicit[0], a[0] * scale - implicit[0]),
        norm.select_le(u_max, explicit[1], a[1] * scale - implicit[1]),
    ];
    (out, norm.select_le(u_max, T::splat(0.0), T::splat(1.0)))
}

/// ν/g = Σ_k [c_k ≤ ρ] s_k / max(d_k, d_min) for one agent at q (s: this agent's sides, one
/// per obstacle; `range`: the sensing range ρ, None for an unlimited one).
#[inline(always)]
pub fn nu_unit(
    q: [f64; 2],
    obstacles: &[Obstacle],
    sides: &[f64],
    d_min: f64,
    range: Option<f64>,
) -> f64 {
    nu_unit_of(
        q,
        obstacles
            .iter()
            .zip(sides)
            .map(|(o, &s)| (o.center, o.radius, s)),
        d_min,
        range,
    )
}

/// [`nu_unit`] over obstacles given as (centre O_k, radius r_k, side s_k): the
/// [`NuTerms::signed`] of [`nu_terms_of`] (the other terms, unused, are compiled away). An
/// obstacle of radius −∞ adds exactly nothing (d = ∞, 1/d = 0): the padding of lane groups
/// whose fields have fewer obstacles.
#[inline(always)]
pub fn nu_unit_of<T: Real>(
    q: [T; 2],
    obstacles: impl Iterator<Item = ([T; 2], T, T)>,
    d_min: T,
    range: Option<T>,
) -> T {
    nu_terms_of(q, obstacles, d_min, range).signed
}

/// Everything the integrator needs from one pass over the obstacles for an agent at q, with
/// d_k = |‖q − O_k‖ − r_k| the distance to the boundary of obstacle k (either side).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NuTerms<T> {
    /// ν/g = Σ_k [c_k ≤ ρ] s_k / max(d_k, d_min): the sensed obstacles only.
    pub signed: T,
    /// Σ_k 1 / max(d_k, d_min) over every obstacle, sensed or not (a bound of |ν/g|).
    pub abs: T,
    /// min_k (‖q − O_k‖ − r_k): ≤ 0 inside an obstacle or on its boundary (a contact); +∞
    /// without obstacles.
    pub clearance: T,
    /// min_k max(d_k, d_min): the distance to the nearest boundary (+∞ without obstacles).
    pub nearest: T,
}

/// One pass over the obstacles (see [`NuTerms`] and [`nu_unit_of`]). With a sensing range
/// ρ (`range`), an obstacle of clearance c > ρ has its side replaced by 0 (a lane-wise
/// select, `Real::select_le`): it adds +0 to the signed sum. With ρ = +∞ every obstacle is
/// sensed and the sum is the bits of the unlimited one (None).
#[inline(always)]
pub fn nu_terms_of<T: Real>(
    q: [T; 2],
    obstacles: impl Iterator<Item = ([T; 2], T, T)>,
    d_min: T,
    range: Option<T>,
) -> NuTerms<T> {
    let mut t = NuTerms {
        signed: T::splat(0.0),
        abs: T::splat(0.0),
        clearance: T::splat(f64::INFINITY),
        nearest: T::splat(f64::INFINITY),
    };
    for (o, r, s) in obstacles {
        let c = clearance(q, o, r);
        t.clearance = t.clearance.min(c);
        let d = c.abs().max(d_min);
        t.nearest = t.nearest.min(d);
        let inv = T::splat(1.0) / d;
        let s = match range {
            Some(rho) => c.select_le(rho, s, T::splat(0.0)),
            None => s,
        };
        t.signed += s * inv;
        t.abs += inv;
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn side_convention() {
        // Goal at origin, obstacle on the +x axis. Start below the line (y<0): (O−C)×(q0−C)
        // = (5,0)×(10,−1) = 5·(−1) − 0 = −5 → s = −1.
        assert_eq!(side([0.0, 0.0], [10.0, -1.0], [5.0, 0.0]), -1.0);
        assert_eq!(side([0.0, 0.0], [10.0, 1.0], [5.0, 0.0]), 1.0);
        // exactly on the line → +1
        assert_eq!(side([0.0, 0.0], [10.0, 0.0], [5.0, 0.0]), 1.0);
        // no singularity when O_x = C_x
        assert_eq!(side([0.0, 0.0], [1.0, 10.0], [0.0, 5.0]), -1.0);
    }

    #[test]
    fn nu_turns_the_agent_away_from_the_obstacle() {
        // Agent at rest below the goal–obstacle line: R = q̇ + α e = α e points from the goal
        // to the agent. u_r = ν R^⊥ must push it further below the line (negative y).
        let goal = [0.0, 0.0];
        let start = [10.0, -0.5];
        let o = Obstacle {
            center: [5.0, 0.0],
            radius: 1.0,
        };
        let s = side(goal, start, o.center);
        let nu = nu_unit(start, &[o], &[s], 1e-3, None);
        let r = combined_error(start, [0.0, 0.0], goal, 1.0); // R = α e at rest
        let ur = regulate(nu, r);
        assert!(ur[1] < 0.0, "u_r = {ur:?} should point away (−y)");
    }

    #[test]
    fn nu_bounded_at_the_boundary() {
        let o = Obstacle {
            center: [0.0, 0.0],
            radius: 1.0,
        };
        let v = nu_unit([1.0, 0.0], &[o], &[1.0], 0.01, None);
        assert_eq!(v, 100.0);
    }

    /// An obstacle beyond the sensing range adds nothing to ν, one at the range or inside it
    /// adds its term; an infinite range gives the bits of an unlimited one.
    #[test]
    fn sensing_range_masks_far_obstacles() {
        let near = Obstacle {
            center: [3.0, 0.0],
            radius: 1.0,
        };
        let far = Obstacle {
            center: [10.0, 0.0],
            radius: 1.0,
        };
        let q = [0.0, 0.5];
        // clearances: near ≈ 2.041, far ≈ 9.012
        let c_far = far.clearance(q);
        let both = [near, far];
        let sides = [1.0, -1.0];
        let alone = nu_unit(q, &[near], &[1.0], 0.01, None);
        let all = nu_unit(q, &both, &sides, 0.01, None);
        assert_ne!(alone, all);
        let just_beyond = nu_unit(q, &both, &sides, 0.01, Some(c_far * (1.0 - 1e-12)));
        assert_eq!(just_beyond.to_bits(), alone.to_bits());
        let at = nu_unit(q, &both, &sides, 0.01, Some(c_far));
        assert_eq!(at.to_bits(), all.to_bits());
        let inf = nu_unit(q, &both, &sides, 0.01, Some(f64::INFINITY));
        assert_eq!(inf.to_bits(), all.to_bits());
        assert_eq!(nu_unit(q, &both, &sides, 0.01, Some(1.0)), 0.0);
    }
}
