//! Many environments stepped together on a thread pool, with Gymnasium's NEXT_STEP
//! autoreset: the step after an episode ends resets that sub-environment (its action is
//! ignored) and returns the first observation of the new episode with reward 0.
//!
//! Sub-environment i reset with seed s gets seed s + i, like Gymnasium's SyncVectorEnv, so
//! the batch equals N single environments step for step. Results do not depend on the
//! number of threads: each sub-environment is stepped by exactly one thread, deterministically.
//!
//! The sub-environments are integrated side by side in SIMD lanes ([`crate::model::integrator`]):
//! pools of [`POOL`] consecutive ones, each pool on one thread through [`Simd::lanes`] lanes
//! (4 with AVX2; chosen at run time), when the environments of the pool that step (not reset)
//! share one structure. Each lane is bit-identical to its environment stepped alone, so the
//! results depend neither on the lane count nor on the pooling.

use crate::env::{Env, EnvConfig, REWARD_TERM_COUNT, StepOut};
use crate::error::{Error, Result};
use crate::model::integrator::{Lane, LaneModel, LaneWork, Runner, runner4, runner8};
use crate::model::metrics::{METRIC_COUNT, metrics_vector};
use crate::simd::Simd;
use rayon::prelude::*;
use std::sync::Arc;

/// Per-step outputs of a batch, one entry per sub-environment.
#[derive(Debug, Clone, Default)]
pub struct BatchOut {
    /// N × obs_dim.
    pub obs: Vec<f32>,
    /// N.
    pub reward: Vec<f64>,
    /// N.
    pub terminated: Vec<bool>,
    /// N.
    pub truncated: Vec<bool>,
    /// N.
    pub success: Vec<bool>,
    /// N: any contact at this step.
    pub collided: Vec<bool>,
    /// N: contact events in the episode so far (0 where `reset`).
    pub contacts: Vec<u64>,
    /// N: this entry is the first observation of a new episode (autoreset happened).
    pub reset: Vec<bool>,
    /// N: the episode ended at this step (terminated or truncated).
    pub ended: Vec<bool>,
    /// N × REWARD_TERM_COUNT reward terms.
    pub terms: Vec<f64>,
    /// N × METRIC_COUNT episode metrics (NaN rows where the episode did not end).
    pub metrics: Vec<f64>,
}

/// A batch of environments sharing one configuration.
pub struct Batch {
    envs: Vec<Env>,
    needs_reset: Vec<bool>,
    max_steps: Option<usize>,
    pool: rayon::ThreadPool,
    /// The stop flag the pool's workers poll (`crate::interrupt`).
    stop: crate::interrupt::Stop,
    cfg: Arc<EnvConfig>,
    simd: Simd,
    groups4: Vec<Option<Box<Group<4>>>>,
    groups8: Vec<Option<Box<Group<8>>>>,
}

/// A pool's lane model (a lane repacked when its model changes) and its workspace.
struct Group<const L: usize> {
    lm: LaneModel<L>,
    work: LaneWork<L>,
}

/// Environments per pool of a lane group: a rayon task steps a pool of this many consecutive
/// environments through L lanes, a lane taking the pool's next environment when its own has
/// finished its control step (so few lanes idle). 32 keeps 2 × 64 tasks for 4096
/// environments on two threads, and a pool's data in L2.
const POOL: usize = 32;

/// One sub-environment's share of a step: the env, its reset flag, its observation row, its
/// outputs and its action, as the zipped iterators of [`Batch::step`] yield them.
type EnvSlots<'a> = (
    (((&'a mut Env, &'a mut bool), &'a mut [f32]), &'a mut One),
    &'a [f32],
);

#[derive(Default, Clone, Copy)]
struct One {
    out: StepOut,
    truncated: bool,
    reset: bool,
    ended: bool,
    metrics: [f64; METRIC_COUNT],
}

