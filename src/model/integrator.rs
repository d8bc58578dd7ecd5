//! The integrator of the closed-loop system of [`crate::model::dynamics`].
//!
//! The scheme is an additive Runge–Kutta pair of Kennedy & Carpenter (2003), chosen by
//! `sim.method` ([`Pair`], the tableaux as ARKODE tabulates them):
//!
//! | `sim.method` | pair | stages | order (embedded) | γ |
//! |---|---|---|---|---|
//! | `"ark3"` | ARK3(2)4L\[2\]SA ([`ARK3`]) | 4 | 3 (2) | 0.4359 |
//! | `"ark4"` (default) | ARK4(3)6L\[2\]SA ([`ARK4`]) | 6 | 4 (3) | 1/4 |
//! | `"ark5"` | ARK5(4)8L\[2\]SA ([`ARK5`]) | 8 | 5 (4) | 41/200 |
//!
//! (ARKODE's default ARK pairs of orders 3, 4 and 5). Each has an explicit first stage and
//! implicit stages with the same diagonal γ (ESDIRK), L-stable and stiffly accurate, with an
//! embedded solution ŷ one order lower; b and b̂ are shared by the explicit and the implicit
//! part. Each implicit stage is one tridiagonal solve per axis, in chain order, of
//!
//! ```text
//! (M + γh C_a + γ²h² K_a) V = M v* + γh F_a(x*, 0),   X = x* + γh V
//! ```
//!
//! where (x*, v*) is the stage predictor and C_a, K_a are the damping and stiffness
//! Laplacians of the chain plus the co-leaders' diagonal (b+α) and bα. Cost O(n) per stage,
//! no allocation in the loop.
//!
//! Step size: the local error estimate y − ŷ is measured in the weighted RMS norm
//!
//! ```text
//! ‖err‖ = √( (1/4n) Σ_c (err_c / (atol + rtol · max(|y_n,c|, |y_n+1,c|)))² )
//! ```
//!
//! over every position and velocity component c (`sim.rtol`, `sim.atol`; the velocity
//! components take `sim.atol_velocity` for atol when it is given). A step is
//! accepted when ‖err‖ ≤ 1; the next step is h · clamp(0.9 ‖err_n‖^(−0.7/q) ‖err_n−1‖^(0.4/q),
//! 0.2, 5) (Gustafsson's PI controller, exponents over the pair's embedded order + 1,
//! q = 3, 4, 5 for ark3, ark4, ark5); a rejected step is retried at
//! h · clamp(0.9 ‖err‖^(−1/q), 0.1, 0.9). The step size is
//! carried from one control step to the next and bounded by `sim.max_substep`; steps land
//! exactly on the control step.
//!
//! Control-step boundaries: the held residual jumps there (zero-order hold), and the jump
//! excites the chain's stiff modes, whose transient the carried step size does not
//! resolve (on ring10/medium under random actions it started a cascade of about 6
//! rejections, each shrinking h by up to 10×, at every control step). So a control step
//! whose residual or model differs from the last one's (bit for bit), and the first one,
//! restarts the controller: the first attempt takes the starting step size of Hairer,
//! Nørsett & Wanner on the new right-hand side, in the same weighted norm
//! (`LaneWork::start_step`), the PI memory is cleared (‖err_n−1‖ = 1), and until an
//! accepted error norm (after the first) reaches the PI controller's equilibrium
//! 0.9^(q/0.3) (≈ 0.35, 0.25, 0.17 for q = 3, 4, 5), or an attempt is rejected, the step
//! grows by the elementary controller h · clamp(0.9 ‖err_n‖^(−1/q), 0.2, 5): the transient
//! decays quickly, and the PI
//! controller alone, whose integral gain is 0.1, grows the step by only ≈ 1.15× per
//! substep at the small errors it leaves. A control step with the residual of the last
//! one (the analytic law, a constant action) keeps the carried step size and memory.
//!
//! Inside an obstacle the trajectory is a contact (ν, with d floored at d_min =
//! `controller.nu_d_min`, reaches g/d_min near the boundary). With `sim.contact_scheme =
//! "ark"` (the default) the pair and its error test go on there, the error norm of a lane
//! whose stage 1 has an agent inside an obstacle divided by `sim.contact_tol_scale` (every
//! tolerance that many times larger): the penetration depth and the path after the contact
//! stay under error control, and resolving the boundary layer of ν (≈ g/d over a few d_min)
//! at the contact's looser tolerance costs about what the bounded substeps below cost. With
//! `"ars"` the substep is one of the globally stiffly accurate ARS(2,2,2) (Ascher, Ruuth &
//! Spiteri 1997), without error test, of ω·h ≤ [`CONTACT_ROTATION_STEP`] (ω = max_i |ν_i +
//! Δν_i|/m_i, the rate at which the explicit term turns R_i) and ‖q̇_i‖·h ≤
//! [`CONTACT_MOTION`]·d_i. Its new state is its last implicit stage, so the large explicit
//! term is passed through the stiff chain before it reaches the velocities (the ARK pair's
//! final explicit weights, without the error test, would apply it directly and kick one
//! agent against the dampers). The cost of such a contact stays bounded (≈ dt/h substeps
//! per control step), its path is not under error control. Outside obstacles the error test
//! alone sets the step. A control step that would need more than
//! [`MAX_SUBSTEPS`] attempts, or a step size below [`MIN_SUBSTEP`], is an error, never a
//! silent truncation.
//!
//! The local error estimate is filtered before it is measured: the error filter
//! (`LaneWork::filter_error`) replaces e = (e_x, e_v) by (I − γh J_I)⁻¹ e, J_I the Jacobian
//! of the implicit part, that is (M + γh C_a + γ²h² K_a) ẽ_v = M e_v − γh K_a e_x and
//! ẽ_x = e_x + γh ẽ_v with the pair's γ (the attempt's factorisation), so the chain's stiff
//! modes, damped by the L-stable stages, do not shrink the step.
//!
//! Dense output: between two stored states the trajectory is the cubic Hermite
//! interpolant of positions and velocities for every pair ([`Trace`]; the metrics' contact
//! search and `Rollout::interpolate` use it). Its error within a substep is at most
//! h⁴/384 · max‖q⁗‖, fourth order in h like ark4's local error (h⁵ per step, h⁴ over a
//! trajectory) and one order below ark5's: at the step sizes the default tolerances give
//! (h ≤ `sim.max_substep` = 0.05 s) it stays far below the positions' error bound of
//! `benchmarks/accuracy.py`, which judges the engine through this interpolant.
//!
//! [`Integrator`] is the integrator of one environment: a lane group of one.
//! [`LaneWork::step`] is its scheduling (which environment each lane holds, which kind of
//! substep each takes, who is done); the step-size controller (`StepControl`) judges each
//! attempt; the error text of the exits is in one place (`StepError`).
//!
//! ## Lanes
//!
//! The substep loop is written once, for L environments side by side in SIMD lanes: one lane per environment, each with its own state, parameters, obstacles, step
//! size, accept/reject sequence and contact substeps.
//!
//! Environments of one *structure* ([`LaneModel::fits`]: the same agents, chain orders,
//! co-leaders and avoidance flags, as every episode of a formation preset has) share the
//! control flow of the arithmetic, not their data: every per-agent, per-link and
//! per-obstacle constant is a [`Lanes`] value, and every lane takes its own step size.
//! [`LaneWork::step`] takes any number of environments through its L lanes: each round, every
//! busy lane attempts an ARK step or takes a contact substep; a lane that takes the other
//! kind of substep than the one being computed, or that has no environment, computes along
//! and drops the result; a lane whose environment has finished its control step takes the
//! next environment at once. Obstacle lists of different lengths are padded with obstacles
//! of radius −∞, which add exactly nothing to ν.
//!
//! Each lane does the operations of the one-environment integrator, in its order ([`Real`]
//! is IEEE arithmetic lane by lane), so a lane's result is bit-identical to the same
//! environment stepped alone: the one-environment integrator is this one with L = 1.
//!
//! Per-axis arrays are in chain order (entry p: chain position p, agent `order[p]`), so the
//! link forces are stencils and the tridiagonal sweeps read contiguous memory; the two axes'
//! sweeps run in one loop, where each one's latency hides the other's.

// Copies of a few hundred bytes stay in the loops that also compute (a call to memcpy per
// copy costs more than the copy).
#![allow(clippy::manual_memcpy)]
// `!(done < dt)`: a control step runs while done < dt, and stops on a NaN as the
// one-environment loop `while done < dt` does.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::control;
use crate::error::{Error, Result};
use crate::geometry;
use crate::model::dynamics::{Model, Residual, State};
use crate::model::formation::{spring_tension, stencil, stiffness_tension, tension};
pub use crate::scenario::limits::MAX_SUBSTEPS;
use crate::scenario::{ContactScheme, Method};
use crate::simd::{Lanes, Real};

/// The ARK3(2)4L\[2\]SA tableaux (Kennedy & Carpenter 2003, as tabulated by ARKODE).
pub mod tableau {
    /// Number of stages.
    pub const STAGES: usize = 4;
    /// γ: the diagonal of the implicit tableau.
    pub const GAMMA: f64 = 1767732205903.0 / 4055673282236.0;
    /// Nodes c.
    pub const C: [f64; 4] = [0.0, 1767732205903.0 / 2027836641118.0, 0.6, 1.0];
    /// Explicit tableau A^E (strictly lower).
    pub const AE: [[f64; 4]; 4] = [
        [0.0; 4],
        [1767732205903.0 / 2027836641118.0, 0.0, 0.0, 0.0],
        [
            5535828885825.0 / 10492691773637.0,
            788022342437.0 / 10882634858940.0,
            0.0,
            0.0,
        ],
        [
            6485989280629.0 / 16251701735622.0,
            -4246266847089.0 / 9704473918619.0,
            10755448449292.0 / 10357097424841.0,
            0.0,
        ],
    ];
    /// Implicit tableau A^I (lower triangular; the diagonal is γ from stage 2 on).
    pub const AI: [[f64; 4]; 4] = [
        [0.0; 4],
        [GAMMA, GAMMA, 0.0, 0.0],
        [
            2746238789719.0 / 10658868560708.0,
            -640167445237.0 / 6845629431997.0,
            GAMMA,
            0.0,
        ],
        [B[0], B[1], B[2], GAMMA],
    ];
    /// Weights b (both parts; the last row of A^I: stiffly accurate).
    pub const B: [f64; 4] = [
        1471266399579.0 / 7840856788654.0,
        -4482444167858.0 / 7529755066697.0,
        11266239266428.0 / 11593286722821.0,
        GAMMA,
    ];
    /// Embedded second-order weights b̂ (both parts).
    pub const BHAT: [f64; 4] = [
        2756255671327.0 / 12835298489170.0,
        -10771552573575.0 / 22201958757719.0,
        9247589265047.0 / 10645013368117.0,
        2193209047091.0 / 5459859503100.0,
    ];
}

/// Stages of the largest pair ([`ARK5`]): the size of the integrator's stage storage.
pub const MAX_STAGES: usize = 8;

/// An embedded additive Runge–Kutta pair of S stages in the integrator's structure: an
/// explicit first stage, an ESDIRK implicit part of diagonal γ from stage 2 on (one
/// factorisation of M + γhC + γ²h²K per attempt, one tridiagonal solve per implicit stage
/// and axis), stiffly accurate (the last implicit row is b), the weights b and the embedded
/// weights b̂ shared by both parts. The new state is y_n + h Σ b_j f_j, the raw error
/// estimate h Σ (b_j − b̂_j) f_j; the error filter is (I − γh J_I)⁻¹ with this pair's γ.
#[derive(Debug)]
pub struct Pair<const S: usize> {
    /// The name in scenario files (`sim.method`).
    pub name: &'static str,
    /// Order of the solution y.
    pub order: u32,
    /// Order of the embedded solution ŷ.
    pub embedded: u32,
    /// γ: the diagonal of the implicit tableau.
    pub gamma: f64,
    /// Nodes c.
    pub c: [f64; S],
    /// Explicit tableau A^E (strictly lower).
    pub ae: [[f64; S]; S],
    /// Implicit tableau A^I (lower triangular; the diagonal is γ from stage 2 on).
    pub ai: [[f64; S]; S],
    /// Weights b (both parts).
    pub b: [f64; S],
    /// Embedded weights b̂ (both parts).
    pub bhat: [f64; S],
    /// The error norm at which the PI controller holds the step size,
    /// 0.9 e^(−0.3/(p̂+1)) = 1, e = 0.9^((p̂+1)/0.3): after a restart the elementary
    /// controller grows the step until an accepted error reaches it.
    pub ramp_end: f64,
}

impl<const S: usize> Pair<S> {
    /// The step-size controller's exponents for this pair: over the embedded order + 1.
    const fn control(&self) -> Control {
        let q = (self.embedded + 1) as f64;
        Control {
            k_i: 0.7 / q,
            k_p: 0.4 / q,
            k_e: 1.0 / q,
            ramp_end: self.ramp_end,
        }
    }
}

/// The step-size controller's constants of a pair: Gustafsson's PI exponents 0.7/q and
/// 0.4/q, the elementary controller's 1/q (q = embedded order + 1), and the error norm
/// that ends the ramp after a restart.
#[derive(Debug, Clone, Copy)]
struct Control {
    k_i: f64,
    k_p: f64,
    k_e: f64,
    ramp_end: f64,
}

/// ARK3(2)4L\[2\]SA (Kennedy & Carpenter 2003; [`tableau`]): `sim.method = "ark3"`.
pub const ARK3: Pair<4> = Pair {
    name: "ark3",
    order: 3,
    embedded: 2,
    gamma: tableau::GAMMA,
    c: tableau::C,
    ae: tableau::AE,
    ai: tableau::AI,
    b: tableau::B,
    bhat: tableau::BHAT,
    ramp_end: RAMP_END,
};

/// ARK4(3)6L\[2\]SA (Kennedy & Carpenter, Appl. Numer. Math. 44 (2003) 139–181), as
/// tabulated by SUNDIALS/ARKODE (`ARKODE_ARK436L2SA_ERK_6_3_4` and
/// `ARKODE_ARK436L2SA_DIRK_6_3_4`, src/arkode/arkode_butcher_erk.def and
/// arkode_butcher_dirk.def, v7.5.0): 6 stages, fourth order, embedded third order,
/// γ = 1/4, L-stable and stiffly accurate; ARKODE's default fourth-order ARK.
/// `sim.method = "ark4"`.
pub const ARK4: Pair<6> = Pair {
    name: "ark4",
    order: 4,
    embedded: 3,
    gamma: 0.25,
    c: [0.0, 0.5, 83.0 / 250.0, 31.0 / 50.0, 17.0 / 20.0, 1.0],
    ae: [
        [0.0; 6],
        [0.5, 0.0, 0.0, 0.0, 0.0, 0.0],
        [13861.0 / 62500.0, 6889.0 / 62500.0, 0.0, 0.0, 0.0, 0.0],
        [
            -116923316275.0 / 2393684061468.0,
            -2731218467317.0 / 15368042101831.0,
            9408046702089.0 / 11113171139209.0,
            0.0,
            0.0,
            0.0,
        ],
        [
            -451086348788.0 / 2902428689909.0,
            -2682348792572.0 / 7519795681897.0,
            12662868775082.0 / 11960479115383.0,
            3355817975965.0 / 11060851509271.0,
            0.0,
            0.0,
        ],
        [
            647845179188.0 / 3216320057751.0,
            73281519250.0 / 8382639484533.0,
            552539513391.0 / 3454668386233.0,
            3354512671639.0 / 8306763924573.0,
            4040.0 / 17871.0,
            0.0,
        ],
    ],
    ai: [
        [0.0; 6],
        [0.25, 0.25, 0.0, 0.0, 0.0, 0.0],
        [8611.0 / 62500.0, -1743.0 / 31250.0, 0.25, 0.0, 0.0, 0.0],
        [
            5012029.0 / 34652500.0,
            -654441.0 / 2922500.0,
            174375.0 / 388108.0,
            0.25,
            0.0,
            0.0,
        ],
        [
            15267082809.0 / 155376265600.0,
            -71443401.0 / 120774400.0,
            730878875.0 / 902184768.0,
            2285395.0 / 8070912.0,
            0.25,
            0.0,
        ],
        ARK4_B,
    ],
    b: ARK4_B,
    bhat: [
        4586570599.0 / 29645900160.0,
        0.0,
        178811875.0 / 945068544.0,
        814220225.0 / 1159782912.0,
        -3700637.0 / 11593932.0,
        61727.0 / 225920.0,
    ],
    ramp_end: 0.245_414_447_434_344_6,
};

