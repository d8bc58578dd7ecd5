//! Whole-episode simulation of the analytic closed loop (zero residual).

use crate::error::{Error, Result};
use crate::model::dynamics::{Model, Residual, State};
use crate::model::integrator::{Integrator, Trace};
use crate::model::metrics::{Accumulator, Metrics};
use crate::scenario::Scenario;

/// A sampled trajectory: `positions[k*n*2 + i*2 + a]` at t_k = k·dt, k = 0..=T.
#[derive(Debug, Clone)]
pub struct Rollout {
    /// Number of agents.
    pub n: usize,
    /// Sample times, T+1.
    pub t: Vec<f64>,
    /// (T+1) × n × 2.
    pub positions: Vec<f64>,
    /// (T+1) × n × 2.
    pub velocities: Vec<f64>,
    /// Total control u_i at each sample, (T+1) × n × 2.
    pub controls: Vec<f64>,
    /// C_i, n × 2.
    pub goals: Vec<f64>,
    /// Sorted co-leader indices.
    pub coleaders: Vec<usize>,
    /// The metrics.
    pub metrics: Metrics,
    /// Integrator substeps accepted in total.
    pub substeps: u64,
    /// Accepted integrator substeps per control step, T (the step ending at sample k is
    /// entry k − 1).
    pub substeps_per_step: Vec<u32>,
    /// Every accepted substep (when asked for): the dense output.
    pub dense: Option<Dense>,
}

/// The state after every accepted integrator substep (and at t = 0): between two of them the
/// trajectory is the cubic Hermite interpolant of positions and velocities.
#[derive(Debug, Clone, Default)]
pub struct Dense {
    /// Times, K.
    pub t: Vec<f64>,
    /// K × n × 2.
    pub positions: Vec<f64>,
    /// K × n × 2.
    pub velocities: Vec<f64>,
}

fn push_state(s: &State, pos: &mut Vec<f64>, vel: &mut Vec<f64>) {
    for i in 0..s.x[0].len() {
        pos.extend_from_slice(&[s.x[0][i], s.x[1][i]]);
        vel.extend_from_slice(&[s.v[0][i], s.v[1][i]]);
    }
}

/// Room in the dense output for `add` more agent states, checked against the available
/// memory before it grows (doubling): a dense output larger than the memory is an
/// [`Error::Memory`], never an abort.
fn grow_dense(d: &mut Dense, add: usize) -> Result<()> {
    let (len, cap) = (d.positions.len(), d.positions.capacity());
    if cap - len >= 2 * add {
        return Ok(());
    }
    let want = (2 * cap).max(len + 2 * add);
    let bytes = 2.0 * 8.0 * (want + cap) as f64;
    crate::scenario::limits::check_memory("dense", bytes)?;
    for v in [&mut d.positions, &mut d.velocities] {
        v.try_reserve_exact(want - v.len())
            .map_err(|_| Error::Memory {
                what: "dense".into(),
                message: format!("needs {:.3} GB, which cannot be reserved", bytes / 1e9),
            })?;
    }
    Ok(())
}

/// Simulate a scenario with the analytic law. `duration`, `dt` override the scenario's.
pub fn simulate(scn: &Scenario, duration: Option<f64>, dt: Option<f64>) -> Result<Rollout> {
    simulate_dense(scn, duration, dt, false)
}

/// [`simulate`], also recording every accepted substep ([`Rollout::dense`]) if `dense`.
pub fn simulate_dense(
    scn: &Scenario,
    duration: Option<f64>,
    dt: Option<f64>,
    dense: bool,
) -> Result<Rollout> {
    simulate_chunked(scn, duration, dt, dense, None)
}