impl Batch {
    /// N environments, `threads` worker threads (0 = all cores).
    pub fn new(
        cfg: EnvConfig,
        num_envs: usize,
        threads: usize,
        max_steps: Option<usize>,
    ) -> Result<Self> {
        if num_envs == 0 {
            return Err(Error::value("num_envs", "must be >= 1, got 0"));
        }
        check_batch(&cfg, num_envs, max_steps)?;
        let cfg = Arc::new(cfg);
        let envs = (0..num_envs)
            .map(|_| {
                crate::interrupt::poll(1 << 8)?;
                Env::new(cfg.clone())
            })
            .collect::<Result<Vec<_>>>()?;
        let stop = crate::interrupt::Stop::default();
        let pool =
            crate::interrupt::pool(threads, &stop).map_err(|e| Error::value("threads", e))?;
        Ok(Batch {
            needs_reset: vec![false; num_envs],
            envs,
            max_steps,
            pool,
            stop,
            cfg,
            simd: Simd::active()?,
            groups4: vec![],
            groups8: vec![],
        })
    }

    /// The estimated memory of this batch (bytes): `env::batch::memory_estimate`, checked against the
    /// available memory before the batch was built.
    pub fn memory_estimate(&self) -> f64 {
        memory_estimate(&self.cfg, self.envs.len(), self.max_steps)
    }

    /// A batch of existing environments (all built from `cfg`), e.g. copies of another
    /// batch's; `needs_reset[i]`: sub-environment i's episode ended at the last step.
    pub fn from_envs(
        cfg: Arc<EnvConfig>,
        envs: Vec<Env>,
        needs_reset: Vec<bool>,
        threads: usize,
        max_steps: Option<usize>,
    ) -> Result<Self> {
        if envs.is_empty() || needs_reset.len() != envs.len() {
            return Err(Error::value(
                "envs",
                format!(
                    "need >= 1 environments and one flag each, got {} and {}",
                    envs.len(),
                    needs_reset.len()
                ),
            ));
        }
        let stop = crate::interrupt::Stop::default();
        let pool =
            crate::interrupt::pool(threads, &stop).map_err(|e| Error::value("threads", e))?;
        Ok(Batch {
            envs,
            needs_reset,
            max_steps,
            pool,
            stop,
            cfg,
            simd: Simd::active()?,
            groups4: vec![],
            groups8: vec![],
        })
    }

    /// Step in lane groups of `simd`'s width (at most the CPU's, [`Simd::active`] by
    /// default); the results are the same bits on every level.
    pub fn set_simd(&mut self, simd: Simd) {
        self.simd = simd.min(Simd::detected());
    }

    /// The instruction set the batch steps its lane groups with.
    pub fn simd(&self) -> Simd {
        self.simd
    }

    /// Whether sub-environment i resets at the next step (its episode has ended).
    pub fn needs_reset(&self, i: usize) -> bool {
        self.needs_reset[i]
    }

    /// The time limit in steps.
    pub fn max_steps(&self) -> Option<usize> {
        self.max_steps
    }

    /// Number of sub-environments.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Never empty.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// The shared configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// Sub-environment i.
    pub fn env(&self, i: usize) -> &Env {
        &self.envs[i]
    }