const ARK4_B: [f64; 6] = [
    82889.0 / 524892.0,
    0.0,
    15625.0 / 83664.0,
    69875.0 / 102672.0,
    -2260.0 / 8211.0,
    0.25,
];

/// ARK5(4)8L\[2\]SA (Kennedy & Carpenter 2003), as tabulated by
/// SUNDIALS/ARKODE (`ARKODE_ARK548L2SA_ERK_8_4_5` and `ARKODE_ARK548L2SA_DIRK_8_4_5`,
/// src/arkode/arkode_butcher_erk.def and arkode_butcher_dirk.def, v7.5.0): 8 stages,
/// fifth order, embedded fourth order, γ = 41/200, L-stable and stiffly accurate;
/// ARKODE's default fifth-order ARK. `sim.method = "ark5"`.
pub const ARK5: Pair<8> = Pair {
    name: "ark5",
    order: 5,
    embedded: 4,
    gamma: 41.0 / 200.0,
    c: [
        0.0,
        41.0 / 100.0,
        2935347310677.0 / 11292855782101.0,
        1426016391358.0 / 7196633302097.0,
        92.0 / 100.0,
        24.0 / 100.0,
        3.0 / 5.0,
        1.0,
    ],
    ae: [
        [0.0; 8],
        [41.0 / 100.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [
            367902744464.0 / 2072280473677.0,
            677623207551.0 / 8224143866563.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        ],
        [
            1268023523408.0 / 10340822734521.0,
            0.0,
            1029933939417.0 / 13636558850479.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        ],
        [
            14463281900351.0 / 6315353703477.0,
            0.0,
            66114435211212.0 / 5879490589093.0,
            -54053170152839.0 / 4284798021562.0,
            0.0,
            0.0,
            0.0,
            0.0,
        ],
        [
            14090043504691.0 / 34967701212078.0,
            0.0,
            15191511035443.0 / 11219624916014.0,
            -18461159152457.0 / 12425892160975.0,
            -281667163811.0 / 9011619295870.0,
            0.0,
            0.0,
            0.0,
        ],
        [
            19230459214898.0 / 13134317526959.0,
            0.0,
            21275331358303.0 / 2942455364971.0,
            -38145345988419.0 / 4862620318723.0,
            -1.0 / 8.0,
            -1.0 / 8.0,
            0.0,
            0.0,
        ],
        [
            -19977161125411.0 / 11928030595625.0,
            0.0,
            -40795976796054.0 / 6384907823539.0,
            177454434618887.0 / 12078138498510.0,
            782672205425.0 / 8267701900261.0,
            -69563011059811.0 / 9646580694205.0,
            7356628210526.0 / 4942186776405.0,
            0.0,
        ],
    ],
    ai: [
        [0.0; 8],
        [41.0 / 200.0, 41.0 / 200.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [
            41.0 / 400.0,
            -567603406766.0 / 11931857230679.0,
            41.0 / 200.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        ],
        [
            683785636431.0 / 9252920307686.0,
            0.0,
            -110385047103.0 / 1367015193373.0,
            41.0 / 200.0,
            0.0,
            0.0,
            0.0,
            0.0,
        ],
        [
            3016520224154.0 / 10081342136671.0,
            0.0,
            30586259806659.0 / 12414158314087.0,
            -22760509404356.0 / 11113319521817.0,
            41.0 / 200.0,
            0.0,
            0.0,
            0.0,
        ],
        [
            218866479029.0 / 1489978393911.0,
            0.0,
            638256894668.0 / 5436446318841.0,
            -1179710474555.0 / 5321154724896.0,
            -60928119172.0 / 8023461067671.0,
            41.0 / 200.0,
            0.0,
            0.0,
        ],
        [
            1020004230633.0 / 5715676835656.0,
            0.0,
            25762820946817.0 / 25263940353407.0,
            -2161375909145.0 / 9755907335909.0,
            -211217309593.0 / 5846859502534.0,
            -4269925059573.0 / 7827059040749.0,
            41.0 / 200.0,
            0.0,
        ],
        ARK5_B,
    ],
    b: ARK5_B,
    bhat: [
        -975461918565.0 / 9796059967033.0,
        0.0,
        0.0,
        78070527104295.0 / 32432590147079.0,
        -548382580838.0 / 3424219808633.0,
        -33438840321285.0 / 15594753105479.0,
        3629800801594.0 / 4656183773603.0,
        4035322873751.0 / 18575991585200.0,
    ],
    ramp_end: 0.172_732_936_949_676,
};

const ARK5_B: [f64; 8] = [
    -872700587467.0 / 9133579230613.0,
    0.0,
    0.0,
    22348218063261.0 / 9555858737531.0,
    -1143369518992.0 / 8141816002931.0,
    -39379526789629.0 / 19018526304540.0,
    32727382324388.0 / 42900044865799.0,
    41.0 / 200.0,
];

/// Largest rotation ω·h (rad) of a substep in a contact (an agent inside an obstacle), where
/// only stability is kept.
pub const CONTACT_ROTATION_STEP: f64 = 0.5;
/// Largest motion of an agent in a contact substep, in units of its distance to the nearest
/// boundary.
pub const CONTACT_MOTION: f64 = 5.0;
/// Smallest step size (s) the controller may ask for (every ARK attempt, in a contact too with
/// `sim.contact_scheme = "ark"`; the ARS contact substeps have their own bound); below it, an
/// error.
pub const MIN_SUBSTEP: f64 = crate::scenario::limits::MIN_DT;

/// The accepted substeps of the last control step: the state at its start and after every
/// accepted substep, with the substep lengths. Positions and velocities are stored per axis,
/// state k at `x[a][k*n .. (k+1)*n]`. Between two stored states the trajectory is the cubic
/// Hermite interpolant of positions and velocities (the dense output used to find contacts
/// between samples).
#[derive(Debug, Clone, Default)]
pub struct Trace {
    /// Agents per state.
    pub n: usize,
    /// Substep lengths h_k (s), one per accepted substep.
    pub h: Vec<f64>,
    /// Positions per axis, states concatenated.
    pub x: [Vec<f64>; 2],
    /// Velocities per axis, states concatenated.
    pub v: [Vec<f64>; 2],
}

impl Trace {
    /// Number of stored states (accepted substeps + 1).
    pub fn states(&self) -> usize {
        self.h.len() + usize::from(!self.x[0].is_empty())
    }
    pub(crate) fn clear(&mut self, n: usize) {
        self.n = n;
        self.h.clear();
        for a in 0..2 {
            self.x[a].clear();
            self.v[a].clear();
        }
    }
    /// States a trace keeps room for between control steps; `Trace::trim` gives back the
    /// memory of a longer one.
    pub const KEPT_STATES: usize = crate::scenario::limits::TRACE_KEPT_STATES;
    /// A trace growth of at least this many bytes (64 MiB) is checked against the available
    /// memory before it is made (`scenario::limits::check_memory`); smaller ones only
    /// reserve fallibly.
    pub const CHECKED_BYTES: f64 = (64u64 << 20) as f64;

    /// The states of one chunk of a control step for `n` agents: as many as 4 MiB hold
    /// (`scenario::limits::TRACE_CHUNK_BYTES`; 32 bytes per agent and state), and at least
    /// 8 (`TRACE_CHUNK_MIN_STATES`). A
    /// control step of more substeps is taken in chunks: the trace is handed to the caller
    /// when it is full ([`Integrator::step_streamed`]) and starts again from its last state,
    /// so its memory is bounded whatever `sim.max_substep` asks for.
    pub fn chunk_states(n: usize) -> usize {
        crate::scenario::limits::trace_chunk_states(n)
    }

    /// After the step's substeps have been read: a trace with room for more than 2 ×
    /// [`Trace::KEPT_STATES`] states (a long control step, in a contact or near an obstacle)
    /// is emptied and shrunk to [`Trace::KEPT_STATES`], so an environment's memory does not
    /// stay at the longest control step it ever took (with many environments, that was most
    /// of a batch's memory).
    pub(crate) fn trim(&mut self) {
        let keep = Self::KEPT_STATES * self.n;
        if self.x[0].capacity() <= 2 * keep {
            return;
        }
        self.h.clear();
        self.h.shrink_to(Self::KEPT_STATES);
        for a in 0..2 {
            for arr in [&mut self.x[a], &mut self.v[a]] {
                arr.clear();
                arr.shrink_to(keep);
            }
        }
    }

    /// Room for the states of a control step of at least `substeps` substeps (dt over
    /// `sim.max_substep`: a lower bound on the substeps it takes) of `n` agents, at most a
    /// chunk of `chunk` states ([`Trace::chunk_states`]), checked
    /// against the available memory before any substep is taken. Small traces (below 64 MiB)
    /// are not checked here: they grow in [`Trace::push`].
    pub(crate) fn reserve_for(&mut self, n: usize, substeps: f64, chunk: usize) -> Result<()> {
        let states = (substeps.ceil() + 1.0).min(chunk as f64);
        let bytes = 32.0 * states * n as f64;
        if bytes < Self::CHECKED_BYTES || states * n as f64 <= self.x[0].capacity() as f64 {
            return Ok(());
        }
        crate::scenario::limits::check_memory("sim.max_substep", bytes)
            .map_err(|e| trace_memory(e, states as usize, n))?;
        let want = states as usize * n;
        for a in 0..2 {
            for arr in [&mut self.x[a], &mut self.v[a]] {
                let add = want.saturating_sub(arr.len());
                reserve_trace(arr, add, bytes, states as usize, n)?;
            }
        }
        Ok(())
    }

    /// Append state `s`. The trace grows by doubling; a growth of at least
    /// [`Trace::CHECKED_BYTES`] is checked against the available memory first
    /// ([`crate::scenario::limits::check_memory`]), and every growth reserves fallibly: a
    /// control step whose substeps do not fit is an [`Error::Memory`] naming
    /// `sim.max_substep`, never an abort.
    pub(crate) fn push(&mut self, s: &State) -> Result<()> {
        let n = s.x[0].len();
        if self.x[0].capacity() - self.x[0].len() < n {
            let states = self.x[0].len() / n.max(1) + 1;
            let want = (2 * states).max(4) * n;
            let add = want - self.x[0].len();
            // four arrays of `want` floats, and the old ones alive while they are copied
            let bytes = 4.0 * 8.0 * (want + self.x[0].capacity()) as f64;
            // the available memory is read (from the OS) only for a large growth: a small one
            // happens at most control steps, and its reservation below is fallible anyway
            if bytes >= Self::CHECKED_BYTES {
                crate::scenario::limits::check_memory("sim.max_substep", bytes)
                    .map_err(|e| trace_memory(e, states, n))?;
            }
            for a in 0..2 {
                for arr in [&mut self.x[a], &mut self.v[a]] {
                    reserve_trace(arr, add, bytes, states, n)?;
                }
            }
        }
        for a in 0..2 {
            self.x[a].extend_from_slice(&s.x[a]);
            self.v[a].extend_from_slice(&s.v[a]);
        }
        Ok(())
    }
    /// Agent i's position and velocity in stored state k.
    #[inline]
    pub fn at(&self, k: usize, i: usize) -> ([f64; 2], [f64; 2]) {
        let j = k * self.n + i;
        ([self.x[0][j], self.x[1][j]], [self.v[0][j], self.v[1][j]])
    }
}

/// Reserve `add` more floats in one of a trace's arrays, fallibly: a refusal of the
/// allocator is the trace's memory error (`bytes`: the whole trace's need) instead of an
/// abort.
fn reserve_trace(
    arr: &mut Vec<f64>,
    add: usize,
    bytes: f64,
    states: usize,
    n: usize,
) -> Result<()> {
    arr.try_reserve_exact(add).map_err(|_| {
        let message = format!("needs {:.3} GB, which cannot be reserved", bytes / 1e9);
        let what = "sim.max_substep".into();
        trace_memory(Error::Memory { what, message }, states, n)
    })
}

/// The memory error of a trace of `states` states of `n` agents, with what to change.
#[cold]
fn trace_memory(e: Error, states: usize, n: usize) -> Error {
    match e {
        Error::Memory { what, message } => Error::Memory {
            what,
            message: format!(
                "the trace of one control step (every accepted substep's state, 32 bytes per \
                 agent: {states} states × {n} agents) {message}; raise sim.max_substep or \
                 lower the number of agents"
            ),
        },
        e => e,
    }
}

/// The ARK integrator of one model (the pair of its `sim.method`): its step-size controller, its counters, the
/// trace of its last control step, and its workspace. Reuse one per model (its step size
/// carries over between control steps); no allocation per step once the trace has grown to
/// the longest control step. The arithmetic is that of a lane group of one
/// (`LaneWork` in `model::integrator`), so an environment stepped alone and the same environment
/// stepped in a lane group of the native batch give the same bits.
#[derive(Debug, Clone)]
pub struct Integrator {
    /// Step size proposed by the controller for the next substep (NaN before the first).
    pub(crate) h_next: f64,
    /// Error norm of the last accepted substep (PI controller memory).
    pub(crate) err_prev: f64,
    /// The residual held over the last control step, and the identity of its model: a
    /// control step whose residual or model differs restarts the controller.
    res_prev: Residual,
    model_prev: u64,
    /// Since the last restart, no rejection and no accepted error norm (after the first)
    /// of at least `RAMP_END`: the step grows by the elementary controller.
    pub(crate) ramp: bool,
    /// Substeps accepted in the last control step.
    pub last_substeps: usize,
    /// Substeps rejected in the last control step.
    pub last_rejected: usize,
    /// Substeps accepted in the chunk the trace holds (all of the last control step's
    /// unless it was taken in chunks, see [`Integrator::step_streamed`]).
    pub chunk_substeps: usize,
    /// Substeps rejected in the chunk the trace holds.
    pub chunk_rejected: usize,
    /// Time (s) of the last control step in which some robot was saturated (the accepted
    /// substeps that start with a robot's commanded acceleration above u_max).
    pub last_saturated: f64,
    /// The same, over the chunk the trace holds.
    pub chunk_saturated: f64,
    /// States per chunk of a control step (None: [`Trace::chunk_states`]).
    pub chunk_states: Option<usize>,
    /// A control step paused with a full trace: where it stands.
    paused: Option<Progress>,
    /// Substeps accepted in total.
    pub total_substeps: u64,
    /// Substeps rejected in total.
    pub total_rejected: u64,
    /// The last control step's accepted substeps.
    pub trace: Trace,
    lm: Option<LaneModel<1>>,
    work: LaneWork<1>,
}

impl Integrator {
    /// The integrator of a model of `_n` agents. Its workspace is sized at its first step,
    /// so the integrator of an environment the native batch steps in lanes allocates none.
    pub fn new(_n: usize) -> Self {
        Integrator {
            h_next: f64::NAN,
            err_prev: 1.0,
            res_prev: Residual {
                dnu: vec![],
                accel: [vec![], vec![]],
                force: [vec![], vec![]],
            },
            model_prev: u64::MAX,
            ramp: false,
            last_substeps: 0,
            last_rejected: 0,
            chunk_substeps: 0,
            chunk_rejected: 0,
            last_saturated: 0.0,
            chunk_saturated: 0.0,
            chunk_states: None,
            paused: None,
            total_substeps: 0,
            total_rejected: 0,
            trace: Trace::default(),
            lm: None,
            work: LaneWork::default(),
        }
    }

    /// Advance `s` by one control step dt with the residual held constant, under error
    /// control (see the module documentation). The accepted substeps are left in
    /// [`Integrator::trace`].
    ///
    /// Errors if a step size would fall below [`MIN_SUBSTEP`] outside a contact, if the
    /// control step needs more than [`MAX_SUBSTEPS`] attempts, or if the state stops being
    /// finite; the state is then left at the last accepted substep.
    pub fn step(&mut self, m: &Model, s: &mut State, r: &Residual, dt: f64) -> Result<()> {
        self.step_streamed(m, s, r, dt, |_| Ok(()))
    }

    /// [`Integrator::step`], handing every full chunk of the control step's trace to
    /// `chunk` before the trace starts again from its last state: a control step of more
    /// substeps than [`Trace::chunk_states`] holds is taken in chunks, its memory bounded.
    /// The trajectory is the same bits as in one piece (the step-size controller does not
    /// see the chunks). The last chunk is left in [`Integrator::trace`], as by
    /// [`Integrator::step`]; `chunk_substeps` and `chunk_rejected` count each chunk's
    /// substeps, `last_substeps` and `last_rejected` the whole control step's.
    ///
    /// An error of `chunk` ends the control step there, the state at its last accepted
    /// substep.
    pub fn step_streamed(
        &mut self,
        m: &Model,
        s: &mut State,
        r: &Residual,
        dt: f64,
        mut chunk: impl FnMut(&Integrator) -> Result<()>,
    ) -> Result<()> {
        loop {
            self.step_part(m, s, r, dt)?;
            if !self.is_paused() {
                return Ok(());
            }
            if let Err(e) = chunk(self) {
                self.paused = None;
                return Err(e);
            }
        }
    }

    /// True while a control step is paused with a full trace: the next step call with the
    /// same dt goes on with it.
    pub fn is_paused(&self) -> bool {
        self.paused.is_some()
    }

    /// Give up a paused control step: the next step call starts a control step from the
    /// state as it is (its last accepted substep).
    pub fn cancel_paused(&mut self) {
        self.paused = None;
    }

    /// One chunk of a control step (the whole of it, unless the trace fills first).
    fn step_part(&mut self, m: &Model, s: &mut State, r: &Residual, dt: f64) -> Result<()> {
        let mut lm = match self.lm.take() {
            Some(lm) if lm.fits(m) => lm,
            _ => LaneModel::new(m, 0),
        };
        let mut work = std::mem::take(&mut self.work);
        let mut out = [Ok(())];
        work.step(
            &mut lm,
            &mut [Lane {
                model: m,
                state: s,
                res: r,
                integ: self,
            }],
            &mut out,
            dt,
        );
        self.work = work;
        self.lm = Some(lm);
        let [out] = out;
        out
    }

    /// Whether a control step of model `m` with residual `r` starts the controller anew
    /// (its first step, or a residual, a disturbance or a model other than the last step's,
    /// compared bit for bit); the residual and the model are remembered for the next step.
    fn restarts(&mut self, m: &Model, r: &Residual) -> bool {
        let same = |a: &[f64], b: &[f64]| {
            a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
        };
        let p = &self.res_prev;
        let kept = self.h_next > 0.0
            && self.model_prev == m.id()
            && same(&p.dnu, &r.dnu)
            && same(&p.accel[0], &r.accel[0])
            && same(&p.accel[1], &r.accel[1])
            && same(&p.force[0], &r.force[0])
            && same(&p.force[1], &r.force[1]);
        if !kept {
            self.model_prev = m.id();
            let [px, py] = &mut self.res_prev.accel;
            let [fx, fy] = &mut self.res_prev.force;
            for (to, from) in [
                (&mut self.res_prev.dnu, &r.dnu),
                (px, &r.accel[0]),
                (py, &r.accel[1]),
                (fx, &r.force[0]),
                (fy, &r.force[1]),
            ] {
                to.clear();
                to.extend_from_slice(from);
            }
        }
        !kept
    }

    /// Record the substep counts of a control step or of its chunk that ends here.
    fn finish_counts(&mut self, p: &Progress) {
        let (accepted, rejected) = (p.accepted - p.base_accepted, p.rejected - p.base_rejected);
        self.last_substeps = p.accepted;
        self.last_rejected = p.rejected;
        self.chunk_substeps = accepted;
        self.chunk_rejected = rejected;
        self.last_saturated = p.saturated;
        self.chunk_saturated = p.saturated - p.base_saturated;
        self.total_substeps += accepted as u64;
        self.total_rejected += rejected as u64;
    }
}

/// γ of the ARS(2,2,2) scheme used for contact substeps.
const ARS_GAMMA: f64 = 1.0 - std::f64::consts::FRAC_1_SQRT_2;
/// δ of ARS(2,2,2).
const ARS_DELTA: f64 = 1.0 - 1.0 / (2.0 * ARS_GAMMA);
/// The exponent of the starting step size ([`LaneWork::start_step`]): 1/3 for every pair,
/// ARK3(2)4L\[2\]SA's embedded order + 1. Hairer, Nørsett & Wanner's 1/(p + 1) with the
/// higher pairs' embedded orders (1/4, 1/5) gives a larger first step after a jump of the
/// residual, where d2 (the stiff chain's transient) is large: their first attempts were
/// rejected, 7 % (ark4) and 14 % (ark5) of the attempts under random actions on ring10
/// (benchmarks/step_cost.py --actions), against ≤ 0.1 % with 1/3, which also takes fewer
/// substeps (the ramp after the restart grows the step from there).
const START_EXPONENT: f64 = 1.0 / 3.0;
/// Safety factor of the step-size controller.
const SAFETY: f64 = 0.9;
/// The error norm at which the PI controller of ARK3(2)4L\[2\]SA holds the step size
/// (0.9 e^(−0.1) = 1, e = 0.9^10 ≈ 0.349): after a restart the elementary controller grows
/// the step until an accepted error reaches it. The other pairs' are in [`Pair::ramp_end`].
const RAMP_END: f64 = 0.348_678_440_1;

/// L models of one structure, lane by lane, in the integrator's layout.
#[derive(Debug, Clone)]
pub struct LaneModel<const L: usize> {
    n: usize,
    /// Chain order per axis: `order[a][p]` is the agent at chain position p.
    order: [Vec<usize>; 2],
    /// Its inverse: `slot[a][i]` is agent i's chain position.
    slot: [Vec<usize>; 2],
    is_coleader: Vec<bool>,
    avoids: Vec<bool>,
    explicit: Vec<usize>,
    /// g ≠ 0 (the analytic ν is evaluated).
    nu_on: bool,
    /// g > 0 and at least one obstacle (ν bounds the contact substep).
    with_nu: bool,
    // per axis, in chain order
    mass: [Vec<Lanes<L>>; 2],
    inv_mass: [Vec<Lanes<L>>; 2],
    damp: [Vec<Lanes<L>>; 2],
    spring: [Vec<Lanes<L>>; 2],
    goal: [Vec<Lanes<L>>; 2],
    // per axis, per link
    link_k: [Vec<Lanes<L>>; 2],
    link_c: [Vec<Lanes<L>>; 2],
    link_rest: [Vec<Lanes<L>>; 2],
    alpha: Lanes<L>,
    nu_gain: Lanes<L>,
    nu_d_min: Lanes<L>,
    // obstacles, padded to the longest list
    n_obs: usize,
    obs_center: Vec<[Lanes<L>; 2]>,
    obs_radius: Vec<Lanes<L>>,
    /// s_ik, n × n_obs row-major.
    sides: Vec<Lanes<L>>,
    /// Sensing range ρ per lane (+∞: unlimited).
    sensing_range: Lanes<L>,
    /// Per lane: ρ is finite.
    ranged: [bool; L],
    /// Any lane's ρ is finite: the ν sums select the sensed obstacles (in every lane, an
    /// unlimited one's select keeping every term, the same bits as no select).
    sensing: bool,
    /// u_max per lane (+∞: unlimited).
    u_max: Lanes<L>,
    /// Per lane: u_max is finite.
    limited: [bool; L],
    /// Any lane's u_max is finite: every agent's explicit term is saturated
    /// ([`control::saturate`]; an unlimited lane's passes through, the same bits).
    saturating: bool,
    /// Per agent: its explicit term is evaluated (it is in `explicit`).
    is_explicit: Vec<bool>,
    max_substep: [f64; L],
    rtol: Lanes<L>,
    atol: Lanes<L>,
    atol_v: Lanes<L>,
    /// The identity ([`Model::id`]) of the model in each lane.
    ids: [u64; L],
    /// The ARK pair of every lane (part of the structure).
    method: Method,
    /// Per lane: whether a contact takes ARS(2,2,2) substeps (`sim.contact_scheme = "ars"`).
    ars_contacts: [bool; L],
    /// Per lane: 1 / `sim.contact_tol_scale`, the factor of the error norm in a contact.
    contact_inv_scale: [f64; L],
}

impl<const L: usize> LaneModel<L> {
    /// A lane model of `m`'s structure with room for `n_obs` obstacles per lane, every lane
    /// holding `m`.
    pub fn new(m: &Model, n_obs: usize) -> Self {
        let n = m.n;
        let order = [m.chains[0].order.clone(), m.chains[1].order.clone()];
        let slot = order.clone().map(|o| {
            let mut s = vec![0; o.len()];
            for (p, &i) in o.iter().enumerate() {
                s[i] = p;
            }
            s
        });
        let z = Lanes::splat(0.0);
        let per_axis = |len: usize| [vec![z; len], vec![z; len]];
        let links = n.saturating_sub(1);
        let n_obs = n_obs.max(m.obstacles.len());
        let mut lm = LaneModel {
            n,
            order,
            slot,
            is_coleader: m.is_coleader.clone(),
            avoids: m.avoids.clone(),
            explicit: m.explicit.clone(),
            nu_on: m.nu_gain != 0.0,
            with_nu: m.nu_gain > 0.0 && !m.obstacles.is_empty(),
            mass: per_axis(n),
            inv_mass: per_axis(n),
            damp: per_axis(n),
            spring: per_axis(n),
            goal: per_axis(n),
            link_k: per_axis(links),
            link_c: per_axis(links),
            link_rest: per_axis(links),
            alpha: z,
            nu_gain: z,
            nu_d_min: z,
            n_obs,
            obs_center: vec![[z, z]; n_obs],
            obs_radius: vec![z; n_obs],
            sides: vec![z; n * n_obs],
            sensing_range: Lanes::splat(f64::INFINITY),
            ranged: [false; L],
            sensing: false,
            u_max: Lanes::splat(f64::INFINITY),
            limited: [false; L],
            saturating: false,
            is_explicit: (0..n).map(|i| m.explicit.contains(&i)).collect(),
            max_substep: [0.0; L],
            rtol: z,
            atol: z,
            atol_v: z,
            ids: [u64::MAX; L],
            method: m.method,
            ars_contacts: [false; L],
            contact_inv_scale: [1.0; L],
        };
        for l in 0..L {
            lm.set_lane(l, m);
        }
        lm
    }

    /// True if `m` can take a lane: the same agents, chain orders, co-leaders and avoidance
    /// flags, ν on or off alike, the same ARK pair (`sim.method`), and at most as many
    /// obstacles as there is room for. Every
    /// episode of a formation preset in one field preset fits the lane model of another.
    pub fn fits(&self, m: &Model) -> bool {
        self.n == m.n
            && self.order[0] == m.chains[0].order
            && self.order[1] == m.chains[1].order
            && self.is_coleader == m.is_coleader
            && self.avoids == m.avoids
            && self.nu_on == (m.nu_gain != 0.0)
            && self.with_nu == (m.nu_gain > 0.0 && !m.obstacles.is_empty())
            && self.method == m.method
            && m.obstacles.len() <= self.n_obs
    }

    /// Put `m` (which [`LaneModel::fits`]) in lane l; true if the lane held another model.
    pub fn set_lane(&mut self, l: usize, m: &Model) -> bool {
        if self.ids[l] == m.id() {
            return false;
        }
        debug_assert!(self.fits(m));
        for a in 0..2 {
            for (p, &i) in self.order[a].iter().enumerate() {
                self.mass[a][p].0[l] = m.mass[i];
                self.inv_mass[a][p].0[l] = m.inv_mass[i];
                self.damp[a][p].0[l] = m.damp_diag(i);
                self.spring[a][p].0[l] = m.spring_diag(i);
                self.goal[a][p].0[l] = m.goal[a][i];
            }
            let ch = &m.chains[a];
            for k in 0..self.n.saturating_sub(1) {
                self.link_k[a][k].0[l] = ch.k[k];
                self.link_c[a][k].0[l] = ch.c[k];
                self.link_rest[a][k].0[l] = ch.rest[k];
            }
        }
        self.alpha.0[l] = m.alpha;
        self.nu_gain.0[l] = m.nu_gain;
        self.nu_d_min.0[l] = m.nu_d_min;
        let real = m.obstacles.len();
        for k in 0..self.n_obs {
            let (c, r) = m
                .obstacles
                .get(k)
                .map_or(([0.0, 0.0], f64::NEG_INFINITY), |o| (o.center, o.radius));
            self.obs_center[k][0].0[l] = c[0];
            self.obs_center[k][1].0[l] = c[1];
            self.obs_radius[k].0[l] = r;
            for i in 0..self.n {
                self.sides[i * self.n_obs + k].0[l] = if k < real { m.sides_of(i)[k] } else { 0.0 };
            }
        }
        self.sensing_range.0[l] = m.sensing_range;
        self.ranged[l] = m.sensing_range.is_finite();
        self.sensing = self.ranged.iter().any(|&r| r);
        self.u_max.0[l] = m.u_max;
        self.limited[l] = m.u_max.is_finite();
        self.saturating = self.limited.iter().any(|&r| r);
        self.max_substep[l] = m.max_substep;
        self.ars_contacts[l] = m.contact_scheme == ContactScheme::Ars;
        self.contact_inv_scale[l] = 1.0 / m.contact_tol_scale;
        self.rtol.0[l] = m.rtol;
        self.atol.0[l] = m.atol;
        self.atol_v.0[l] = m.atol_velocity;
        self.ids[l] = m.id();
        true
    }

    /// The step-size controller's constants of the lanes' pair.
    #[inline(always)]
    fn control(&self) -> Control {
        match self.method {
            Method::Ark3 => ARK3.control(),
            Method::Ark4 => ARK4.control(),
            Method::Ark5 => ARK5.control(),
        }
    }

    /// Agent i's obstacles as (centre, radius, side).
    #[inline(always)]
    fn obstacles_of(&self, i: usize) -> impl Iterator<Item = ([Lanes<L>; 2], Lanes<L>, Lanes<L>)> {
        let k = self.n_obs;
        self.obs_center
            .iter()
            .zip(&self.obs_radius)
            .zip(&self.sides[i * k..(i + 1) * k])
            .map(|((&c, &r), &s)| (c, r, s))
    }

    /// F_a(x, v) (u_f + u_a) of axis a, in chain order.
    #[inline(always)]
    fn linear_forces(&self, a: usize, x: &[Lanes<L>], v: &[Lanes<L>], f: &mut [Lanes<L>]) {
        let n = self.n;
        let (x, v, f) = (&x[..n], &v[..n], &mut f[..n]);
        for p in 0..n {
            f[p] = control::attract(
                self.damp[a][p],
                self.spring[a][p],
                x[p],
                v[p],
                self.goal[a][p],
            );
        }
        let (k, c, rest) = (&self.link_k[a], &self.link_c[a], &self.link_rest[a]);
        stencil(f, |j| {
            tension(k[j], c[j], rest[j], x[j + 1] - x[j], v[j + 1] - v[j])
        });
    }

    /// The analytic ν_i at q (0 for an agent without avoidance).
    #[inline(always)]
    fn nu(&self, i: usize, q: [Lanes<L>; 2]) -> Lanes<L> {
        if !self.avoids[i] || !self.nu_on {
            return Lanes::splat(0.0);
        }
        // two calls, so that the unlimited one is compiled without the select
        let unit = if self.sensing {
            control::nu_unit_of(
                q,
                self.obstacles_of(i),
                self.nu_d_min,
                Some(self.sensing_range),
            )
        } else {
            control::nu_unit_of(q, self.obstacles_of(i), self.nu_d_min, None)
        };
        self.nu_gain * unit
    }

    /// Agent i's explicit acceleration ((ν + Δν) R^⊥)/m + a_res, given its analytic ν; i is
    /// at chain positions (jx, jy).
    #[inline(always)]
    fn explicit_of(
        &self,
        i: usize,
        (jx, jy): (usize, usize),
        q: [Lanes<L>; 2],
        v: [Lanes<L>; 2],
        nu: Lanes<L>,
        r: &LaneResidual<L>,
    ) -> (Lanes<L>, Lanes<L>) {
        let residual = self.is_coleader[i].then(|| (r.dnu[i], r.accel[0][i], r.accel[1][i]));
        let goal = [self.goal[0][jx], self.goal[1][jy]];
        control::explicit_accel(nu, residual, q, v, goal, self.alpha, self.inv_mass[0][jx])
    }

    /// Explicit accelerations g(x, v) = ((ν + Δν) R^⊥)/m + a_res on both axes (chain order).
    #[inline(always)]
    fn explicit_accel(
        &self,
        x: &[Vec<Lanes<L>>; 2],
        v: &[Vec<Lanes<L>>; 2],
        r: &LaneResidual<L>,
        out: &mut [Vec<Lanes<L>>; 2],
    ) {
        for &i in &self.explicit {
            let (jx, jy) = (self.slot[0][i], self.slot[1][i]);
            let q = [x[0][jx], x[1][jy]];
            let (gx, gy) = self.explicit_of(i, (jx, jy), q, [v[0][jx], v[1][jy]], self.nu(i, q), r);
            out[0][jx] = gx;
            out[1][jy] = gy;
        }
    }

    /// Explicit accelerations and, from the same pass over the obstacles, per lane whether
    /// any agent is in contact and the largest substep a contact allows: ω·h ≤
    /// [`CONTACT_ROTATION_STEP`] with ω = max_i |ν_i + Δν_i| / m_i (bounded with Σ_k 1/d_k),
    /// and ‖q̇_i‖·h ≤ [`CONTACT_MOTION`]·d_i.
    #[inline(always)]
    fn explicit_accel_and_rate(
        &self,
        x: &[Vec<Lanes<L>>; 2],
        v: &[Vec<Lanes<L>>; 2],
        r: &LaneResidual<L>,
        out: &mut [Vec<Lanes<L>>; 2],
    ) -> ([f64; L], [bool; L]) {
        let zero = Lanes::<L>::splat(0.0);
        let mut rate = zero;
        let mut clearance = Lanes::<L>::splat(f64::INFINITY);
        for &i in &self.explicit {
            let (jx, jy) = (self.slot[0][i], self.slot[1][i]);
            let q = [x[0][jx], x[1][jy]];
            let vi = [v[0][jx], v[1][jy]];
            let (mut nu, mut bound, mut motion) = (zero, zero, zero);
            if self.avoids[i] && self.with_nu {
                let (obs, d_min) = (self.obstacles_of(i), self.nu_d_min);
                let t = if self.sensing {
                    control::nu_terms_of(q, obs, d_min, Some(self.sensing_range))
                } else {
                    control::nu_terms_of(q, obs, d_min, None)
                };
                nu = self.nu_gain * t.signed;
                bound = self.nu_gain * t.abs;
                clearance = clearance.min(t.clearance);
                motion = geometry::norm(vi[0], vi[1]) / t.nearest;
            }
            if self.is_coleader[i] {
                bound += r.dnu[i].abs();
            }
            let (gx, gy) = self.explicit_of(i, (jx, jy), q, vi, nu, r);
            out[0][jx] = gx;
            out[1][jy] = gy;
            rate = rate
                .max(bound * self.inv_mass[0][jx] / Lanes::splat(CONTACT_ROTATION_STEP))
                .max(motion / Lanes::splat(CONTACT_MOTION));
        }
        let h = std::array::from_fn(|l| {
            if rate.0[l] > 0.0 {
                1.0 / rate.0[l]
            } else {
                f64::INFINITY
            }
        });
        (h, std::array::from_fn(|l| clearance.0[l] <= 0.0))
    }
}

/// The residuals of a lane group, agent-indexed.
#[derive(Debug, Clone, Default)]
struct LaneResidual<const L: usize> {
    dnu: Vec<Lanes<L>>,
    accel: [Vec<Lanes<L>>; 2],
    /// The disturbance accelerations of every agent (read only while some lane has one).
    force: [Vec<Lanes<L>>; 2],
    /// Per lane: 1 where its disturbance is not zero.
    forced: Lanes<L>,
}

/// A factorised tridiagonal matrix (Thomas algorithm) per lane, in chain order.
#[derive(Debug, Clone, Default)]
struct Tridiag<const L: usize> {
    /// Sub/super-diagonal: off[i] couples chain positions i and i+1.
    off: Vec<Lanes<L>>,
    /// c'_i of the forward sweep.
    cp: Vec<Lanes<L>>,
    /// 1 / (diag_i − off_{i−1} c'_{i−1}).
    inv_denom: Vec<Lanes<L>>,
}

impl<const L: usize> Tridiag<L> {
    /// Factorise M + γh C + γ²h² K of axis a for substep h.
    #[inline(always)]
    fn factor(&mut self, lm: &LaneModel<L>, a: usize, gh: Lanes<L>) {
        let n = lm.n;
        let g2 = gh * gh;
        let z = Lanes::splat(0.0);
        self.off.resize(n.saturating_sub(1), z);
        self.cp.resize(n, z);
        self.inv_denom.resize(n, z);
        for k in 0..n.saturating_sub(1) {
            self.off[k] = -(gh * lm.link_c[a][k] + g2 * lm.link_k[a][k]);
        }
        for pos in 0..n {
            let mut d = lm.mass[a][pos] + gh * lm.damp[a][pos] + g2 * lm.spring[a][pos];
            if pos > 0 {
                d -= self.off[pos - 1];
            }
            if pos + 1 < n {
                d -= self.off[pos];
            }
            if pos > 0 {
                d -= self.off[pos - 1] * self.cp[pos - 1];
            }
            self.inv_denom[pos] = 1.0 / d;
            self.cp[pos] = if pos + 1 < n { self.off[pos] / d } else { z };
        }
    }
}

/// Solve both axes' systems in place (right-hand sides in chain order in, solutions out):
/// two independent recurrences of one length, in one loop.
#[inline(always)]
fn solve_both<const L: usize>(fac: &[Tridiag<L>; 2], rhs: &mut [Vec<Lanes<L>>; 2], n: usize) {
    if n == 0 {
        return;
    }
    let [f0, f1] = fac;
    let [r0, r1] = rhs;
    let (r0, r1) = (&mut r0[..n], &mut r1[..n]);
    let (off0, off1) = (&f0.off[..n - 1], &f1.off[..n - 1]);
    let (inv0, inv1) = (&f0.inv_denom[..n], &f1.inv_denom[..n]);
    let (cp0, cp1) = (&f0.cp[..n], &f1.cp[..n]);
    let mut y0 = r0[0] * inv0[0];
    let mut y1 = r1[0] * inv1[0];
    r0[0] = y0;
    r1[0] = y1;
    for p in 1..n {
        y0 = (r0[p] - off0[p - 1] * y0) * inv0[p];
        y1 = (r1[p] - off1[p - 1] * y1) * inv1[p];
        r0[p] = y0;
        r1[p] = y1;
    }
    for p in (0..n - 1).rev() {
        y0 = r0[p] - cp0[p] * y0;
        y1 = r1[p] - cp1[p] * y1;
        r0[p] = y0;
        r1[p] = y1;
    }
}

/// Where an implicit stage writes its (X, V): the stage slots or the new state.
#[derive(Clone, Copy)]
enum StageOut {
    Stage,
    NewState,
}

/// The kind of substep a lane takes in one round of its group.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// Finished, failed, or not a lane of this group.
    Idle,
    /// An attempted step of the lanes' ARK pair under error control.
    Ark,
    /// An ARS(2,2,2) contact substep.
    Contact,
}

/// One lane's place in its control step.
#[derive(Debug, Clone, Copy)]
struct Progress {
    t0: f64,
    done: f64,
    accepted: usize,
    rejected: usize,
    /// The counts at the start of the trace's chunk.
    base_accepted: usize,
    base_rejected: usize,
    /// Time (s) of the accepted substeps that start with a robot saturated, and its value at
    /// the start of the chunk.
    saturated: f64,
    base_saturated: f64,
    /// States of a chunk of this control step (the trace pauses it when full).
    chunk: usize,
    retried: bool,
    kind: Kind,
    h: f64,
    rem: f64,
    clipped: bool,
    /// The step-size controller starts anew at this control step ([`LaneWork::start_step`]).
    restart: bool,
}

impl Progress {
    const IDLE: Progress = Progress {
        t0: 0.0,
        done: 0.0,
        accepted: 0,
        rejected: 0,
        base_accepted: 0,
        base_rejected: 0,
        saturated: 0.0,
        base_saturated: 0.0,
        chunk: 0,
        retried: false,
        kind: Kind::Idle,
        h: 0.0,
        rem: 0.0,
        clipped: false,
        restart: false,
    };
}

/// One environment's share of a lane group's step: its state (advanced in place), its
/// residual and its integrator (step-size controller memory, counters, trace).
pub struct Lane<'a> {
    /// The model.
    pub model: &'a Model,
    /// The state.
    pub state: &'a mut State,
    /// The residual held over the control step.
    pub res: &'a Residual,
    /// The environment's integrator.
    pub integ: &'a mut Integrator,
}