/// [`simulate_dense`] with control steps taken in chunks of `chunk` trace states (None:
/// `Trace::chunk_states`): the tests' way to take every long step in chunks.
pub(crate) fn simulate_chunked(
    scn: &Scenario,
    duration: Option<f64>,
    dt: Option<f64>,
    dense: bool,
    chunk: Option<usize>,
) -> Result<Rollout> {
    let mut scn = scn.clone();
    if let Some(d) = duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(Error::value(
                "duration",
                format!("must be finite and > 0, got {d}"),
            ));
        }
        scn.sim.duration = d;
    }
    if let Some(h) = dt {
        if !(h.is_finite() && h > 0.0) {
            return Err(Error::value(
                "dt",
                format!("must be finite and > 0, got {h}"),
            ));
        }
        scn.sim.dt = h;
    }
    if scn.sim.dt > scn.sim.duration {
        return Err(Error::value(
            "dt",
            format!(
                "must not exceed the duration ({}), got {}",
                scn.sim.duration, scn.sim.dt
            ),
        ));
    }
    // bounds and memory before anything is allocated (an abort is never an answer)
    let key = |k: &'static str, given: bool| if given { k } else { "sim.dt" };
    crate::scenario::limits::within(
        "duration",
        scn.sim.duration,
        0.0,
        crate::scenario::limits::MAX_DURATION,
        "s",
    )?;
    crate::scenario::limits::within(
        key("dt", dt.is_some()),
        scn.sim.dt,
        0.0,
        crate::scenario::limits::MAX_DT,
        "s",
    )?;
    let steps = crate::scenario::limits::check_steps(
        key("dt", dt.is_some()),
        scn.sim.duration,
        scn.sim.dt,
    )?;
    // t, the substep count, and positions, velocities and controls: 6 floats per agent and
    // sample (the dense output, when asked for, grows with the substeps taken)
    let mut bytes = (steps as f64 + 1.0) * (6.0 * scn.n() as f64 + 2.0) * 8.0;
    if dense {
        // at least dt / max_substep substeps per control step, 4 floats per agent each
        let per_step = (scn.sim.dt / scn.sim.max_substep).ceil();
        bytes += steps as f64 * per_step * (4.0 * scn.n() as f64 + 1.0) * 8.0;
    }
    crate::scenario::limits::check_memory("simulate", bytes)?;
    let model = Model::new(&scn);
    let mut state = Model::initial_state(&scn);
    let mut integ = Integrator::new(model.n);
    integ.chunk_states = chunk;
    let res = Residual::zeros(model.n);
    let mut acc = Accumulator::new(&model, scn.sim.contact_distance);
    let steps = scn.steps();
    let n = model.n;
    let cap = (steps + 1) * n * 2;
    let (mut pos, mut vel, mut ctl) = (
        Vec::with_capacity(cap),
        Vec::with_capacity(cap),
        Vec::with_capacity(cap),
    );
    let mut t = Vec::with_capacity(steps + 1);
    let mut u = vec![0.0; 2 * n];
    let mut ws = [vec![0.0; n], vec![0.0; n]];
    let dt = scn.sim.dt;
    let mut per_step = Vec::with_capacity(steps);
    let mut dn = dense.then(Dense::default);
    for k in 0..=steps {
        if let Some(d) = dn.as_mut().filter(|_| k == 0) {
            grow_dense(d, n)?;
            d.t.push(0.0);
            for i in 0..n {
                d.positions.extend_from_slice(&state.pos(i));
                d.velocities.extend_from_slice(&state.vel(i));
            }
        }
        if k > 0 {
            // the substeps of a control step, chunk by chunk (a long control step is taken
            // in chunks, `Trace::chunk_states`): each chunk's states after its first (the
            // last one of the chunk or sample before) into the dense output
            let mut tk = (k - 1) as f64 * dt;
            integ.step_streamed(&model, &mut state, &res, dt, |integ| {
                if let Some(d) = dn.as_mut() {
                    tk = dense_chunk(d, &integ.trace, tk, None)?;
                }
                acc.observe_chunk(&model, integ);
                Ok(())
            })?;
            state.t = k as f64 * dt;
            // the whole control step's substeps, its chunks included
            per_step.push(integ.last_substeps as u32);
            if let Some(d) = dn.as_mut() {
                dense_chunk(d, &integ.trace, tk, Some(state.t))?;
            }
        }
        model.controls(&state, &res, &mut u, &mut ws);
        let u2 = u.iter().map(|z| z * z).sum();
        if k > 0 {
            acc.observe_step(&model, &state, u2, &integ);
        } else {
            acc.observe(&model, &state, u2);
        }
        t.push(state.t);
        push_state(&state, &mut pos, &mut vel);
        ctl.extend_from_slice(&u);
    }
    Ok(Rollout {
        n,
        t,
        positions: pos,
        velocities: vel,
        controls: ctl,
        goals: (0..n)
            .flat_map(|i| [model.goal[0][i], model.goal[1][i]])
            .collect(),
        coleaders: model.coleaders.clone(),
        metrics: acc.finish(),
        substeps: integ.total_substeps,
        substeps_per_step: per_step,
        dense: dn,
    })
}