    /// Reset every sub-environment (seed s → s + i; None → next in each stream); returns the
    /// observations, N × obs_dim.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f32>> {
        if let Some(s) = seed {
            let last = self.envs.len() as u64 - 1;
            if s.checked_add(last).is_none() {
                return Err(Error::value(
                    "seed",
                    format!(
                        "sub-environment i gets seed + i: seed {s} with num_envs {} passes \
                         2**64 - 1 (use a seed of at most {})",
                        self.envs.len(),
                        u64::MAX - last
                    ),
                ));
            }
        }
        let od = self.cfg.obs_dim();
        let mut obs = vec![0.0f32; self.envs.len() * od];
        let envs = &mut self.envs;
        crate::interrupt::run_on_pool(&self.pool, &self.stop, || {
            envs.par_iter_mut()
                .zip(obs.par_chunks_mut(od))
                .enumerate()
                .try_for_each(|(i, (e, o))| -> Result<()> {
                    e.reset(seed.map(|s| s + i as u64))?;
                    e.observe(o);
                    Ok(())
                })
        })?;
        self.needs_reset.iter_mut().for_each(|z| *z = false);
        Ok(obs)
    }

    /// Reset, right now, the sub-environments where `mask` is true (each to the next seed of
    /// its own stream) and return every sub-environment's current observation, N × obs_dim.
    /// This is the same-step autoreset of SB3 on top of the NEXT_STEP batch.
    pub fn reset_where(&mut self, mask: &[bool]) -> Result<Vec<f32>> {
        if mask.len() != self.envs.len() {
            return Err(Error::value(
                "mask",
                format!("must have {} entries, got {}", self.envs.len(), mask.len()),
            ));
        }
        let od = self.cfg.obs_dim();
        let mut obs = vec![0.0f32; self.envs.len() * od];
        let envs = &mut self.envs;
        let needs = &mut self.needs_reset;
        crate::interrupt::run_on_pool(&self.pool, &self.stop, || {
            envs.par_iter_mut()
                .zip(needs.par_iter_mut())
                .zip(obs.par_chunks_mut(od))
                .zip(mask.par_iter())
                .try_for_each(|(((e, need), o), &m)| -> Result<()> {
                    if m {
                        e.reset(None)?;
                        *need = false;
                    }
                    e.observe(o);
                    Ok(())
                })
        })?;
        Ok(obs)
    }

    /// Step every sub-environment; `actions` is N × act_dim.
    pub fn step(&mut self, actions: &[f32]) -> Result<BatchOut> {
        let n = self.envs.len();
        let ad = self.cfg.act_dim();
        let od = self.cfg.obs_dim();
        if actions.len() != n * ad {
            return Err(Error::value(
                "actions",
                format!("must have shape ({n}, {ad}), got {} values", actions.len()),
            ));
        }
        if let Some((k, a)) = actions.iter().enumerate().find(|(_, a)| !a.is_finite()) {
            return Err(Error::value(
                format!("actions[{}, {}]", k / ad, k % ad),
                format!("must be finite, got {a}"),
            ));
        }
        let mut obs = vec![0.0f32; n * od];
        let mut ones = vec![One::default(); n];
        let parts = Parts {
            max_steps: self.max_steps,
            dt: self.cfg.dt,
            od,
            ad,
            single: n == 1 || self.pool.current_num_threads() == 1,
        };
        let (envs, needs) = (&mut self.envs, &mut self.needs_reset);
        let pool = (&self.pool, &self.stop);
        match self.simd {
            Simd::Avx512 => step_groups(
                envs,
                needs,
                &mut obs,
                &mut ones,
                actions,
                &mut self.groups8,
                runner8(),
                pool,
                &parts,
            )?,
            Simd::Avx2 => step_groups(
                envs,
                needs,
                &mut obs,
                &mut ones,
                actions,
                &mut self.groups4,
                runner4(),
                pool,
                &parts,
            )?,
            Simd::Scalar => step_each(envs, needs, &mut obs, &mut ones, actions, pool, &parts)?,
        }
        let mut out = BatchOut {
            obs,
            reward: Vec::with_capacity(n),
            terminated: Vec::with_capacity(n),
            truncated: Vec::with_capacity(n),
            success: Vec::with_capacity(n),
            collided: Vec::with_capacity(n),
            contacts: Vec::with_capacity(n),
            reset: Vec::with_capacity(n),
            ended: Vec::with_capacity(n),
            terms: Vec::with_capacity(n * REWARD_TERM_COUNT),
            metrics: Vec::with_capacity(n * METRIC_COUNT),
        };
        for one in &ones {
            out.reward.push(one.out.reward);
            out.terminated.push(one.out.terminated);
            out.truncated.push(one.truncated);
            out.success.push(one.out.success);
            out.collided.push(one.out.collided);
            out.contacts.push(one.out.contacts);
            out.reset.push(one.reset);
            out.ended.push(one.ended);
            out.terms.extend_from_slice(&one.out.terms);
            if one.ended {
                out.metrics.extend_from_slice(&one.metrics);
            } else {
                out.metrics.extend_from_slice(&[f64::NAN; METRIC_COUNT]);
            }
        }
        Ok(out)
    }
}