/// The workspace of a lane group: stage values and solves, L lanes wide. No allocation per
/// step once sized.
#[derive(Debug, Clone, Default)]
pub struct LaneWork<const L: usize> {
    fac: [Tridiag<L>; 2],
    fac_h: Option<Lanes<L>>,
    /// Stage velocities V_j (the position part of f_I), per stage and axis.
    kv: [[Vec<Lanes<L>>; 2]; MAX_STAGES],
    /// Stage implicit accelerations (u_f + u_a)/m at Y_j.
    ki: [[Vec<Lanes<L>>; 2]; MAX_STAGES],
    /// Stage explicit accelerations at Y_j.
    ke: [[Vec<Lanes<L>>; 2]; MAX_STAGES],
    /// The state y_n.
    x0: [Vec<Lanes<L>>; 2],
    v0: [Vec<Lanes<L>>; 2],
    xs: [Vec<Lanes<L>>; 2],
    vs: [Vec<Lanes<L>>; 2],
    xst: [Vec<Lanes<L>>; 2],
    vst: [Vec<Lanes<L>>; 2],
    xn: [Vec<Lanes<L>>; 2],
    vn: [Vec<Lanes<L>>; 2],
    /// Right-hand sides of the two axes' tridiagonal solves.
    rhs: [Vec<Lanes<L>>; 2],
    res: LaneResidual<L>,
    /// The saturation wrote the explicit terms of agents without one (`ke`): they are
    /// zeroed when the group stops saturating.
    ke_dirty: bool,
    /// Per lane: 1 where some robot is saturated at y_n (stage 1), else 0.
    sat0: Lanes<L>,
    /// Some lane's residual has a disturbance force (`LaneResidual::force`).
    forced: bool,
}

