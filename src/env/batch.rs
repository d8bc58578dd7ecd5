//! Many environments stepped together on a thread pool, with Gymnasium's NEXT_STEP
//! autoreset: the step after an episode ends resets that sub-environment (its action is
//! ignored) and returns the first observation of the new episode with reward 0.
//!
//! Sub-environment i reset with seed s gets seed s + i, like Gymnasium's SyncVectorEnv, so
//! the batch equals N single environments step for step. Results do not depend on the
//! number of threads: each sub-environment is stepped by exactly one thread, deterministically.

use crate::env::{Env, EnvConfig, REWARD_TERM_COUNT, StepOut};
use crate::error::{Error, Result};
use crate::model::metrics::{METRIC_COUNT, metrics_vector};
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
    cfg: Arc<EnvConfig>,
}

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
        crate::scenario::limits::check_batch(&cfg, num_envs)?;
        let cfg = Arc::new(cfg);
        let envs = (0..num_envs)
            .map(|_| Env::new(cfg.clone()))
            .collect::<Result<Vec<_>>>()?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| Error::value("threads", e.to_string()))?;
        Ok(Batch {
            needs_reset: vec![false; num_envs],
            envs,
            max_steps,
            pool,
            cfg,
        })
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
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| Error::value("threads", e.to_string()))?;
        Ok(Batch {
            envs,
            needs_reset,
            max_steps,
            pool,
            cfg,
        })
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
        let od = self.cfg.obs_dim();
        let mut obs = vec![0.0f32; self.envs.len() * od];
        let envs = &mut self.envs;
        self.pool.install(|| {
            envs.par_iter_mut()
                .zip(obs.par_chunks_mut(od))
                .enumerate()
                .try_for_each(|(i, (e, o))| -> Result<()> {
                    e.reset(seed.map(|s| s.wrapping_add(i as u64)))?;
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
        self.pool.install(|| {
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
        let max_steps = self.max_steps;
        let envs = &mut self.envs;
        let needs = &mut self.needs_reset;
        let one_env = |((((e, need), o), one), a): EnvSlots<'_>| -> Result<()> {
            if *need {
                e.reset(None)?;
                e.observe(o);
                *need = false;
                one.reset = true;
                return Ok(());
            }
            one.out = e.step(a)?;
            one.truncated = max_steps.is_some_and(|m| e.steps >= m);
            one.ended = one.out.terminated || one.truncated;
            if one.ended {
                one.metrics = metrics_vector(&e.metrics());
                *need = true;
            }
            e.observe(o);
            Ok(())
        };
        if n == 1 || self.pool.current_num_threads() == 1 {
            // one worker: the calling thread steps them (the same work, without handing it
            // to the pool and waiting for it, several µs per call)
            envs.iter_mut()
                .zip(needs.iter_mut())
                .zip(obs.chunks_mut(od))
                .zip(ones.iter_mut())
                .zip(actions.chunks(ad))
                .try_for_each(one_env)?;
        } else {
            self.pool.install(|| {
                envs.par_iter_mut()
                    .zip(needs.par_iter_mut())
                    .zip(obs.par_chunks_mut(od))
                    .zip(ones.par_iter_mut())
                    .zip(actions.par_chunks(ad))
                    .try_for_each(one_env)
            })?;
        }
        let mut out = BatchOut {
            obs,
            reward: Vec::with_capacity(n),
            terminated: Vec::with_capacity(n),
            truncated: Vec::with_capacity(n),
            success: Vec::with_capacity(n),
            collided: Vec::with_capacity(n),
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{ActionMode, RewardWeights, Source};
    use crate::presets::{FieldSpec, FormationSpec};
    use crate::scenario::Gains;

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
        }
    }

    #[test]
    fn batch_equals_single_envs_and_threads_do_not_matter() {
        let n = 6;
        let mut b1 = Batch::new(cfg(), n, 1, Some(50)).unwrap();
        let mut b2 = Batch::new(cfg(), n, 2, Some(50)).unwrap();
        let mut singles: Vec<Env> = (0..n).map(|_| Env::new(Arc::new(cfg())).unwrap()).collect();
        let o1 = b1.reset(Some(100)).unwrap();
        let o2 = b2.reset(Some(100)).unwrap();
        assert_eq!(o1, o2);
        let od = cfg().obs_dim();
        for (i, e) in singles.iter_mut().enumerate() {
            e.reset(Some(100 + i as u64)).unwrap();
            let mut o = vec![0.0; od];
            e.observe(&mut o);
            assert_eq!(&o1[i * od..(i + 1) * od], &o[..]);
        }
        let ad = cfg().act_dim();
        let mut done = vec![false; n];
        for t in 0..120 {
            let acts: Vec<f32> = (0..n * ad)
                .map(|k| (((k * 7 + t * 3) % 11) as f32 / 5.0) - 1.0)
                .collect();
            let r1 = b1.step(&acts).unwrap();
            let r2 = b2.step(&acts).unwrap();
            assert_eq!(r1.obs, r2.obs);
            assert_eq!(r1.reward, r2.reward);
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
                assert_eq!(&r1.obs[i * od..(i + 1) * od], &o[..], "env {i} step {t}");
            }
        }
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