/// What every sub-environment's share of a batch step needs besides its own data.
struct Parts {
    max_steps: Option<usize>,
    dt: f64,
    od: usize,
    ad: usize,
    /// Step on the calling thread (one worker, or one environment): the same work, without
    /// handing it to the pool and waiting for it, several µs per call.
    single: bool,
}

/// After an environment's integration: its step's outputs, its end of episode, its
/// observation.
fn finish_one(e: &mut Env, need: &mut bool, o: &mut [f32], one: &mut One, effort: f64, p: &Parts) {
    one.out = e.end_step(effort);
    one.truncated = p.max_steps.is_some_and(|m| e.steps >= m);
    one.ended = one.out.terminated || one.truncated;
    if one.ended {
        one.metrics = metrics_vector(&e.metrics());
        *need = true;
    }
    e.observe(o);
}

/// An environment whose episode ended at the last step: its reset and first observation.
fn reset_one(e: &mut Env, need: &mut bool, o: &mut [f32], one: &mut One) -> Result<()> {
    e.reset(None)?;
    e.observe(o);
    *need = false;
    one.reset = true;
    Ok(())
}

/// One environment at a time.
fn step_each(
    envs: &mut [Env],
    needs: &mut [bool],
    obs: &mut [f32],
    ones: &mut [One],
    actions: &[f32],
    (pool, stop): (&rayon::ThreadPool, &crate::interrupt::Stop),
    p: &Parts,
) -> Result<()> {
    let one_env = |((((e, need), o), one), a): EnvSlots<'_>| -> Result<()> {
        if *need {
            return reset_one(e, need, o, one);
        }
        let effort = e.begin_step(a)?;
        e.integrate()?;
        finish_one(e, need, o, one, effort, p);
        Ok(())
    };
    if p.single {
        envs.iter_mut()
            .zip(needs.iter_mut())
            .zip(obs.chunks_mut(p.od))
            .zip(ones.iter_mut())
            .zip(actions.chunks(p.ad))
            .try_for_each(one_env)
    } else {
        crate::interrupt::run_on_pool(pool, stop, || {
            envs.par_iter_mut()
                .zip(needs.par_iter_mut())
                .zip(obs.par_chunks_mut(p.od))
                .zip(ones.par_iter_mut())
                .zip(actions.par_chunks(p.ad))
                .try_for_each(one_env)
        })
    }
}

/// In lane groups of L consecutive environments, each group on one thread.
#[allow(clippy::too_many_arguments)]
fn step_groups<const L: usize>(
    envs: &mut [Env],
    needs: &mut [bool],
    obs: &mut [f32],
    ones: &mut [One],
    actions: &[f32],
    groups: &mut Vec<Option<Box<Group<L>>>>,
    run: Runner<L>,
    (pool, stop): (&rayon::ThreadPool, &crate::interrupt::Stop),
    p: &Parts,
) -> Result<()> {
    groups.resize_with(envs.len().div_ceil(POOL), || None);
    let one_group = |(((((envs, needs), obs), ones), acts), group): GroupSlots<'_, L>| {
        step_group(envs, needs, obs, ones, acts, group, run, p)
    };
    if p.single {
        envs.chunks_mut(POOL)
            .zip(needs.chunks_mut(POOL))
            .zip(obs.chunks_mut(p.od * POOL))
            .zip(ones.chunks_mut(POOL))
            .zip(actions.chunks(p.ad * POOL))
            .zip(groups.iter_mut())
            .try_for_each(one_group)
    } else {
        crate::interrupt::run_on_pool(pool, stop, || {
            envs.par_chunks_mut(POOL)
                .zip(needs.par_chunks_mut(POOL))
                .zip(obs.par_chunks_mut(p.od * POOL))
                .zip(ones.par_chunks_mut(POOL))
                .zip(actions.par_chunks(p.ad * POOL))
                .zip(groups.par_iter_mut())
                .try_for_each(one_group)
        })
    }
}