impl<const L: usize> LaneWork<L> {
    fn size(&mut self, n: usize) {
        if self.x0[0].len() == n {
            return;
        }
        let z = Lanes::splat(0.0);
        let all = self
            .kv
            .iter_mut()
            .chain(self.ki.iter_mut())
            .chain(self.ke.iter_mut())
            .chain([
                &mut self.x0,
                &mut self.v0,
                &mut self.xs,
                &mut self.vs,
                &mut self.xst,
                &mut self.vst,
                &mut self.xn,
                &mut self.vn,
                &mut self.rhs,
                &mut self.res.accel,
                &mut self.res.force,
            ]);
        for pair in all {
            for v in pair.iter_mut() {
                v.clear();
                v.resize(n, z);
            }
        }
        self.res.dnu.clear();
        self.res.dnu.resize(n, z);
        self.fac_h = None;
    }

    /// The right-hand side of an implicit stage of axis a into `rhs`:
    /// M v* + γh F_a(x*, 0), F_a(x, 0) = −bα(x − C) on co-leaders plus the chain's springs.
    #[inline(always)]
    fn stage_rhs(&mut self, lm: &LaneModel<L>, a: usize, gh: Lanes<L>) {
        let n = lm.n;
        let (xs, vs, rhs) = (&self.xs[a][..n], &self.vs[a][..n], &mut self.rhs[a][..n]);
        for p in 0..n {
            rhs[p] = -lm.spring[a][p] * (xs[p] - lm.goal[a][p]);
        }
        let (k, rest) = (&lm.link_k[a], &lm.link_rest[a]);
        stencil(rhs, |j| spring_tension(k[j], rest[j], xs[j + 1] - xs[j]));
        for p in 0..n {
            rhs[p] = lm.mass[a][p] * vs[p] + gh * rhs[p];
        }
    }

    /// The implicit stage of both axes from the predictor (xs, vs):
    /// (M + γhC_a + γ²h²K_a) V = M v* + γh F_a(x*, 0), X = x* + γh V, into `into`.
    #[inline(always)]
    fn solve_stage(&mut self, lm: &LaneModel<L>, gh: Lanes<L>, into: StageOut) {
        let n = lm.n;
        for a in 0..2 {
            self.stage_rhs(lm, a, gh);
        }
        solve_both(&self.fac, &mut self.rhs, n);
        let (xout, vout) = match into {
            StageOut::Stage => (&mut self.xst, &mut self.vst),
            StageOut::NewState => (&mut self.xn, &mut self.vn),
        };
        for a in 0..2 {
            let (rhs, xs) = (&self.rhs[a][..n], &self.xs[a][..n]);
            let (xo, vo) = (&mut xout[a][..n], &mut vout[a][..n]);
            for p in 0..n {
                vo[p] = rhs[p];
                xo[p] = xs[p] + gh * rhs[p];
            }
        }
    }

    /// Factorise M + γh C_a + γ²h² K_a for the products gh = γh (cached).
    #[inline(always)]
    fn factor(&mut self, lm: &LaneModel<L>, gh: Lanes<L>) {
        if self.fac_h != Some(gh) {
            for a in 0..2 {
                self.fac[a].factor(lm, a, gh);
            }
            self.fac_h = Some(gh);
        }
    }

    /// The error estimate e = (e_x, e_v) in (xs, vs), both axes, replaced by
    /// (I − γh J_I)⁻¹ e, J_I the Jacobian of the implicit part (see the module
    /// documentation): (M + γhC_a + γ²h²K_a) ẽ_v = M e_v − γh K_a e_x,
    /// ẽ_x = e_x + γh ẽ_v.
    #[inline(always)]
    fn filter_error(&mut self, lm: &LaneModel<L>, gh: Lanes<L>) {
        let n = lm.n;
        for a in 0..2 {
            let (ex, ev, rhs) = (&self.xs[a][..n], &self.vs[a][..n], &mut self.rhs[a][..n]);
            for p in 0..n {
                rhs[p] = -lm.spring[a][p] * ex[p];
            }
            let k = &lm.link_k[a];
            stencil(rhs, |j| stiffness_tension(k[j], ex[j + 1] - ex[j]));
            for p in 0..n {
                rhs[p] = lm.mass[a][p] * ev[p] + gh * rhs[p];
            }
        }
        solve_both(&self.fac, &mut self.rhs, n);
        for a in 0..2 {
            let rhs = &self.rhs[a][..n];
            let (ex, ev) = (&mut self.xs[a][..n], &mut self.vs[a][..n]);
            for p in 0..n {
                ev[p] = rhs[p];
                ex[p] += gh * rhs[p];
            }
        }
    }

    /// Stage 1 (explicit) at y_n: V_1 = v_n, the linear accelerations, and the explicit
    /// term with, per lane, the largest contact substep and the contact flag.
    #[inline(always)]
    fn first_stage(&mut self, lm: &LaneModel<L>) -> ([f64; L], [bool; L]) {
        for a in 0..2 {
            lm.linear_forces(a, &self.x0[a], &self.v0[a], &mut self.ki[0][a]);
            for p in 0..lm.n {
                self.kv[0][a][p] = self.v0[a][p];
                self.ki[0][a][p] *= lm.inv_mass[a][p];
            }
        }
        let out = lm.explicit_accel_and_rate(&self.x0, &self.v0, &self.res, &mut self.ke[0]);
        self.sat0 = Lanes::splat(0.0);
        if lm.saturating || self.forced {
            self.sat0 = self.saturate(lm, 0, false);
        }
        out
    }

    /// The actuator limit u_max on the explicit terms of stage `st`, every agent
    /// ([`control::saturate`]): with the stage's implicit accelerations (`ki[st]`, forces
    /// when `forces`, divided by the mass here), where an agent's commanded acceleration
    /// exceeds u_max its explicit term is replaced by the saturated acceleration minus the
    /// implicit one. The implicit part stays the linear one; the kink of the saturation is
    /// on the explicit side, evaluated at the stage values. Then the held disturbance
    /// acceleration of every agent is added (where it is not 0: a select). Returns 1 per lane
    /// where some agent is saturated.
    #[inline(always)]
    fn saturate(&mut self, lm: &LaneModel<L>, st: usize, forces: bool) -> Lanes<L> {
        let z = Lanes::splat(0.0);
        let mut any = z;
        for i in 0..lm.n {
            let (jx, jy) = (lm.slot[0][i], lm.slot[1][i]);
            let mut ki = [self.ki[st][0][jx], self.ki[st][1][jy]];
            if forces {
                ki[0] *= lm.inv_mass[0][jx];
                ki[1] *= lm.inv_mass[1][jy];
            }
            let ke = if lm.is_explicit[i] {
                [self.ke[st][0][jx], self.ke[st][1][jy]]
            } else {
                [z, z]
            };
            let (mut out, mut flag) = (ke, z);
            if lm.saturating {
                (out, flag) = control::saturate(ki, ke, lm.u_max);
            }
            if self.forced {
                // the disturbance, an external force, is not saturated
                let d = [self.res.force[0][i], self.res.force[1][i]];
                for a in 0..2 {
                    out[a] = d[a].abs().select_le(z, out[a], out[a] + d[a]);
                }
            }
            self.ke[st][0][jx] = out[0];
            self.ke[st][1][jy] = out[1];
            any = any.max(flag);
        }
        self.ke_dirty = true;
        any
    }