/// Append the states of `tr` after its first to the dense output, at the times of its
/// substeps from `t0` (the last one at `end` when given: the control step's exact end);
/// returns the time of the last state.
fn dense_chunk(d: &mut Dense, tr: &Trace, t0: f64, end: Option<f64>) -> Result<f64> {
    let (n, states) = (tr.n, tr.states());
    grow_dense(d, states.saturating_sub(1) * n)?;
    let mut tk = t0;
    for j in 1..states {
        tk += tr.h[j - 1];
        d.t.push(match end {
            Some(t) if j + 1 == states => t,
            _ => tk,
        });
        for i in 0..n {
            let (p, v) = tr.at(j, i);
            d.positions.extend_from_slice(&p);
            d.velocities.extend_from_slice(&v);
        }
    }
    Ok(tk)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::dynamics::{Model, Residual};
    use crate::model::integrator::Integrator;
    use crate::presets::preset_scenario as scenario;

    /// FNV-1a over the bits of every value.
    fn fnv(h: &mut u64, xs: impl IntoIterator<Item = u64>) {
        for x in xs {
            for b in x.to_le_bytes() {
                *h ^= u64::from(b);
                *h = h.wrapping_mul(0x0100_0000_01b3);
            }
        }
    }

    /// A control step taken in chunks is the same step: the same bits of every sample and
    /// of the dense output, the same substeps, the same contact events and penetrations, and
    /// minima within the metrics' resolution; here in chunks of 2 to 5 states, through
    /// contacts (ν off drives the formation into the obstacles) and near misses.
    #[test]
    fn control_steps_taken_in_chunks_are_the_same_steps() {
        use crate::model::metrics::{MIN_RESOLUTION, MetricValue};
        let (mut contacts, mut pair_contacts) = (0, 0);
        let mut chunked_steps = 0;
        // the ring's contact distance puts neighbours in and out of contact (a pair that
        // stays within MIN_RESOLUTION of the contact distance, as the grid's 1 m neighbours
        // at a contact distance of 1 m do, may enter at a chunk boundary where the sweep of
        // a whole step sees it enter once)
        for (formation, n, field, seed, nu_off, contact) in [
            ("pentagon", None, "dense", 21, true, None),
            ("ring", Some(10), "dense", 12, false, Some(0.99)),
            ("grid", None, "gap", 13, true, Some(0.999)),
            ("random", Some(7), "medium", 15, false, None),
        ] {
            let mut s = scenario(formation, n, field, seed);
            if nu_off {
                s.controller.nu_gain = 0.0;
            }
            if let Some(c) = contact {
                s.sim.contact_distance = c;
            }
            let whole = simulate_chunked(&s, Some(6.0), None, true, None).unwrap();
            for chunk in [2, 3, 5] {
                let r = simulate_chunked(&s, Some(6.0), None, true, Some(chunk)).unwrap();
                assert_eq!(r.positions, whole.positions);
                assert_eq!(r.velocities, whole.velocities);
                assert_eq!(r.controls, whole.controls);
                assert_eq!(r.substeps_per_step, whole.substeps_per_step);
                assert_eq!(r.substeps, whole.substeps);
                let (d, w) = (r.dense.as_ref().unwrap(), whole.dense.as_ref().unwrap());
                assert_eq!(
                    (&d.t, &d.positions, &d.velocities),
                    (&w.t, &w.positions, &w.velocities)
                );
                for ((name, a), (_, b)) in r.metrics.entries().iter().zip(whole.metrics.entries()) {
                    match (a, b) {
                        (MetricValue::Real(x), MetricValue::Real(y)) if x.is_finite() => {
                            assert!((x - y).abs() <= MIN_RESOLUTION, "{name}: {x} vs {y}")
                        }
                        _ => assert_eq!(*a, b, "{name}"),
                    }
                }
            }
            chunked_steps += whole
                .substeps_per_step
                .iter()
                .filter(|&&k| k + 1 > 2)
                .count();
            contacts += whole.metrics.obstacle_contacts;
            pair_contacts += whole.metrics.agent_contacts;
        }
        assert!(
            contacts > 0,
            "no contact: the chunks of a contact are not tested"
        );
        assert!(
            pair_contacts > 0,
            "no pair contact: the chunks' pairs are not tested"
        );
        assert!(chunked_steps > 0);
    }

    /// The hashes of [`trajectories_are_pinned_to_the_bit`] for the integrator's pair
    /// `method`.
    fn pinned_hashes(
        method: crate::scenario::Method,
        contacts: crate::scenario::ContactScheme,
    ) -> Vec<u64> {
        let mut got = vec![];
        for (formation, n, field, seed) in [
            ("pentagon", None, "medium", 11),
            ("ring", Some(10), "dense", 12),
            ("grid", None, "gap", 13),
            ("line", None, "sparse", 14),
            ("random", Some(7), "medium", 15),
        ] {
            let mut s = scenario(formation, n, field, seed);
            s.sim.method = method;
            s.sim.contact_scheme = contacts;
            let r = simulate(&s, Some(8.0), None).unwrap();
            let mut h = 0xcbf2_9ce4_8422_2325u64;
            for v in [&r.positions, &r.velocities, &r.controls] {
                fnv(&mut h, v.iter().map(|z| z.to_bits()));
            }
            fnv(&mut h, r.substeps_per_step.iter().map(|&k| u64::from(k)));
            // the metrics pinned here: those of the ideal robot (the options' metrics, such
            // as the saturated fraction, are 0 in these runs)
            fnv(
                &mut h,
                r.metrics
                    .entries()
                    .iter()
                    .filter(|(name, _)| *name != "saturated_fraction")
                    .map(|(_, v)| v.as_f64().to_bits()),
            );
            assert_eq!(r.metrics.saturated_fraction, 0.0);
            got.push(h);
        }
        let mut s = scenario("pentagon", None, "dense", 21);
        s.sim.method = method;
        s.sim.contact_scheme = contacts;
        let model = Model::new(&s);
        let mut state = Model::initial_state(&s);
        let mut integ = Integrator::new(model.n);
        let mut res = Residual::zeros(model.n);
        let mut h = 0xcbf2_9ce4_8422_2325u64;
        let mut rejected = 0;
        for k in 0..60u32 {
            for (j, &i) in model.coleaders.iter().enumerate() {
                let w = f64::from(k * 7 + j as u32 * 3);
                res.dnu[i] = 60.0 * (0.37 * w).sin();
                res.accel[0][i] = 8.0 * (0.53 * w).cos();
                res.accel[1][i] = 8.0 * (0.71 * w).sin();
            }
            integ.step(&model, &mut state, &res, 0.05).unwrap();
            rejected += integ.last_rejected;
            let tr = &integ.trace;
            fnv(&mut h, tr.h.iter().map(|z| z.to_bits()));
            for a in 0..2 {
                fnv(&mut h, tr.x[a].iter().chain(&tr.v[a]).map(|z| z.to_bits()));
            }
        }
        assert!(
            rejected > 0,
            "the residual run rejects no step: it tests less than it says"
        );
        got.push(h);
        got
    }

    /// The engine's trajectories are pinned to the bit, for every integrator pair: rollouts
    /// of the analytic law (every sample's positions, velocities and controls, the substeps
    /// of every control step and the metrics) and, with a large residual that drives
    /// co-leaders into obstacles (contact substeps and rejected steps), every accepted
    /// substep's state. A change of the arithmetic of the integrator, of its step-size
    /// control or of the metrics changes these hashes; a change of layout or of loop
    /// structure must not.
    #[test]
    fn trajectories_are_pinned_to_the_bit() {
        use crate::scenario::{ContactScheme, Method};
        let pins = [
            (
                Method::Ark3,
                [
                    0xfb3a2532312f9267,
                    0x7bc583d63dc39d80,
                    0x2deea889af7777c5,
                    0x201f27c4dfdab32a,
                    0xed386a386dfb7fed,
                    0xd819c33685fddb27,
                ],
            ),
            (
                Method::Ark4,
                [
                    0xa76f261f059d0823,
                    0x6d13de53ea932078,
                    0x2e71cdce2f6747f5,
                    0xc5e9d3c33f173364,
                    0xfbddfa05fbdcc02f,
                    0x963fa104821cfd3d,
                ],
            ),
            (
                Method::Ark5,
                [
                    0x48689f02a4087f5a,
                    0x12621a8ccb2cdd66,
                    0x7eb4ce1cb7c27116,
                    0x6ed27e0b9d89ceb5,
                    0xd9addfc4b4ea8e1f,
                    0x450dcb4a9c187760,
                ],
            ),
        ]
        .map(|(method, want)| {
            (
                method,
                pinned_hashes(method, ContactScheme::Ark),
                want.to_vec(),
            )
        });
        let got: Vec<_> = pins.iter().map(|(m, g, _)| (*m, g.clone())).collect();
        let want: Vec<_> = pins.iter().map(|(m, _, w)| (*m, w.clone())).collect();
        assert_eq!(got, want, "{got:#x?}");
    }

    /// The ARS contact substeps (`sim.contact_scheme = "ars"`) give the bits of the engine
    /// before contacts kept the error test: its pins, with ARK4(3)6L.
    #[test]
    fn ars_contact_trajectories_are_pinned_to_the_bit() {
        use crate::scenario::{ContactScheme, Method};
        let got = pinned_hashes(Method::Ark4, ContactScheme::Ars);
        let want = [
            0xa76f261f059d0823,
            0x271bc8d8321f4ac0,
            0x2e71cdce2f6747f5,
            0x42f07a59886c8ee2,
            0x7a01134de17114aa,
            0x1e07af9892fcfe76,
        ];
        assert_eq!(got, want, "{got:#x?}");
    }
}