/// A lane group's share of a batch step, as the zipped iterators of [`step_groups`] yield it.
type GroupSlots<'a, const L: usize> = (
    (
        (
            ((&'a mut [Env], &'a mut [bool]), &'a mut [f32]),
            &'a mut [One],
        ),
        &'a [f32],
    ),
    &'a mut Option<Box<Group<L>>>,
);

/// One pool (up to [`POOL`] environments): resets, then the environments that step, through
/// L lanes when they fit one lane model (else one at a time), then their outputs.
#[allow(clippy::too_many_arguments)]
fn step_group<const L: usize>(
    envs: &mut [Env],
    needs: &mut [bool],
    obs: &mut [f32],
    ones: &mut [One],
    acts: &[f32],
    group: &mut Option<Box<Group<L>>>,
    run: Runner<L>,
    p: &Parts,
) -> Result<()> {
    let mut effort = [0.0; POOL];
    let mut stepping = [false; POOL];
    for (j, e) in envs.iter_mut().enumerate() {
        let o = &mut obs[j * p.od..(j + 1) * p.od];
        if needs[j] {
            reset_one(e, &mut needs[j], o, &mut ones[j])?;
            continue;
        }
        effort[j] = e.begin_step(&acts[j * p.ad..(j + 1) * p.ad])?;
        stepping[j] = true;
    }
    let models = || {
        (0..envs.len())
            .filter(|&j| stepping[j])
            .map(|j| &envs[j].model)
    };
    let Some(first) = models().next() else {
        return Ok(());
    };
    let fits_all = |g: &Group<L>| models().all(|m| g.lm.fits(m));
    let several = models().nth(1).is_some();
    let mut in_lanes = several && group.as_deref().is_some_and(fits_all);
    if several && !in_lanes {
        // repack from the first; still no fit when the pool mixes structures
        let n_obs = models().map(|m| m.obstacles.len()).max().unwrap_or(0);
        let lm = LaneModel::new(first, n_obs);
        match group {
            Some(g) => g.lm = lm,
            None => {
                *group = Some(Box::new(Group {
                    lm,
                    work: LaneWork::default(),
                }))
            }
        }
        in_lanes = group.as_deref().is_some_and(fits_all);
    }
    if !in_lanes {
        for (j, e) in envs.iter_mut().enumerate() {
            if stepping[j] {
                e.integrate()?;
            }
        }
    } else {
        let g = group.as_mut().expect("a lane group was packed above");
        // a control step of more substeps than a trace chunk holds pauses with its chunk
        // full: the chunk is read, and the environments that paused go on together
        let mut going = stepping;
        while going.iter().any(|&s| s) {
            let mut lanes: Vec<Lane<'_>> = envs
                .iter_mut()
                .enumerate()
                .filter(|(j, _)| going[*j])
                .map(|(_, e)| e.lane())
                .collect();
            let mut out: Vec<Result<()>> = lanes.iter().map(|_| Ok(())).collect();
            // SAFETY: `run` is compiled for an instruction set the CPU has (runner4 /
            // runner8 check `Simd::detected`).
            unsafe { run(&mut g.work, &mut g.lm, &mut lanes, &mut out, p.dt) };
            drop(lanes);
            if let Err(e) = out.into_iter().collect::<Result<Vec<()>>>() {
                // the batch step fails here: no control step is left half-taken
                envs.iter_mut().for_each(Env::cancel_chunks);
                return Err(e);
            }
            for (j, e) in envs.iter_mut().enumerate() {
                going[j] = going[j] && e.read_chunk();
            }
        }
    }
    for (j, e) in envs.iter_mut().enumerate() {
        if stepping[j] {
            let o = &mut obs[j * p.od..(j + 1) * p.od];
            finish_one(e, &mut needs[j], o, &mut ones[j], effort[j], p);
        }
    }
    Ok(())
}