    /// One substep of the globally stiffly accurate IMEX scheme ARS(2,2,2) (Ascher, Ruuth &
    /// Spiteri 1997), used in contacts (see [`crate::model::dynamics`]). `ke[0]` holds the
    /// explicit term at y_n. The result goes to (xn, vn).
    #[inline(always)]
    fn contact_substep(&mut self, lm: &LaneModel<L>, h: Lanes<L>) {
        let n = lm.n;
        let gh = ARS_GAMMA * h;
        self.factor(lm, gh);
        for a in 0..2 {
            for p in 0..n {
                self.xs[a][p] = self.x0[a][p];
                self.vs[a][p] = self.v0[a][p] + gh * self.ke[0][a][p];
            }
        }
        self.solve_stage(lm, gh, StageOut::Stage);
        let mut g2 = std::mem::take(&mut self.ke[1]);
        lm.explicit_accel(&self.xst, &self.vst, &self.res, &mut g2);
        self.ke[1] = g2;
        let w = h * Lanes::splat(1.0 - ARS_GAMMA);
        for a in 0..2 {
            lm.linear_forces(a, &self.xst[a], &self.vst[a], &mut self.ki[1][a]);
        }
        if lm.saturating || self.forced {
            self.saturate(lm, 1, true);
        }
        for a in 0..2 {
            for p in 0..n {
                self.xs[a][p] = self.x0[a][p] + w * self.vst[a][p];
                self.vs[a][p] = self.v0[a][p]
                    + w * self.ki[1][a][p] * lm.inv_mass[a][p]
                    + h * (ARS_DELTA * self.ke[0][a][p] + (1.0 - ARS_DELTA) * self.ke[1][a][p]);
            }
        }
        self.solve_stage(lm, gh, StageOut::NewState);
    }

    /// One attempted substep of length h per lane from y_n (stage 1 already evaluated) with
    /// the lanes' pair: writes the candidate into (xn, vn) and returns the WRMS norm of its
    /// error estimate.
    #[inline(always)]
    fn attempt(&mut self, lm: &LaneModel<L>, h: Lanes<L>) -> Lanes<L> {
        match lm.method {
            Method::Ark3 => self.attempt_with(lm, h, &ARK3),
            Method::Ark4 => self.attempt_with(lm, h, &ARK4),
            Method::Ark5 => self.attempt_with(lm, h, &ARK5),
        }
    }

    /// [`LaneWork::attempt`] with the pair `pair` of S stages. Terms of a zero coefficient
    /// are left out (the tableau is a constant: the test is compiled away).
    #[inline(always)]
    fn attempt_with<const S: usize>(
        &mut self,
        lm: &LaneModel<L>,
        h: Lanes<L>,
        pair: &Pair<S>,
    ) -> Lanes<L> {
        let (ae, ai, b, bhat) = (&pair.ae, &pair.ai, &pair.b, &pair.bhat);
        let gh = pair.gamma * h;
        self.factor(lm, gh);
        let n = lm.n;
        let z = Lanes::splat(0.0);
        // 1 in the lanes where a robot is saturated at some stage
        let mut saturated = self.sat0;
        for st in 1..S {
            for a in 0..2 {
                // predictor: x* = x_n + h Σ_j a^I_sj V_j, v* = v_n + h Σ_j (a^E_sj g_j + a^I_sj f_j)
                let (kv, ke, ki) = (&self.kv, &self.ke, &self.ki);
                let (x0, v0) = (&self.x0[a][..n], &self.v0[a][..n]);
                let (xs, vs) = (&mut self.xs[a][..n], &mut self.vs[a][..n]);
                for i in 0..n {
                    let (mut x, mut v) = (z, z);
                    for j in 0..st {
                        let (ci, ce) = (ai[st][j], ae[st][j]);
                        if ci != 0.0 || ce != 0.0 {
                            x += ci * kv[j][a][i];
                            v += ce * ke[j][a][i] + ci * ki[j][a][i];
                        }
                    }
                    xs[i] = x0[i] + h * x;
                    vs[i] = v0[i] + h * v;
                }
            }
            self.solve_stage(lm, gh, StageOut::Stage);
            let inv_gh = 1.0 / gh;
            for a in 0..2 {
                let (vst, vs) = (&self.vst[a][..n], &self.vs[a][..n]);
                let (kv, ki) = (&mut self.kv[st][a][..n], &mut self.ki[st][a][..n]);
                for i in 0..n {
                    kv[i] = vst[i];
                    ki[i] = (vst[i] - vs[i]) * inv_gh;
                }
            }
            let mut ke = std::mem::take(&mut self.ke[st]);
            lm.explicit_accel(&self.xst, &self.vst, &self.res, &mut ke);
            self.ke[st] = ke;
            if lm.saturating || self.forced {
                saturated = saturated.max(self.saturate(lm, st, false));
            }
        }
        for a in 0..2 {
            // the new state into (xn, vn) and the raw estimate y − ŷ into (xs, vs)
            let (kv, ke, ki) = (&self.kv, &self.ke, &self.ki);
            let (x0, v0) = (&self.x0[a][..n], &self.v0[a][..n]);
            let (xn, vn) = (&mut self.xn[a][..n], &mut self.vn[a][..n]);
            let (ex, ev) = (&mut self.xs[a][..n], &mut self.vs[a][..n]);
            for i in 0..n {
                let (mut x, mut v, mut e, mut f) = (z, z, z, z);
                for j in 0..S {
                    let (b, d) = (b[j], b[j] - bhat[j]);
                    if b != 0.0 || d != 0.0 {
                        let acc = ke[j][a][i] + ki[j][a][i];
                        x += b * kv[j][a][i];
                        v += b * acc;
                        e += d * kv[j][a][i];
                        f += d * acc;
                    }
                }
                xn[i] = x0[i] + h * x;
                vn[i] = v0[i] + h * v;
                ex[i] = e * h;
                ev[i] = f * h;
            }
        }
        // where a robot is saturated, the stiff forces of its chain links are on the
        // explicit side (the saturation's correction), which the implicit stages do not
        // damp: there the raw estimate is judged
        let raw = lm.saturating.then(|| self.error_norm(lm));
        // filtered through (I − γh J_I)⁻¹ (see `filter_error`)
        self.filter_error(lm, gh);
        let filtered = self.error_norm(lm);
        match raw {
            Some(raw) => Lanes(std::array::from_fn(|l| {
                if saturated.0[l] > 0.0 {
                    raw.0[l]
                } else {
                    filtered.0[l]
                }
            })),
            None => filtered,
        }
    }

    /// The WRMS norm of the error estimate in (xs, vs) against the step from (x0, v0) to
    /// (xn, vn), summed agent by agent, axis after axis.
    #[inline(always)]
    fn error_norm(&self, lm: &LaneModel<L>) -> Lanes<L> {
        let mut sum = Lanes::splat(0.0);
        for a in 0..2 {
            for &p in &lm.slot[a] {
                let wx = lm.atol + lm.rtol * self.x0[a][p].abs().max(self.xn[a][p].abs());
                let wv = lm.atol_v + lm.rtol * self.v0[a][p].abs().max(self.vn[a][p].abs());
                let (ex, ev) = (self.xs[a][p] / wx, self.vs[a][p] / wv);
                sum += ex * ex + ev * ev;
            }
        }
        (sum / Lanes::splat((4 * lm.n) as f64)).sqrt()
    }

    /// Lane l takes its candidate (xn, vn) of a substep of length h as its new state,
    /// writes it to its environment's [`State`], records it in its trace, and moves its time
    /// on (exactly dt on its last substep).
    #[inline(always)]
    fn accept(
        &mut self,
        lm: &LaneModel<L>,
        l: usize,
        lane: &mut Lane<'_>,
        pr: &mut Progress,
        dt: f64,
    ) -> Result<()> {
        let s = &mut *lane.state;
        for a in 0..2 {
            for (p, &i) in lm.order[a].iter().enumerate() {
                let (x, v) = (self.xn[a][p].0[l], self.vn[a][p].0[l]);
                self.x0[a][p].0[l] = x;
                self.v0[a][p].0[l] = v;
                s.x[a][i] = x;
                s.v[a][i] = v;
            }
        }
        if self.sat0.0[l] > 0.0 {
            pr.saturated += pr.h;
        }
        pr.done = if pr.h == pr.rem { dt } else { pr.done + pr.h };
        s.t = pr.t0 + pr.done;
        pr.accepted += 1;
        let tr = &mut lane.integ.trace;
        tr.h.push(pr.h);
        tr.push(s)
    }

    /// A model, its state and its residual into lane l (the model repacked only if the lane
    /// held another one).
    #[inline(always)]
    fn load(&mut self, lm: &mut LaneModel<L>, l: usize, m: &Model, s: &State, r: &Residual) {
        if lm.set_lane(l, m) {
            // the lane's matrices changed: refactorise whatever the step sizes
            self.fac_h = None;
        }
        self.res.forced.0[l] = if r.force.iter().flatten().any(|&d| d != 0.0) {
            1.0
        } else {
            0.0
        };
        self.forced = self.res.forced.0.iter().any(|&f| f > 0.0);
        if self.ke_dirty && !lm.saturating && !self.forced {
            // agents without an explicit term have a zero one again (every stage's explicit
            // terms are evaluated before they are read)
            let z = Lanes::splat(0.0);
            for ke in self.ke.iter_mut().flatten() {
                ke.iter_mut().for_each(|g| *g = z);
            }
            self.ke_dirty = false;
        }
        for a in 0..2 {
            for (p, &i) in lm.order[a].iter().enumerate() {
                self.x0[a][p].0[l] = s.x[a][i];
                self.v0[a][p].0[l] = s.v[a][i];
            }
            for i in 0..lm.n {
                self.res.accel[a][i].0[l] = r.accel[a][i];
            }
        }
        for i in 0..lm.n {
            self.res.dnu[i].0[l] = r.dnu[i];
        }
        if self.forced {
            for a in 0..2 {
                for i in 0..lm.n {
                    self.res.force[a][i].0[l] = r.force[a].get(i).copied().unwrap_or(0.0);
                }
            }
        }
    }