/// Estimated bytes of a batch of `num_envs` environments of `cfg` whose episodes last at
/// most `max_steps` control steps ([`env_bytes`](crate::scenario::limits::env_bytes) each).
pub fn memory_estimate(cfg: &EnvConfig, num_envs: usize, max_steps: Option<usize>) -> f64 {
    use crate::env::Source;
    use crate::scenario::limits::{EnvSize, env_bytes};
    let (n, k, duration, max_substep) = match &cfg.source {
        Source::Fixed(s) => (s.n(), s.obstacles.len(), s.sim.duration, s.sim.max_substep),
        Source::Random { formation, field } => (
            formation.n.unwrap_or(formation.shape.len().max(9)),
            field.n_obstacles,
            field.duration,
            crate::scenario::Sim::default().max_substep,
        ),
    };
    let episode = (duration / cfg.dt).min(crate::scenario::limits::MAX_STEPS);
    let steps = max_steps.map_or(episode, |m| (m as f64).min(episode));
    num_envs as f64
        * env_bytes(&EnvSize {
            agents: n,
            obstacles: k,
            obs_dim: cfg.obs_dim(),
            act_dim: cfg.act_dim(),
            episode_steps: steps,
            substeps: (cfg.dt / max_substep).ceil(),
        })
}

/// Check a batch of `num_envs` environments of `cfg` against
/// [`MAX_ENVS`](crate::scenario::limits::MAX_ENVS) and its [`memory_estimate`].
fn check_batch(cfg: &EnvConfig, num_envs: usize, max_steps: Option<usize>) -> Result<()> {
    use crate::scenario::limits::{MAX_ENVS, check_memory};
    if num_envs > MAX_ENVS {
        return Err(Error::value(
            "num_envs",
            format!("must be at most {MAX_ENVS}, got {num_envs}"),
        ));
    }
    check_memory(
        &format!("num_envs={num_envs}"),
        memory_estimate(cfg, num_envs, max_steps),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::config::SimSettings;
    use crate::env::{ActionMode, RewardWeights, Source};
    use crate::presets::{FieldSpec, FormationSpec};
    use crate::scenario::{Gains, Method};

    fn cfg() -> EnvConfig {
        EnvConfig {
            source: Source::Random {
                formation: FormationSpec::preset("pentagon"),
                field: FieldSpec::preset("medium").unwrap(),
            },
            controller: Gains {
                nu_gain: 10.0,
                ..Gains::default()
            },
            override_controller: true,
            dt: 0.05,
            action_mode: ActionMode::Nu,
            residual_scale: 5.0,
            k_obstacles: 4,
            weights: RewardWeights::default(),
            goal_tolerance: 0.05,
            speed_tolerance: 0.1,
            terminate_on_collision: false,
            slots: 5,
            sim: Default::default(),
            sensing_range: None,
            u_max: None,
            noise: Default::default(),
            lidar: None,
            randomize: Default::default(),
        }
    }

    #[test]
    fn batch_equals_single_envs_and_threads_do_not_matter() {
        for method in [None, Some(Method::Ark4), Some(Method::Ark5)] {
            batch_equals_singles(EnvConfig {
                sim: SimSettings {
                    method,
                    ..Default::default()
                },
                ..cfg()
            });
        }
    }

    /// With a sensing range (3 m: obstacles enter and leave it during the episodes) the
    /// batch's lane groups still give the bits of single environments.
    #[test]
    fn batch_equals_single_envs_with_limited_sensing() {
        batch_equals_singles(EnvConfig {
            sensing_range: Some(3.0),
            ..cfg()
        });
    }

    /// With an actuator limit (saturated for much of the episodes) the batch's lane groups
    /// give the bits of single environments too.
    #[test]
    fn batch_equals_single_envs_with_saturation() {
        batch_equals_singles(EnvConfig {
            u_max: Some(4.0),
            sensing_range: Some(3.0),
            ..cfg()
        });
    }

    /// With every perturbation on (observation and action noise, a disturbance held over
    /// two control steps), the batch's environments draw them from their own episode seeds
    /// and give the bits of single environments.
    #[test]
    fn batch_equals_single_envs_with_perturbations() {
        batch_equals_singles(EnvConfig {
            u_max: Some(6.0),
            noise: super::super::config::Noise {
                obs_position: 0.05,
                obs_velocity: 0.02,
                action: 0.1,
                disturbance: 0.5,
                disturbance_hold: 0.1,
                actuator: 0.3,
            },
            ..cfg()
        });
    }

    /// With every mass, link and radius randomized per episode (and a perturbation on), each
    /// environment of the batch draws its episode's scenario as it does alone.
    #[test]
    fn batch_equals_single_envs_with_randomization() {
        batch_equals_singles(EnvConfig {
            randomize: super::super::config::Randomize {
                mass: 1.5,
                spring: 1.5,
                radius: 1.3,
            },
            noise: super::super::config::Noise {
                actuator: 0.5,
                ..Default::default()
            },
            ..cfg()
        });
    }

    /// The batch of every instruction set and thread count steps the bits of single
    /// environments of `c`.
    fn batch_equals_singles(c: EnvConfig) {
        // 11 environments: lane groups of 4 and of 8 with a partly filled last group, and
        // resets scattering the environments that step within a group
        let n = 11;
        let mut batches = vec![];
        for simd in Simd::ALL.into_iter().filter(|&s| s <= Simd::detected()) {
            for threads in [1, 2] {
                let mut b = Batch::new(c.clone(), n, threads, Some(50)).unwrap();
                b.set_simd(simd);
                batches.push(b);
            }
        }
        let mut singles: Vec<Env> = (0..n)
            .map(|_| Env::new(Arc::new(c.clone())).unwrap())
            .collect();
        let o1 = batches[0].reset(Some(100)).unwrap();
        for b in &mut batches[1..] {
            assert_eq!(b.reset(Some(100)).unwrap(), o1);
        }
        let od = c.obs_dim();
        for (i, e) in singles.iter_mut().enumerate() {
            e.reset(Some(100 + i as u64)).unwrap();
            let mut o = vec![0.0; od];
            e.observe(&mut o);
            assert_eq!(&o1[i * od..(i + 1) * od], &o[..]);
        }
        let ad = c.act_dim();
        let mut done = vec![false; n];
        for t in 0..120 {
            let acts: Vec<f32> = (0..n * ad)
                .map(|k| (((k * 7 + t * 3) % 11) as f32 / 5.0) - 1.0)
                .collect();
            let r1 = batches[0].step(&acts).unwrap();
            for b in &mut batches[1..] {
                let r = b.step(&acts).unwrap();
                assert_eq!(r.obs, r1.obs, "{:?} {:?} step {t}", c.sim.method, b.simd());
                assert_eq!(r.reward, r1.reward);
                assert_eq!(r.reset, r1.reset);
                let same_metrics = r
                    .metrics
                    .iter()
                    .zip(&r1.metrics)
                    .all(|(x, y)| x.to_bits() == y.to_bits());
                assert!(same_metrics, "{:?} step {t}", b.simd());
            }
            for (i, e) in singles.iter_mut().enumerate() {
                let mut o = vec![0.0; od];
                if done[i] {
                    e.reset(None).unwrap();
                    done[i] = false;
                    assert!(r1.reset[i]);
                } else {
                    let s = e.step(&acts[i * ad..(i + 1) * ad]).unwrap();
                    assert_eq!(s.reward, r1.reward[i]);
                    done[i] = s.terminated || e.steps >= 50;
                }
                e.observe(&mut o);
                assert_eq!(
                    &r1.obs[i * od..(i + 1) * od],
                    &o[..],
                    "{:?} env {i} step {t}",
                    c.sim.method
                );
            }
        }
        // the lane groups were used, not only the one-at-a-time path
        for b in &batches {
            let grouped = match b.simd() {
                Simd::Scalar => true,
                Simd::Avx2 => b.groups4.iter().any(Option::is_some),
                Simd::Avx512 => b.groups8.iter().any(Option::is_some),
            };
            assert!(grouped, "{:?} never stepped a lane group", b.simd());
        }
    }

    /// Control steps taken in chunks of 3 trace states (every step of this config): the
    /// batch steps the same bits as in one piece, and as single environments in chunks.
    #[test]
    fn control_steps_in_chunks_are_the_same_steps_in_the_batch() {
        use crate::model::metrics::{METRIC_NAMES, MIN_RESOLUTION};
        let n = 11;
        let mut whole = Batch::new(cfg(), n, 2, Some(50)).unwrap();
        let mut chunked = Batch::new(cfg(), n, 2, Some(50)).unwrap();
        chunked
            .envs
            .iter_mut()
            .for_each(|e| e.integ.chunk_states = Some(3));
        let mut singles: Vec<Env> = (0..n).map(|_| Env::new(Arc::new(cfg())).unwrap()).collect();
        singles
            .iter_mut()
            .for_each(|e| e.integ.chunk_states = Some(3));
        assert_eq!(
            whole.reset(Some(100)).unwrap(),
            chunked.reset(Some(100)).unwrap()
        );
        for (i, e) in singles.iter_mut().enumerate() {
            e.reset(Some(100 + i as u64)).unwrap();
        }
        let (od, ad) = (cfg().obs_dim(), cfg().act_dim());
        let mut done = vec![false; n];
        let mut long_steps = 0;
        for t in 0..120 {
            let acts: Vec<f32> = (0..n * ad)
                .map(|k| (((k * 7 + t * 3) % 11) as f32 / 5.0) - 1.0)
                .collect();
            let (w, c) = (whole.step(&acts).unwrap(), chunked.step(&acts).unwrap());
            assert_eq!(c.obs, w.obs, "step {t}");
            assert_eq!(c.reward, w.reward, "step {t}");
            assert_eq!(c.reset, w.reset);
            for (k, (x, y)) in c.metrics.iter().zip(&w.metrics).enumerate() {
                let name = METRIC_NAMES[k % METRIC_NAMES.len()];
                let close = x.to_bits() == y.to_bits() || (x - y).abs() <= MIN_RESOLUTION;
                assert!(close, "{name} step {t}: {x} vs {y}");
            }
            long_steps += chunked
                .envs
                .iter()
                .filter(|e| e.last_substeps() > 2)
                .count();
            for (i, e) in singles.iter_mut().enumerate() {
                let mut o = vec![0.0; od];
                if done[i] {
                    e.reset(None).unwrap();
                    done[i] = false;
                } else {
                    let s = e.step(&acts[i * ad..(i + 1) * ad]).unwrap();
                    assert_eq!(s.reward, c.reward[i]);
                    done[i] = s.terminated || e.steps >= 50;
                }
                e.observe(&mut o);
                assert_eq!(&c.obs[i * od..(i + 1) * od], &o[..], "env {i} step {t}");
            }
        }
        assert!(long_steps > 0, "no control step was taken in chunks");
        assert!(
            chunked
                .groups4
                .iter()
                .chain(&whole.groups4)
                .any(Option::is_some)
                || Simd::detected() == Simd::Scalar
        );
    }

    #[test]
    fn seeded_reset_is_the_field_of_that_seed_and_streams_are_disjoint() {
        let c = cfg();
        let mut e = Env::new(Arc::new(c.clone())).unwrap();
        e.reset(Some(1234)).unwrap();
        let Source::Random { formation, field } = &c.source else {
            unreachable!()
        };
        let s = crate::presets::random_scenario(1234, formation, field, c.controller).unwrap();
        let mut want = s.clone();
        want.sim.dt = c.dt;
        assert_eq!(e.scenario, want);
        assert_eq!(e.episode_seed, 1234);
        e.reset(None).unwrap();
        assert!(e.episode_seed >= 1 << 62 && e.episode_seed < 1 << 63);
    }

    #[test]
    fn nan_action_is_an_error() {
        let mut b = Batch::new(cfg(), 2, 1, None).unwrap();
        b.reset(Some(0)).unwrap();
        let mut a = vec![0.0f32; 2 * cfg().act_dim()];
        a[3] = f32::NAN;
        let e = b.step(&a).unwrap_err();
        assert!(e.to_string().contains("actions[0, 3]"), "{e}");
    }
}