    /// Lane l takes the next environment of `lanes` (from `*next` on) whose control step has
    /// work to do: its index and its progress; None when none is left. An environment
    /// whose step is over at once (an error, or dt ≤ 0) has its result in `out` and is
    /// passed over.
    #[inline(always)]
    fn take_next(
        &mut self,
        lm: &mut LaneModel<L>,
        l: usize,
        lanes: &mut [Lane<'_>],
        out: &mut [Result<()>],
        next: &mut usize,
        dt: f64,
    ) -> Option<(usize, Progress)> {
        while *next < lanes.len() {
            let e = *next;
            *next += 1;
            let lane = &mut lanes[e];
            self.load(lm, l, lane.model, lane.state, lane.res);
            if let Some(p) = Self::begin(lane, &mut out[e], dt) {
                return Some((e, p));
            }
        }
        None
    }

    /// The start of environment e's control step in lane l: its checks, its trace, its
    /// first step size. None if it is already over (an error, or dt ≤ 0), with its result
    /// in `out`.
    #[inline(always)]
    fn begin(lane: &mut Lane<'_>, out: &mut Result<()>, dt: f64) -> Option<Progress> {
        let max_substep = lane.model.max_substep;
        if dt / max_substep > MAX_SUBSTEPS as f64 {
            *out = Err(StepError::max_substep_too_small(max_substep, dt));
            return None;
        }
        let n = lane.model.n;
        let chunk = lane
            .integ
            .chunk_states
            .unwrap_or_else(|| Trace::chunk_states(n))
            .max(2);
        lane.integ.trace.clear(n);
        if let Err(e) = lane.integ.trace.reserve_for(n, dt / max_substep, chunk) {
            lane.integ.paused = None;
            *out = Err(e);
            return None;
        }
        if let Err(e) = lane.integ.trace.push(lane.state) {
            lane.integ.paused = None;
            *out = Err(e);
            return None;
        }
        if let Some(mut p) = lane.integ.paused.take() {
            // a paused control step goes on from its last accepted substep (the trace's
            // first state now), its controller untouched
            p.base_accepted = p.accepted;
            p.base_rejected = p.rejected;
            p.base_saturated = p.saturated;
            p.chunk = chunk;
            p.kind = Kind::Ark;
            return Some(p);
        }
        let mut p = Progress {
            t0: lane.state.t,
            kind: Kind::Ark,
            chunk,
            ..Progress::IDLE
        };
        // a control step of dt ≤ 0 takes no substep (and leaves a restart to the next one)
        if !(0.0 < dt) {
            *out = finish(lane, &mut p, dt);
            return None;
        }
        p.restart = lane.integ.restarts(lane.model, lane.res);
        Some(p)
    }

    /// Advance every environment of `lanes` by one control step dt, its residual held
    /// constant, under error control (see the module documentation): L at a time, one per
    /// lane, a lane taking the next environment as soon as its own has finished. Every
    /// model must [`LaneModel::fits`] `lm`. The result of environment e is `out[e]`; on an
    /// error its state is left at its last accepted substep.
    ///
    /// This is the scheduling: each round, [`LaneWork::plan`] gives every busy lane its
    /// next substep, the ARK attempts and the contact substeps are computed for all lanes
    /// at once and each lane keeps its own ([`LaneWork::judge_attempts`],
    /// [`LaneWork::take_contacts`]), and a lane whose environment is done takes the next.
    #[inline(always)]
    pub fn step(
        &mut self,
        lm: &mut LaneModel<L>,
        lanes: &mut [Lane<'_>],
        out: &mut [Result<()>],
        dt: f64,
    ) {
        let n = lm.n;
        assert!(!lanes.is_empty() && out.len() == lanes.len());
        self.size(n);
        // which environment each lane holds, and the next one to take
        let mut env: [Option<usize>; L] = [None; L];
        let mut pr = [Progress::IDLE; L];
        let mut next = 0;
        for l in 0..L {
            if let Some((e, p)) = self.take_next(lm, l, lanes, out, &mut next, dt) {
                env[l] = Some(e);
                pr[l] = p;
            }
        }
        // whether stage 1 (and the contact test) is that of the lanes' current states
        let mut fresh = false;
        let (mut h_contact, mut touching) = ([0.0; L], [false; L]);
        while env.iter().any(Option::is_some) {
            if !fresh {
                (h_contact, touching) = self.first_stage(lm);
                fresh = true;
                if (0..L).any(|l| env[l].is_some() && pr[l].restart) {
                    self.restart(lm, lanes, &env, &mut pr);
                }
            }
            let (h, any_ark, any_contact) =
                Self::plan(lm, lanes, out, &env, &mut pr, (&h_contact, &touching), dt);
            if any_ark {
                let mut err = self.attempt(lm, h);
                // in a contact the tolerances are sim.contact_tol_scale times the others
                for l in 0..L {
                    if touching[l] {
                        err.0[l] *= lm.contact_inv_scale[l];
                    }
                }
                fresh &= !self.judge_attempts(lm, lanes, out, &env, &mut pr, err, dt);
            }
            if any_contact {
                self.contact_substep(lm, h);
                fresh &= !self.take_contacts(lm, lanes, out, &env, &mut pr, dt);
            }
            // a lane whose environment has finished takes the next one
            for l in 0..L {
                if env[l].is_none() || pr[l].kind != Kind::Idle {
                    continue;
                }
                env[l] = None;
                if let Some((e, p)) = self.take_next(lm, l, lanes, out, &mut next, dt) {
                    env[l] = Some(e);
                    pr[l] = p;
                    fresh = false;
                }
            }
        }
    }

    /// The lanes whose control step restarts the controller take the starting step size
    /// of [`LaneWork::start_step`] (stage 1 holds the right-hand side at their state), the
    /// PI controller's memory is cleared (‖err_n−1‖ = 1), and the elementary controller's
    /// ramp begins (see the module documentation).
    #[inline(always)]
    fn restart(
        &mut self,
        lm: &LaneModel<L>,
        lanes: &mut [Lane<'_>],
        env: &[Option<usize>; L],
        pr: &mut [Progress; L],
    ) {
        let h = self.start_step(lm);
        for l in 0..L {
            let (Some(e), true) = (env[l], pr[l].restart) else {
                continue;
            };
            let integ = &mut *lanes[e].integ;
            integ.h_next = h[l];
            integ.err_prev = 1.0;
            integ.ramp = true;
            pr[l].restart = false;
        }
    }

    /// The starting step size of Hairer, Nørsett & Wanner (Solving ODEs I, II.4) per lane,
    /// on the right-hand side f = (v, (F(x, v) + g(x, v))/m) at y_0 (stage 1 must hold it),
    /// in the controller's weighted RMS norm with the weights of y_0,
    /// sc_c = atol + rtol·|y_0,c|:
    ///
    /// ```text
    /// d0 = ‖y_0‖,  d1 = ‖f(y_0)‖,  h0 = 0.01 d0/d1   (1e-6 s if d0 or d1 < 1e-5)
    /// y_1 = y_0 + h0 f(y_0),  d2 = ‖f(y_1) − f(y_0)‖ / h0
    /// h1 = (0.01 / max(d1, d2))^(1/3)   (max(1e-6 s, 1e-3 h0) if max(d1, d2) ≤ 1e-15)
    /// h  = min(100 h0, h1)
    /// ```
    ///
    /// The exponent is 1/3 for every pair ([`START_EXPONENT`]). d2 measures the
    /// whole right-hand side's change, the stiff chain's included, so h1 is the step at
    /// which a jump of the explicit term (the held residual) excites the chain's fast modes
    /// no more than the tolerance allows: the first attempt after a jump is accepted where
    /// the carried step size started a cascade of rejections. f includes the actuator limit
    /// and the disturbance where a lane has them. Uses (xs, vs) and stage 2's slots as
    /// scratch.
    #[inline(always)]
    fn start_step(&mut self, lm: &LaneModel<L>) -> [f64; L] {
        let n = lm.n;
        let k_e = START_EXPONENT;
        let z = Lanes::<L>::splat(0.0);
        let (mut d0, mut d1) = (z, z);
        for a in 0..2 {
            for &p in &lm.slot[a] {
                let (x, v) = (self.x0[a][p], self.v0[a][p]);
                let acc = self.ki[0][a][p] + self.ke[0][a][p];
                let (wx, wv) = (lm.atol + lm.rtol * x.abs(), lm.atol_v + lm.rtol * v.abs());
                let (yx, yv, fx, fv) = (x / wx, v / wv, v / wx, acc / wv);
                d0 += yx * yx + yv * yv;
                d1 += fx * fx + fv * fv;
            }
        }
        let count = Lanes::splat((4 * n) as f64);
        let (d0, d1) = ((d0 / count).sqrt(), (d1 / count).sqrt());
        let h0 = Lanes::<L>(std::array::from_fn(|l| {
            if d0.0[l] < 1e-5 || d1.0[l] < 1e-5 {
                1e-6
            } else {
                0.01 * d0.0[l] / d1.0[l]
            }
        }));
        for a in 0..2 {
            for p in 0..n {
                let acc = self.ki[0][a][p] + self.ke[0][a][p];
                self.xs[a][p] = self.x0[a][p] + h0 * self.v0[a][p];
                self.vs[a][p] = self.v0[a][p] + h0 * acc;
            }
        }
        let mut ke = std::mem::take(&mut self.ke[1]);
        lm.explicit_accel(&self.xs, &self.vs, &self.res, &mut ke);
        self.ke[1] = ke;
        for a in 0..2 {
            lm.linear_forces(a, &self.xs[a], &self.vs[a], &mut self.ki[1][a]);
        }
        if lm.saturating || self.forced {
            // f(y_1) with the actuator limit and the disturbance, as stage 1 has them: every
            // agent's explicit term is then written, none left from an earlier substep
            self.saturate(lm, 1, true);
        }
        let mut d2 = z;
        for a in 0..2 {
            for &p in &lm.slot[a] {
                let (x, v) = (self.x0[a][p], self.v0[a][p]);
                let acc0 = self.ki[0][a][p] + self.ke[0][a][p];
                let acc1 = self.ki[1][a][p] * lm.inv_mass[a][p] + self.ke[1][a][p];
                let (wx, wv) = (lm.atol + lm.rtol * x.abs(), lm.atol_v + lm.rtol * v.abs());
                let (fx, fv) = ((self.vs[a][p] - v) / wx, (acc1 - acc0) / wv);
                d2 += fx * fx + fv * fv;
            }
        }
        let d2 = (d2 / count).sqrt() / h0;
        std::array::from_fn(|l| {
            let d = d1.0[l].max(d2.0[l]);
            let h1 = if d <= 1e-15 {
                (h0.0[l] * 1e-3).max(1e-6)
            } else {
                (0.01 / d).powf(k_e)
            };
            (100.0 * h0.0[l]).min(h1)
        })
    }

    /// Each busy lane's next substep: a contact substep where its state touches an
    /// obstacle (of at most its contact bound), else an ARK attempt of the size its
    /// controller proposes; both land on the control step. A lane out of attempts fails.
    /// Returns the substep sizes and whether any lane attempts and any takes a contact
    /// substep.
    #[inline(always)]
    fn plan(
        lm: &LaneModel<L>,
        lanes: &mut [Lane<'_>],
        out: &mut [Result<()>],
        env: &[Option<usize>; L],
        pr: &mut [Progress; L],
        (h_contact, touching): (&[f64; L], &[bool; L]),
        dt: f64,
    ) -> (Lanes<L>, bool, bool) {
        let mut h = Lanes::splat(dt);
        let (mut any_ark, mut any_contact) = (false, false);
        for l in 0..L {
            let Some(e) = env[l] else {
                continue;
            };
            let p = &mut pr[l];
            let max_substep = lm.max_substep[l];
            p.rem = dt - p.done;
            if let Err(error) = crate::interrupt::poll(lm.n as u64) {
                out[e] = fail(&mut lanes[e], p, error);
            } else if touching[l] && lm.ars_contacts[l] {
                p.kind = Kind::Contact;
                (p.h, _) = land(h_contact[l].min(max_substep), p.rem);
                any_contact = true;
            } else if p.accepted + p.rejected >= MAX_SUBSTEPS {
                let error =
                    StepError::too_many_attempts(p.t0, max_substep, dt, lm.rtol.0[l], lm.atol.0[l]);
                out[e] = fail(&mut lanes[e], p, error);
            } else {
                p.kind = Kind::Ark;
                (p.h, p.clipped) = land(lanes[e].integ.h_next.min(max_substep), p.rem);
                any_ark = true;
            }
            h.0[l] = p.h;
        }
        (h, any_ark, any_contact)
    }

    /// The ARK lanes after an attempt of error norms `err`: an accepted attempt becomes the
    /// lane's state and its controller proposes the next size ([`StepControl::accepted`]);
    /// a rejected one is retried smaller ([`StepControl::rejected`]), or fails below
    /// [`MIN_SUBSTEP`]. Returns whether any lane's state moved.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn judge_attempts(
        &mut self,
        lm: &LaneModel<L>,
        lanes: &mut [Lane<'_>],
        out: &mut [Result<()>],
        env: &[Option<usize>; L],
        pr: &mut [Progress; L],
        err: Lanes<L>,
        dt: f64,
    ) -> bool {
        let mut moved = false;
        for l in 0..L {
            let (Some(e), Kind::Ark) = (env[l], pr[l].kind) else {
                continue;
            };
            let (p, lane) = (&mut pr[l], &mut lanes[e]);
            let err = err.0[l];
            if err <= 1.0 {
                StepControl::accepted(lm.control(), lane.integ, p, err);
                let kept = self.accept(lm, l, lane, p, dt);
                p.retried = false;
                moved = true;
                if let Err(error) = kept {
                    out[e] = fail(lane, p, error);
                } else if !(p.done < dt) {
                    out[e] = finish(lane, p, dt);
                } else if lane.integ.trace.states() >= p.chunk {
                    pause(lane, p);
                }
            } else if !StepControl::rejected(lm.control(), lane.integ, p, err) {
                let error =
                    StepError::step_too_small(lane.state.t, lm.rtol.0[l], lm.atol.0[l], err);
                out[e] = fail(lane, p, error);
            }
        }
        moved
    }

    /// The contact lanes after a contact substep: each takes it as its state (no error
    /// test), and fails when out of attempts. Returns whether any lane's state moved.
    #[inline(always)]
    fn take_contacts(
        &mut self,
        lm: &LaneModel<L>,
        lanes: &mut [Lane<'_>],
        out: &mut [Result<()>],
        env: &[Option<usize>; L],
        pr: &mut [Progress; L],
        dt: f64,
    ) -> bool {
        let mut moved = false;
        for l in 0..L {
            let (Some(e), Kind::Contact) = (env[l], pr[l].kind) else {
                continue;
            };
            let (p, lane) = (&mut pr[l], &mut lanes[e]);
            let kept = self.accept(lm, l, lane, p, dt);
            moved = true;
            if let Err(error) = kept {
                out[e] = fail(lane, p, error);
            } else if p.accepted + p.rejected >= MAX_SUBSTEPS {
                let error = StepError::contact_too_long(p.t0, dt);
                out[e] = fail(lane, p, error);
            } else if !(p.done < dt) {
                out[e] = finish(lane, p, dt);
            } else if lane.integ.trace.states() >= p.chunk {
                pause(lane, p);
            }
        }
        moved
    }
}

/// The step-size controller of the ARK attempts, on an environment's integrator memory
/// (see the module documentation): Gustafsson's PI controller after an accepted attempt,
/// a shrink after a rejected one.
struct StepControl;

impl StepControl {
    /// After an accepted attempt of error norm `err`: the next step size (never larger
    /// right after a rejection; never below the wanted size that landing on the control
    /// step cut) and the controller's memory. The PI controller's factor, or the elementary
    /// one's, 0.9 ‖err‖^(−1/3), in the ramp after a restart (see the module documentation).
    #[inline(always)]
    fn accepted(k: Control, ctl: &mut Integrator, p: &Progress, err: f64) {
        let en = err.max(1e-10);
        let mut fac = if ctl.ramp {
            ctl.ramp = en < k.ramp_end || p.accepted == 0;
            (SAFETY * en.powf(-k.k_e)).clamp(0.2, 5.0)
        } else {
            (SAFETY * en.powf(-k.k_i) * ctl.err_prev.powf(k.k_p)).clamp(0.2, 5.0)
        };
        if p.retried {
            fac = fac.min(1.0);
        }
        let proposal = p.h * fac;
        ctl.h_next = if p.clipped {
            proposal.max(ctl.h_next)
        } else {
            proposal
        };
        ctl.err_prev = en;
    }

    /// After a rejected attempt of error norm `err`: the counters and the retry's step
    /// size; false if that size fell below [`MIN_SUBSTEP`].
    #[inline(always)]
    fn rejected(k: Control, ctl: &mut Integrator, p: &mut Progress, err: f64) -> bool {
        p.rejected += 1;
        p.retried = true;
        ctl.ramp = false;
        let fac = if err.is_finite() {
            (SAFETY * err.powf(-k.k_e)).clamp(0.1, 0.9)
        } else {
            0.1
        };
        ctl.h_next = p.h * fac;
        !(ctl.h_next < MIN_SUBSTEP)
    }
}

/// The errors that stop a control step, each naming the setting to change.
struct StepError;

impl StepError {
    /// `sim.max_substep` so small that a control step would need more than
    /// [`MAX_SUBSTEPS`] substeps.
    #[cold]
    fn max_substep_too_small(max_substep: f64, dt: f64) -> Error {
        Error::value(
            "sim.max_substep",
            format!(
                "{:e} s would need more than {MAX_SUBSTEPS} integrator substeps per \
                 control step of {dt} s: raise it to at least {:e} s",
                max_substep,
                dt / MAX_SUBSTEPS as f64
            ),
        )
    }

    /// A control step from `t0` out of attempts under error control.
    #[cold]
    fn too_many_attempts(t0: f64, max_substep: f64, dt: f64, rtol: f64, atol: f64) -> Error {
        Error::value(
            "sim.max_substep",
            format!(
                "the control step from t = {t0} needed more than {MAX_SUBSTEPS} \
                 integrator substeps (max_substep = {max_substep:e} s, dt = {dt} s, rtol = \
                 {rtol:e}, atol = {atol:e}): raise sim.max_substep, loosen sim.rtol / \
                 sim.atol, or reduce the residual"
            ),
        )
    }

    /// The step size fell below [`MIN_SUBSTEP`] at `t` after an error norm `err`.
    #[cold]
    fn step_too_small(t: f64, rtol: f64, atol: f64, err: f64) -> Error {
        Error::value(
            "sim.rtol",
            format!(
                "the integrator's step size fell below {MIN_SUBSTEP:e} s at \
                 t = {t} (rtol = {rtol:e}, atol = {atol:e}): the tolerances cannot \
                 be met; the state is probably diverging (error norm {err})"
            ),
        )
    }

    /// A control step from `t0` out of attempts in a contact.
    #[cold]
    fn contact_too_long(t0: f64, dt: f64) -> Error {
        Error::value(
            "sim.max_substep",
            format!(
                "the control step from t = {t0} needed more than \
                 {MAX_SUBSTEPS} integrator substeps in a contact (ν + Δν \
                 too large for dt = {dt} s)"
            ),
        )
    }
}

/// A lane group's step ([`LaneWork::step`]) compiled for one instruction set.
pub type Runner<const L: usize> =
    unsafe fn(&mut LaneWork<L>, &mut LaneModel<L>, &mut [Lane<'_>], &mut [Result<()>], f64);

/// [`LaneWork::step`] compiled for the target's baseline.
///
/// # Safety
/// None needed (the signature matches the other runners').
unsafe fn run_baseline<const L: usize>(
    w: &mut LaneWork<L>,
    lm: &mut LaneModel<L>,
    lanes: &mut [Lane<'_>],
    out: &mut [Result<()>],
    dt: f64,
) {
    w.step(lm, lanes, out, dt)
}

/// A runner of L lanes compiled for the target features `$features` (x86-64), and its
/// selector: that runner when the CPU has the level `$level` (`Simd::detected`), else the
/// baseline build.
macro_rules! runner {
    ($select:ident, $run:ident, $l:literal, $features:literal, $level:ident, $what:literal) => {
        #[doc = concat!("[`LaneWork::step`] compiled for ", $what, ".")]
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $features)]
        fn $run(
            w: &mut LaneWork<$l>,
            lm: &mut LaneModel<$l>,
            lanes: &mut [Lane<'_>],
            out: &mut [Result<()>],
            dt: f64,
        ) {
            w.step(lm, lanes, out, dt)
        }

        #[doc = concat!("The ", stringify!($l), "-lane runner: ", $what, " when the CPU has it, else the baseline.")]
        pub(crate) fn $select() -> Runner<$l> {
            #[cfg(target_arch = "x86_64")]
            if crate::simd::Simd::detected() >= crate::simd::Simd::$level {
                return $run;
            }
            run_baseline::<$l>
        }
    };
}

runner!(
    runner4,
    run_avx2,
    4,
    "avx2,fma",
    Avx2,
    "AVX2 (four lanes in a 256-bit register)"
);
runner!(
    runner8,
    run_avx512,
    8,
    "avx512f,avx2,fma",
    Avx512,
    "AVX-512F (eight lanes in a 512-bit register)"
);

/// The largest contact substep at a state and whether it is a contact (stage 1 of a
/// control step from it).
#[cfg(test)]
pub(crate) fn contact_bound(m: &Model, s: &State, r: &Residual) -> (f64, bool) {
    let mut lm = LaneModel::<1>::new(m, 0);
    let mut w = LaneWork::<1>::default();
    w.size(lm.n);
    w.load(&mut lm, 0, m, s, r);
    let (h, touching) = w.first_stage(&lm);
    (h[0], touching[0])
}

/// The end of a lane's control step: its time, counters, and the finiteness check; the
/// lane is idle after it.
#[inline(always)]
fn finish(lane: &mut Lane<'_>, p: &mut Progress, dt: f64) -> Result<()> {
    lane.state.t = p.t0 + dt;
    lane.integ.finish_counts(p);
    p.kind = Kind::Idle;
    if !lane.state.is_finite() {
        return Err(Error::value(
            "state",
            format!(
                "the simulation produced a non-finite state at t = {}",
                lane.state.t
            ),
        ));
    }
    Ok(())
}

/// A lane's control step stopped by `error`: its counters so far; the lane is idle after it
/// and its state is left at its last accepted substep.
#[inline(always)]
fn fail(lane: &mut Lane<'_>, p: &mut Progress, error: Error) -> Result<()> {
    lane.integ.finish_counts(p);
    lane.integ.paused = None;
    p.kind = Kind::Idle;
    Err(error)
}

/// A lane's control step paused with a full trace: its chunk's counts, and where it stands
/// for the call that goes on with it; the lane is idle after it.
#[inline(always)]
fn pause(lane: &mut Lane<'_>, p: &mut Progress) {
    lane.integ.finish_counts(p);
    p.kind = Kind::Idle;
    lane.integ.paused = Some(*p);
}

/// The next substep for a wanted size and the time `rem` left in the control step: the rest
/// if the wanted size reaches it, half the rest if it would leave a sliver, the wanted size
/// otherwise. The flag says whether the wanted size was cut.
#[inline(always)]
fn land(want: f64, rem: f64) -> (f64, bool) {
    if want >= rem * (1.0 - 1e-9) {
        (rem, want > rem)
    } else if want > 0.5 * rem {
        (0.5 * rem, true)
    } else {
        (want, false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::presets::preset_scenario;

    /// Environment k of a test group: field preset k mod 4, seed 500 + k, tuned gains.
    fn scenario(formation: &str, n: Option<usize>, k: usize) -> crate::scenario::Scenario {
        let field = ["medium", "dense", "sparse", "gap"][k % 4];
        preset_scenario(formation, n, field, 500 + k as u64)
    }

    fn models(formation: &str, n: Option<usize>, count: usize) -> Vec<(Model, State)> {
        models_with(formation, n, count, |_, _| {})
    }

    /// [`models`] with environment k's scenario changed by `edit(k, …)` first.
    fn models_with(
        formation: &str,
        n: Option<usize>,
        count: usize,
        edit: impl Fn(usize, &mut crate::scenario::Scenario),
    ) -> Vec<(Model, State)> {
        (0..count)
            .map(|k| {
                let mut s = scenario(formation, n, k);
                edit(k, &mut s);
                (Model::new(&s), Model::initial_state(&s))
            })
            .collect()
    }

    /// A uniform number in [−1, 1) from a 64-bit LCG (Knuth's MMIX constants).
    fn uniform(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }

    /// The scalar force assembly of `dynamics` (agent order, one environment) and the lane
    /// assembly here (chain order, L environments) give the same bits: the linear forces u_f + u_a
    /// and the same explicit accelerations, on random states around the goals (ν near and
    /// inside obstacles, any velocity) with random residuals, for every formation preset
    /// of fixed structure and four environments of different fields in the lanes.
    #[test]
    fn scalar_and_lane_force_assemblies_agree_on_random_states() {
        const L: usize = 4;
        let mut rng = 0x5eed_u64;
        let mut compared = 0usize;
        for formation in ["pentagon", "wedge", "line", "grid", "ring"] {
            // lanes 0 and 2 with a sensing range of 3 m, 1 and 3 without
            let ms = models_with(formation, None, L, |k, s| {
                if k.is_multiple_of(2) {
                    s.sensing.range = 3.0;
                }
            });
            let n_obs = ms.iter().map(|(m, _)| m.obstacles.len()).max().unwrap();
            let mut lm = LaneModel::<L>::new(&ms[0].0, n_obs);
            for (l, (m, _)) in ms.iter().enumerate() {
                assert!(lm.fits(m));
                lm.set_lane(l, m);
            }
            let n = lm.n;
            for _trial in 0..20 {
                let z = Lanes::<L>::splat(0.0);
                let mut xl = [vec![z; n], vec![z; n]];
                let mut vl = [vec![z; n], vec![z; n]];
                let mut lr = LaneResidual::<L> {
                    dnu: vec![z; n],
                    accel: [vec![z; n], vec![z; n]],
                    ..Default::default()
                };
                let mut scalar = Vec::new();
                for (l, (m, _)) in ms.iter().enumerate() {
                    let mut x = [vec![0.0; n], vec![0.0; n]];
                    let mut v = [vec![0.0; n], vec![0.0; n]];
                    let mut r = Residual::zeros(n);
                    for i in 0..n {
                        for a in 0..2 {
                            x[a][i] = m.goal[a][i] + 3.0 * uniform(&mut rng);
                            v[a][i] = 2.0 * uniform(&mut rng);
                            r.accel[a][i] = uniform(&mut rng);
                            xl[a][lm.slot[a][i]].0[l] = x[a][i];
                            vl[a][lm.slot[a][i]].0[l] = v[a][i];
                            lr.accel[a][i].0[l] = r.accel[a][i];
                        }
                        r.dnu[i] = 20.0 * uniform(&mut rng);
                        lr.dnu[i].0[l] = r.dnu[i];
                    }
                    let mut f = [vec![0.0; n], vec![0.0; n]];
                    for a in 0..2 {
                        m.linear_forces(a, &x[a], &v[a], &mut f[a]);
                    }
                    let mut g = [vec![0.0; n], vec![0.0; n]];
                    m.explicit_accel(&x, &v, &r, &mut g);
                    scalar.push((f, g));
                }
                let mut fl = [vec![z; n], vec![z; n]];
                for a in 0..2 {
                    lm.linear_forces(a, &xl[a], &vl[a], &mut fl[a]);
                }
                let mut gl = [vec![z; n], vec![z; n]];
                lm.explicit_accel(&xl, &vl, &lr, &mut gl);
                let mut gr = [vec![z; n], vec![z; n]];
                let _ = lm.explicit_accel_and_rate(&xl, &vl, &lr, &mut gr);
                for (l, (f, g)) in scalar.iter().enumerate() {
                    for a in 0..2 {
                        for i in 0..n {
                            let p = lm.slot[a][i];
                            let (fs, fv) = (f[a][i], fl[a][p].0[l]);
                            assert_eq!(
                                fs.to_bits(),
                                fv.to_bits(),
                                "{formation} lane {l} axis {a} agent {i}: linear force \
                                 {fs} (scalar) against {fv} (lanes)"
                            );
                            compared += 1;
                        }
                        for &i in &lm.explicit {
                            let p = lm.slot[a][i];
                            let gs = g[a][i];
                            for (what, gv) in
                                [("explicit", gl[a][p].0[l]), ("with rate", gr[a][p].0[l])]
                            {
                                assert_eq!(
                                    gs.to_bits(),
                                    gv.to_bits(),
                                    "{formation} lane {l} axis {a} agent {i}: explicit \
                                     acceleration {gs} (scalar) against {gv} (lanes, {what})"
                                );
                            }
                        }
                    }
                }
            }
        }
        assert!(compared > 1000, "compared {compared} forces");
    }

    /// One control step of every environment through the L lanes of `work`.
    fn through_lanes<const L: usize>(
        lm: &mut LaneModel<L>,
        work: &mut LaneWork<L>,
        envs: &mut [(State, Integrator)],
        ms: &[(Model, State)],
        res: &[Residual],
    ) -> Vec<Result<()>> {
        let mut lanes: Vec<Lane<'_>> = envs
            .iter_mut()
            .zip(ms)
            .zip(res)
            .map(|(((s, it), (m, _)), r)| Lane {
                model: m,
                state: s,
                res: r,
                integ: it,
            })
            .collect();
        let mut out: Vec<Result<()>> = (0..lanes.len()).map(|_| Ok(())).collect();
        work.step(lm, &mut lanes, &mut out, 0.05);
        out
    }

    /// Residuals that vary per environment and step; large on odd environments, so that
    /// some lanes take contact substeps while others attempt ARK steps.
    fn residual(m: &Model, k: usize, step: u32) -> Residual {
        let mut r = Residual::zeros(m.n);
        let big = if k % 2 == 1 { 60.0 } else { 2.0 };
        for (j, &i) in m.coleaders.iter().enumerate() {
            let w = f64::from(step * 3 + j as u32) + k as f64;
            r.dnu[i] = big * (0.37 * w).sin();
            r.accel[0][i] = 0.1 * big * (0.53 * w).cos();
            r.accel[1][i] = 0.1 * big * (0.71 * w).sin();
        }
        r
    }

    fn bits(s: &State, it: &Integrator) -> Vec<u64> {
        let mut b: Vec<u64> =
            s.x.iter()
                .chain(&s.v)
                .flatten()
                .map(|z| z.to_bits())
                .collect();
        b.push(s.t.to_bits());
        b.extend(it.trace.h.iter().map(|z| z.to_bits()));
        for a in 0..2 {
            b.extend(
                it.trace.x[a]
                    .iter()
                    .chain(&it.trace.v[a])
                    .map(|z| z.to_bits()),
            );
        }
        b.extend([it.h_next.to_bits(), it.err_prev.to_bits()]);
        b.extend([it.last_substeps as u64, it.last_rejected as u64]);
        b
    }

    /// `count` environments stepped through L lanes (more environments than lanes, so lanes
    /// take new environments mid-step) give the bits of each stepped alone, contacts and
    /// rejected steps included: the contact substeps and the rejected attempts taken.
    fn lanes_equal_single<const L: usize>(
        method: Method,
        formation: &str,
        n: Option<usize>,
        count: usize,
    ) -> (usize, usize) {
        // every other environment takes ARS contact substeps: the scheme is a lane's own
        lanes_equal_single_of::<L>(models_with(formation, n, count, |k, s| {
            s.sim.method = method;
            if k % 2 == 1 {
                s.sim.contact_scheme = ContactScheme::Ars;
            }
        }))
    }

    /// The lane-group test of `lanes_equal_single` on the given environments: (contact
    /// steps, rejected attempts) of their runs.
    fn lanes_equal_single_of<const L: usize>(ms: Vec<(Model, State)>) -> (usize, usize) {
        let count = ms.len();
        let mut alone: Vec<(State, Integrator)> = ms
            .iter()
            .map(|(m, s)| (s.clone(), Integrator::new(m.n)))
            .collect();
        let mut grouped = alone.clone();
        let mut work = LaneWork::<L>::default();
        let n_obs = ms.iter().map(|(m, _)| m.obstacles.len()).max().unwrap();
        let mut lm = LaneModel::<L>::new(&ms[0].0, n_obs);
        assert!(ms.iter().all(|(m, _)| lm.fits(m)));
        let (mut contacts, mut rejected) = (0, 0);
        for step in 0..30u32 {
            let res: Vec<Residual> = ms
                .iter()
                .enumerate()
                .map(|(k, (m, _))| residual(m, k, step))
                .collect();
            for (k, (m, _)) in ms.iter().enumerate() {
                let (s, it) = &mut alone[k];
                // the ARS contact substeps taken (the other lanes resolve contacts by ARK)
                let ars = m.contact_scheme == ContactScheme::Ars;
                contacts += usize::from(ars && contact_bound(m, s, &res[k]).1);
                it.step(m, s, &res[k], 0.05).unwrap();
                rejected += it.last_rejected;
            }
            // all of them through L lanes, each lane taking the next environment when its
            // own is done
            for r in &through_lanes(&mut lm, &mut work, &mut grouped, &ms, &res) {
                assert!(r.is_ok(), "{r:?}");
            }
            for k in 0..count {
                assert!(
                    bits(&alone[k].0, &alone[k].1) == bits(&grouped[k].0, &grouped[k].1),
                    "{:?}: environment {k} of {count} in lanes of {L} differs at step {step}",
                    ms[k].0.method
                );
            }
        }
        (contacts, rejected)
    }

    #[test]
    fn lane_groups_equal_single_environments() {
        for method in Method::ALL {
            let (mut contacts, mut rejected) = (0, 0);
            for (c, r) in [
                lanes_equal_single::<4>(method, "ring", Some(10), 7),
                lanes_equal_single::<4>(method, "ring", Some(10), 3),
                lanes_equal_single::<8>(method, "pentagon", None, 19),
                lanes_equal_single::<8>(method, "grid", Some(12), 11),
            ] {
                contacts += c;
                rejected += r;
            }
            eprintln!("{method:?}: {contacts} contact steps, {rejected} rejected attempts");
            assert!(
                contacts > 0 && rejected > 0,
                "{method:?}: {contacts} contact substeps, {rejected} rejected attempts: the \
                 runs test less than they say"
            );
        }
    }

    /// Lane groups that mix environments with a sensing range (2–4 m: obstacles enter and
    /// leave it) and without one, and both contact schemes, give the bits of each environment stepped alone, and the
    /// range changes the trajectories.
    #[test]
    fn lane_groups_with_limited_sensing_equal_single_environments() {
        let ranged = |k: usize, s: &mut crate::scenario::Scenario| {
            if k.is_multiple_of(2) {
                s.sensing.range = 2.0 + (k % 3) as f64;
            }
            if k % 3 != 1 {
                s.sim.contact_scheme = ContactScheme::Ars;
            }
        };
        let contacts = lanes_equal_single_of::<4>(models_with("ring", Some(10), 7, ranged)).0
            + lanes_equal_single_of::<8>(models_with("pentagon", None, 19, ranged)).0;
        assert!(contacts > 0, "no contact substep");
        // the range is in effect: a ranged environment differs from its unlimited self
        let (limited, full) = (
            models_with("pentagon", None, 1, ranged).remove(0),
            models("pentagon", None, 1).remove(0),
        );
        let r = Residual::zeros(limited.0.n);
        let (mut a, mut b) = (limited.1.clone(), full.1.clone());
        let (mut ia, mut ib) = (Integrator::new(limited.0.n), Integrator::new(full.0.n));
        for _ in 0..40 {
            ia.step(&limited.0, &mut a, &r, 0.05).unwrap();
            ib.step(&full.0, &mut b, &r, 0.05).unwrap();
        }
        assert_ne!(a.x, b.x);
    }

    /// Lane groups that mix environments with an actuator limit (saturated for much of the
    /// run) and without one, and a group that stops saturating when its limited
    /// environments are done, give the bits of each environment stepped alone.
    #[test]
    fn lane_groups_with_saturation_equal_single_environments() {
        let limited = |k: usize, s: &mut crate::scenario::Scenario| {
            if k % 3 != 1 {
                s.actuator.u_max = 2.0 + k as f64 * 0.5;
            }
            if k.is_multiple_of(4) {
                s.sensing.range = 3.0;
            }
        };
        lanes_equal_single_of::<4>(models_with("ring", Some(10), 7, limited));
        lanes_equal_single_of::<8>(models_with("pentagon", None, 19, limited));
        // limited environments first, unlimited after them in the same lanes
        let mixed = models_with("pentagon", None, 10, |k, s| {
            if k < 4 {
                s.actuator.u_max = 3.0;
            }
        });
        lanes_equal_single_of::<4>(mixed);
    }

    /// With u_max the velocity of every robot changes by at most u_max·dt over a control
    /// step (the saturated acceleration integrated), where without it the same start
    /// accelerates several times faster; the saturated time is recorded, and is 0 without
    /// a limit.
    #[test]
    fn saturation_bounds_the_acceleration() {
        let u_max = 2.0;
        let (free, mut lim) = (
            models("pentagon", None, 1).remove(0),
            models_with("pentagon", None, 1, |_, s| s.actuator.u_max = u_max).remove(0),
        );
        let r = Residual::zeros(free.0.n);
        let (mut a, mut ia) = (free.1.clone(), Integrator::new(free.0.n));
        let mut ib = Integrator::new(lim.0.n);
        let (mut fastest, mut saturated) = (0.0f64, 0.0);
        let dt = 0.05;
        for step in 0..100 {
            ia.step(&free.0, &mut a, &r, dt).unwrap();
            assert_eq!(ia.last_saturated, 0.0);
            let before = lim.1.clone();
            ib.step(&lim.0, &mut lim.1, &r, dt).unwrap();
            saturated += ib.last_saturated;
            assert!(ib.last_saturated >= 0.0 && ib.last_saturated <= dt * (1.0 + 1e-12));
            for i in 0..lim.0.n {
                let dv = geometry::dist(lim.1.vel(i), before.vel(i));
                assert!(
                    dv <= u_max * dt * (1.0 + 1e-4),
                    "step {step} agent {i}: |dv| = {dv} > u_max dt"
                );
            }
            if step == 0 {
                for i in 0..free.0.n {
                    fastest = fastest.max(geometry::norm(a.v[0][i], a.v[1][i]) / dt);
                }
            }
        }
        assert!(
            fastest > 3.0 * u_max,
            "the unlimited start is not fast: {fastest}"
        );
        assert!(saturated > 0.5, "saturated for {saturated} s only");
    }

    /// An environment whose tolerances cannot be met fails in its lane with the error it
    /// gets alone (the same message, its state left at the same substep), and the others of
    /// its group are not disturbed.
    #[test]
    fn a_failing_lane_fails_as_it_does_alone() {
        let mut ms = models("ring", Some(10), 6);
        let bad = 2;
        let mut s = scenario("ring", Some(10), bad);
        s.sim.rtol = 1e-300;
        s.sim.atol = 1e-300;
        ms[bad] = (Model::new(&s), Model::initial_state(&s));
        let mut alone: Vec<(State, Integrator)> = ms
            .iter()
            .map(|(m, s)| (s.clone(), Integrator::new(m.n)))
            .collect();
        let mut grouped = alone.clone();
        let res: Vec<Residual> = ms.iter().map(|(m, _)| Residual::zeros(m.n)).collect();
        let want: Vec<String> = ms
            .iter()
            .zip(&mut alone)
            .zip(&res)
            .map(|(((m, _), (s, it)), r)| match it.step(m, s, r, 0.05) {
                Ok(()) => "ok".into(),
                Err(e) => e.to_string(),
            })
            .collect();
        assert!(want[bad].contains("sim.rtol"), "{}", want[bad]);
        assert!(want.iter().enumerate().all(|(k, w)| k == bad || w == "ok"));
        let mut lm = LaneModel::<4>::new(&ms[0].0, 8);
        let out = through_lanes(
            &mut lm,
            &mut LaneWork::<4>::default(),
            &mut grouped,
            &ms,
            &res,
        );
        let got: Vec<String> = out
            .iter()
            .map(|r| match r {
                Ok(()) => "ok".into(),
                Err(e) => e.to_string(),
            })
            .collect();
        assert_eq!(got, want);
        for k in 0..ms.len() {
            assert!(
                bits(&alone[k].0, &alone[k].1) == bits(&grouped[k].0, &grouped[k].1),
                "env {k}"
            );
        }
    }

    #[test]
    fn structures_are_told_apart() {
        let ring = models("ring", Some(10), 3);
        let grid = models("grid", Some(9), 1);
        let lm = LaneModel::<4>::new(&ring[0].0, 8);
        assert!(lm.fits(&ring[1].0) && lm.fits(&ring[2].0));
        assert!(!lm.fits(&grid[0].0));
        // room for fewer obstacles than the dense field's 8
        assert!(!LaneModel::<4>::new(&ring[2].0, 0).fits(&ring[1].0));
        // another integrator pair than the default
        let mut s = scenario("ring", Some(10), 1);
        s.sim.method = Method::Ark3;
        assert!(!lm.fits(&Model::new(&s)));
    }

    /// A control step restarts the step-size controller exactly when its residual (bit for
    /// bit) or its model differs from the last step's, or it is the first: the restart
    /// clears the PI memory, a step with the last step's residual keeps the carried state.
    #[test]
    fn a_changed_residual_or_model_restarts_the_controller() {
        let s = scenario("pentagon", None, 0);
        let m = Model::new(&s);
        let mut integ = Integrator::new(m.n);
        let r0 = Residual::zeros(m.n);
        assert!(integ.restarts(&m, &r0), "the first step");
        integ.h_next = 1e-3;
        assert!(!integ.restarts(&m, &r0));
        let mut r1 = r0.clone();
        r1.accel[1][m.coleaders[0]] = f64::from_bits(1);
        assert!(integ.restarts(&m, &r1), "one bit of the residual");
        assert!(!integ.restarts(&m, &r1));
        let mut r2 = r1.clone();
        r2.dnu[m.coleaders[1]] = -0.0;
        assert!(integ.restarts(&m, &r2), "-0.0 is another residual than 0.0");
        assert!(integ.restarts(&Model::new(&s), &r2), "another model");
        // through a control step: the PI memory is that of the step's own substeps
        let mut st = Model::initial_state(&s);
        let mut integ = Integrator::new(m.n);
        integ.step(&m, &mut st, &r0, 0.05).unwrap();
        let (h, e) = (integ.h_next, integ.err_prev);
        assert!(h > 0.0 && e < 1.0);
        integ.step(&m, &mut st, &r0, 0.0).unwrap();
        assert_eq!(
            (integ.h_next, integ.err_prev),
            (h, e),
            "a step of dt = 0 moves nothing"
        );
        // a step of dt = 0 with a new residual leaves its restart to the next step
        integ.step(&m, &mut st, &r1, 0.0).unwrap();
        assert_eq!((integ.h_next, integ.err_prev), (h, e));
        assert!(integ.restarts(&m, &r1));
    }

    /// A rooted tree of the order conditions of an additive Runge–Kutta method: its
    /// children, each with the part (0 explicit, 1 implicit) whose tableau couples it to
    /// its parent.
    #[derive(Clone)]
    struct Tree(Vec<(usize, Tree)>);

    impl Tree {
        fn nodes(&self) -> usize {
            1 + self.0.iter().map(|(_, t)| t.nodes()).sum::<usize>()
        }
        /// The density γ(t) = |t| Π γ(children).
        fn density(&self) -> f64 {
            self.nodes() as f64 * self.0.iter().map(|(_, t)| t.density()).product::<f64>()
        }
        /// The stage vector Φ(t): Π over the children (A^part Φ(child)), elementwise.
        fn phi(&self, parts: [&[Vec<f64>]; 2]) -> Vec<f64> {
            let s = parts[0].len();
            let mut out = vec![1.0; s];
            for (part, child) in &self.0 {
                let w = child.phi(parts);
                for (i, o) in out.iter_mut().enumerate() {
                    *o *= (0..s).map(|j| parts[*part][i][j] * w[j]).sum::<f64>();
                }
            }
            out
        }
    }

    /// Every bicoloured rooted tree of `n` nodes (children in every order and colouring:
    /// duplicates only repeat a condition).
    fn trees(n: usize) -> Vec<Tree> {
        if n == 1 {
            return vec![Tree(vec![])];
        }
        // ordered forests of n − 1 nodes, each root coupled by either part
        fn forests(n: usize) -> Vec<Vec<(usize, Tree)>> {
            if n == 0 {
                return vec![vec![]];
            }
            let mut out = Vec::new();
            for first in 1..=n {
                for t in trees(first) {
                    for rest in forests(n - first) {
                        for part in 0..2 {
                            let mut f = vec![(part, t.clone())];
                            f.extend(rest.iter().cloned());
                            out.push(f);
                        }
                    }
                }
            }
            out
        }
        forests(n - 1).into_iter().map(Tree).collect()
    }

    /// The structure and the order conditions of a pair, numerically: row sums c in both
    /// parts, an explicit first stage, an ESDIRK implicit part of diagonal γ, stiff
    /// accuracy; b·Φ(t) = 1/γ(t) for every bicoloured tree (the conditions of each part and
    /// the coupling conditions) up to the pair's order, b̂·Φ(t) = 1/γ(t) up to its embedded
    /// order, and b̂ not of the full order; the implicit part's stability function
    /// R(z) = 1 + z b^T (I − zA^I)⁻¹ 1 is L-stable (|R| ≤ 1 on the imaginary axis, R → 0 at
    /// −∞). Returns the largest residual of the conditions.
    fn check_pair<const S: usize>(p: &Pair<S>) -> f64 {
        let name = p.name;
        let ae: Vec<Vec<f64>> = p.ae.iter().map(|r| r.to_vec()).collect();
        let ai: Vec<Vec<f64>> = p.ai.iter().map(|r| r.to_vec()).collect();
        let mut worst: f64 = 0.0;
        for (part, a) in [("explicit", &ae), ("implicit", &ai)] {
            for i in 0..S {
                let row: f64 = a[i].iter().sum();
                assert!(
                    (row - p.c[i]).abs() < 1e-12,
                    "{name} {part} row {i}: {row} vs c"
                );
                worst = worst.max((row - p.c[i]).abs());
            }
        }
        assert_eq!(p.c[0], 0.0, "{name}: explicit first stage");
        for i in 0..S {
            assert!(
                p.ae[i][i..].iter().all(|&x| x == 0.0),
                "{name}: A^E row {i}"
            );
            assert!(
                p.ai[i][i + 1..].iter().all(|&x| x == 0.0),
                "{name}: A^I row {i}"
            );
            let diag = if i == 0 { 0.0 } else { p.gamma };
            assert_eq!(p.ai[i][i], diag, "{name}: A^I diagonal {i}");
        }
        assert_eq!(p.ai[S - 1], p.b, "{name}: stiffly accurate");
        let cond = |w: &[f64], t: &Tree| {
            let phi = t.phi([&ae, &ai]);
            let lhs: f64 = w.iter().zip(&phi).map(|(a, b)| a * b).sum();
            lhs - 1.0 / t.density()
        };
        for order in 1..=p.order as usize {
            for t in trees(order) {
                let r = cond(&p.b, &t);
                assert!(
                    r.abs() < 1e-10,
                    "{name}: b fails a condition of order {order}: {r:e}"
                );
                worst = worst.max(r.abs());
            }
        }
        for order in 1..=p.embedded as usize {
            for t in trees(order) {
                let r = cond(&p.bhat, &t);
                assert!(
                    r.abs() < 1e-10,
                    "{name}: b̂ fails a condition of order {order}: {r:e}"
                );
            }
        }
        let missed = trees(p.order as usize)
            .iter()
            .map(|t| cond(&p.bhat, t).abs())
            .fold(0.0, f64::max);
        assert!(missed > 1e-6, "{name}: b̂ is of the full order");
        // the implicit stability function: (I − zA) w = 1 by forward substitution
        let r = |z: f64, y: f64| {
            let mut w = vec![(0.0, 0.0); S];
            for i in 0..S {
                let (mut re, mut im) = (1.0, 0.0);
                for j in 0..i {
                    let (zr, zi) = (z * p.ai[i][j], y * p.ai[i][j]);
                    re += zr * w[j].0 - zi * w[j].1;
                    im += zr * w[j].1 + zi * w[j].0;
                }
                let (dr, di) = (1.0 - z * p.ai[i][i], -y * p.ai[i][i]);
                let den = dr * dr + di * di;
                w[i] = ((re * dr + im * di) / den, (im * dr - re * di) / den);
            }
            let (sr, si) = (0..S).fold((0.0, 0.0), |(a, b), j| {
                (a + p.b[j] * w[j].0, b + p.b[j] * w[j].1)
            });
            let (re, im) = (1.0 + z * sr - y * si, z * si + y * sr);
            (re * re + im * im).sqrt()
        };
        for k in 0..200 {
            let y = 10f64.powf(-2.0 + 0.05 * k as f64);
            assert!(
                r(0.0, y) <= 1.0 + 1e-12,
                "{name}: |R(i{y})| = {}",
                r(0.0, y)
            );
        }
        assert!(r(-1e9, 0.0) < 1e-6, "{name}: R(-1e9) = {}", r(-1e9, 0.0));
        worst
    }

    #[test]
    fn pairs_satisfy_their_order_conditions() {
        for worst in [check_pair(&ARK3), check_pair(&ARK4), check_pair(&ARK5)] {
            assert!(worst < 1e-10);
        }
        for (m, name) in Method::ALL.iter().zip([ARK3.name, ARK4.name, ARK5.name]) {
            assert_eq!(m.name(), name);
        }
        assert!(ARK4.ai.len() <= MAX_STAGES && ARK5.ai.len() == MAX_STAGES);
        // the PI controller holds the step at the ramp's end: 0.9 e^(−0.3/q) = 1
        for k in [ARK3.control(), ARK4.control(), ARK5.control()] {
            let fac = SAFETY * k.ramp_end.powf(-k.k_i) * k.ramp_end.powf(k.k_p);
            assert!((fac - 1.0).abs() < 1e-9, "{fac}");
        }
    }

    /// A smooth, non-stiff version of a formation (soft links, obstacles away from the
    /// path, a constant residual on the co-leaders) stepped with a fixed step h by the pair
    /// of `method`, without error control: the final state after `steps` steps.
    fn fixed_step_run(method: Method, steps: usize, t_end: f64) -> Vec<f64> {
        let mut s = preset_scenario("pentagon", None, "sparse", 11);
        s.stiffness = crate::scenario::PerLink::Scalar(40.0);
        s.damping = crate::scenario::PerLink::Scalar(6.0);
        s.sim.method = method;
        let m = Model::new(&s);
        let st = Model::initial_state(&s);
        let mut r = Residual::zeros(m.n);
        for (j, &i) in m.coleaders.iter().enumerate() {
            r.dnu[i] = 0.7 + 0.3 * j as f64;
            r.accel[0][i] = 0.4;
            r.accel[1][i] = -0.2 * j as f64;
        }
        let mut lm = LaneModel::<1>::new(&m, 0);
        let mut w = LaneWork::<1>::default();
        w.size(lm.n);
        w.load(&mut lm, 0, &m, &st, &r);
        let h = Lanes::splat(t_end / steps as f64);
        for _ in 0..steps {
            let (_, touching) = w.first_stage(&lm);
            assert!(!touching[0], "the smooth run touches an obstacle");
            w.attempt(&lm, h);
            for a in 0..2 {
                w.x0[a].clone_from(&w.xn[a]);
                w.v0[a].clone_from(&w.vn[a]);
            }
        }
        let flat = |v: &[Vec<Lanes<1>>; 2]| v.iter().flatten().map(|z| z.0[0]).collect::<Vec<_>>();
        [flat(&w.x0), flat(&w.v0)].concat()
    }

    /// The global error of a fixed step falls by 2^p when the step is halved, p the pair's
    /// order: measured on a smooth problem against the fifth-order pair at a 64× smaller
    /// step, the observed order log2(e(h)/e(h/2)) is within 0.35 of 3, 4 and 5.
    #[test]
    fn fixed_steps_converge_at_each_pairs_order() {
        let t_end = 1.0;
        let reference = fixed_step_run(Method::Ark5, 2560, t_end);
        for (method, order) in [
            (Method::Ark3, 3.0),
            (Method::Ark4, 4.0),
            (Method::Ark5, 5.0),
        ] {
            let err = |steps: usize| {
                let y = fixed_step_run(method, steps, t_end);
                y.iter()
                    .zip(&reference)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max)
            };
            let (e1, e2, e3) = (err(20), err(40), err(80));
            let (p1, p2) = ((e1 / e2).log2(), (e2 / e3).log2());
            eprintln!("{method:?}: errors {e1:.3e} {e2:.3e} {e3:.3e}, orders {p1:.2} {p2:.2}");
            assert!(e3 > 1e-12, "{method:?}: error {e3:e} at the round-off");
            for p in [p1, p2] {
                assert!(
                    (p - order).abs() < 0.35,
                    "{method:?}: observed order {p} for {order}"
                );
            }
        }
    }

    /// Residuals drawn anew at every control step (the actions of an exploring policy:
    /// Δν up to ±10, accelerations up to ±2 m/s² on every co-leader) cost almost no
    /// rejected attempts: each jump restarts the controller from the starting step size
    /// instead of a cascade of rejections from the carried one. Counted over 40 control
    /// steps of three formations, for every pair.
    #[test]
    fn residual_jumps_do_not_cascade_into_rejections() {
        for method in Method::ALL {
            residual_jumps_with(method);
        }
    }

    fn residual_jumps_with(method: Method) {
        let mut rng = 0x0b0a_u64;
        for formation in ["pentagon", "ring", "wedge"] {
            let mut s = preset_scenario(formation, None, "medium", 77);
            s.sim.method = method;
            let m = Model::new(&s);
            let mut st = Model::initial_state(&s);
            let mut integ = Integrator::new(m.n);
            let mut r = Residual::zeros(m.n);
            for _ in 0..40 {
                for &i in &m.coleaders {
                    r.dnu[i] = 10.0 * uniform(&mut rng);
                    r.accel[0][i] = 2.0 * uniform(&mut rng);
                    r.accel[1][i] = 2.0 * uniform(&mut rng);
                }
                integ.step(&m, &mut st, &r, 0.05).unwrap();
            }
            let (acc, rej) = (integ.total_substeps, integ.total_rejected);
            assert!(
                rej * 100 <= 3 * (acc + rej),
                "{method:?} {formation}: {rej} of {} attempts rejected",
                acc + rej
            );
        }
    }
}
