"""``FVSA-v0``: one formation, residual actions on the co-leaders, random obstacle fields."""

from __future__ import annotations

from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from .. import _core
from ..scenario import Scenario
from .common import (
    ENV_DEFAULTS,
    build_config,
    draw_scenario,
    engine_action,
    engine_seed,
    fit_scenario_view,
)

REWARD_TERMS: tuple[str, ...] = tuple(_core.REWARD_TERMS)
METRIC_NAMES: tuple[str, ...] = tuple(_core.METRIC_NAMES)


class FVSAEnv(gym.Env, EzPickle):
    """## Description

    A formation of n planar robots (double integrators) is chained by stiff virtual
    spring-dampers in X order and in Y order (the flexible virtual structure of the paper;
    K = 5500, C = 12000). The co-leaders — the robots on the convex hull of the desired
    shape — follow the analytic Lyapunov law u_a = −(b+α) q̇ − bα e plus the regulating term
    u_r = ν R^⊥ with ν = g Σ_k s_k / d_k that bends their paths around circular obstacles.
    The agent learns a *residual* on top of that law; the formation term u_f stays analytic.
    Each episode draws a formation and an obstacle field from the episode seed (Rust, PCG64).

    ## Action Space

    ``Box(-1, 1, (slots·w,), float32)``, one slot per co-leader (sorted by agent index;
    padded slots are ignored). ``action_mode="nu"`` (w = 1): Δν_j = residual_scale · a_j is
    added to the analytic ν_j — it stays perpendicular to R_j, so the Lyapunov decrease is
    kept. ``action_mode="accel"`` (w = 2): an acceleration residual residual_scale · (a_x, a_y)
    m/s². Actions are held over the control step; any stride and real dtype is accepted; finite
    values outside [-1, 1] are clipped (before the cast to float32, so 1e300 acts as 1); NaN or
    infinite values raise ``ValueError`` naming the index. **The zero action is exactly the analytic law.**

    ## Observation Space

    ``Box(-10, 10, (slots · (8 + 6k),), float32)``; per co-leader slot:

    | Num | Observation | Scale |
    |-----|-------------|-------|
    | 0-1 | goal error e_j = q_j − C_j | / 10 m |
    | 2-3 | velocity q̇_j | / 2 m/s |
    | 4-5 | R_j = q̇_j + α e_j | / 10 m/s |
    | 6 | analytic ν_j | asinh(ν_j) / 4 |
    | 7 | slot active (1) or padding (0) | |
    | 8+6m … 13+6m | m-th nearest sensed obstacle: O − q_j (/10 m, 2), radius (/5 m), clearance (/5 m), side s_jm (±1), present (1/0) | |

    With ``sensing_range`` ρ, an obstacle of clearance > ρ is not sensed: it adds nothing to
    ν_j and its block is padding (zeros, present 0).

    ## Rewards

    r = w_p (Φ_prev − Φ) − w_o·#agents inside obstacles − w_a·#pairs closer than the contact
    distance − w_f·RMS formation error − w_e·mean a² + w_s·[success], with Φ the mean distance
    of the agents to their goals. Defaults w = (1, 1, 1, 0.1, 0.01, 10). Each term is in
    ``env.unwrapped.reward_terms()`` (and in ``info["reward_terms"]`` with
    ``info_dicts=True``). Obstacle contact counts every agent, interior ones included.

    ## Starting State

    The formation at rest in its desired shape, centred 15-25 m from the goal (field preset),
    or the fixed ``scenario``'s start.

    ## Episode End

    Terminated when every agent is within ``goal_tolerance`` of its goal and slower than
    ``speed_tolerance`` (``info["is_success"]`` is True if, in addition, no agent touched an
    obstacle), or on any contact if ``terminate_on_collision``. Truncated by the TimeLimit
    (600 steps = 30 s at dt = 0.05). ``env.unwrapped.metrics()`` gives the engine's metrics
    of the episode so far at any time.

    ## Info

    Flat and numeric, so every toolchain can batch it: ``reset`` gives ``episode_seed``;
    ``step`` gives ``is_success``, ``collided``, ``episode_collided`` (bools) and
    ``contacts_so_far`` (an int). ``collided`` is *this step's*: any contact (an agent in an
    obstacle, two agents closer than the contact distance) during the step, between the
    samples included, so an episode with contacts can end on a step with ``collided``
    False. ``episode_collided`` is the episode's: any contact so far, and
    ``contacts_so_far`` counts the contact events (entries into contact, obstacle and
    inter-agent: the metrics' ``obstacle_contacts + agent_contacts``). With ``info_dicts=True`` a step
    also gives the nested dicts ``reward_terms`` and, at termination and on the step that
    reaches the scenario's duration (the registered TimeLimit), ``metrics``.

    ## Arguments

    | kwarg | default | meaning |
    |---|---|---|
    | formation | "pentagon" | preset (pentagon, wedge, line, grid, ring, random) or an n x 2 shape |
    | n_agents | preset's | agents for presets that take a size |
    | formation_size | 1.0 | spacing of the preset (m) |
    | field | "medium" | field preset (empty, sparse, medium, dense, gap) or a dict of parameters |
    | scenario | None | a fixed Scenario (or dict / path) instead of random fields |
    | action_mode | "nu" | "nu" or "accel" |
    | residual_scale | 10 (nu), 2 (accel) | Δν or m/s² per unit action |
    | dt | 0.05 | control step (s) |
    | nu_gain, alpha, b, avoid | tuned, "coleaders" | analytic law gains (default: tuned for the preset, models/tuned_gains.json) and avoid mode |
    | reward_weights | defaults above | dict of progress, obstacle, agent, formation, effort, success |
    | terminate_on_collision | False | end on any contact |
    | k_obstacles | 4 | obstacles observed per co-leader |
    | observation, lidar_rays, lidar_range | "nearest", 16, 10 m | "lidar": in place of the obstacle blocks, lidar_rays floats per slot, ray m at angle 2πm/lidar_rays (world frame) giving the distance to the first obstacle boundary over lidar_range, in [0, 1] |
    | u_max | None | actuator limit (m/s²; None: the scenario's, unlimited for random fields): each robot's total commanded acceleration, residual included, saturated at ‖a‖ ≤ u_max inside the ODE |
    | obs_noise_position, obs_noise_velocity | 0, 0 | σ (m, m/s) of the Gaussian noise on each co-leader's observed position and velocity (every feature computed from the noisy values) |
    | action_noise | 0 | σ of the Gaussian noise on every clipped action component (the sum clipped again) |
    | disturbance_std, disturbance_hold | 0, 0 | σ (m/s²) of a disturbance acceleration on every robot, redrawn every disturbance_hold s (whole control steps, at least one) and held |
    | actuator_noise | 0 | σ (m/s²) of an acceleration on every robot, redrawn every control step (added to the disturbance) |
    | randomize_mass, randomize_spring, randomize_radius | 1, 1, 1 | factors f in [1, 10] (1: off): each episode's masses, link K and C (each link apart) and obstacle radii, each x·exp(U(−ln f, ln f)); a grown obstacle keeps half its clearance from every start and goal |
    | sensing_range | None | sensing range ρ (m; None: the scenario's, unlimited for random fields): obstacles of clearance > ρ are neither in ν nor observed |
    | goal_tolerance, speed_tolerance | 0.05 m, 0.1 m/s | success test |
    | sim | None | dict of max_substep, rtol, atol, atol_velocity, method, contact_scheme: the integrator settings of every episode (the scenario keys sim.*; method is "ark3", "ark4" or "ark5", contact_scheme "ark" or "ars") |
    | info_dicts | False | also put the dicts reward_terms and metrics in info |
    | render_mode | None | "rgb_array" or "human" |

    An unknown keyword raises ``TypeError`` in Python's standard wording ("got an
    unexpected keyword argument").
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 20}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        EzPickle.__init__(self, render_mode=render_mode, **kwargs)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode: must be one of {self.metadata['render_modes']} or None, got {render_mode!r}"
            )
        self._kwargs = {**ENV_DEFAULTS, **kwargs}
        cfg, core_scn = build_config(kwargs, type(self).__name__)
        self._core = _core.CoreEnv(cfg, core_scn)
        self.info_dicts = bool(self._kwargs["info_dicts"])
        self._terms: tuple[float, ...] = (0.0,) * len(REWARD_TERMS)
        self.n_slots = self._core.n_slots
        self.obs_per_slot = self._core.obs_per_slot
        self.act_per_slot = self._core.act_dim // self.n_slots
        bound = float(_core.OBS_BOUND)
        self.observation_space: spaces.Box = spaces.Box(
            -bound, bound, (self._core.obs_dim,), np.float32
        )
        self.action_space: spaces.Box = spaces.Box(-1.0, 1.0, (self._core.act_dim,), np.float32)
        self._act_shape = (self._core.act_dim,)
        self.render_mode = render_mode
        self._renderer: Any = None
        self._window: Any = None
        self._trail: deque = deque(maxlen=400)
        self._started = False
        self._horizon = 0

    # -- state exposed to users --------------------------------------------------------
    @property
    def scenario(self) -> Scenario:
        """The current episode's scenario (replayable with ``fvsa_env.simulate``)."""
        return Scenario(self._core.scenario)

    @property
    def dt(self) -> float:
        """Control step (s)."""
        return float(self._kwargs["dt"])

    @property
    def positions(self) -> np.ndarray:
        """(n, 2) positions now."""
        return self._core.positions

    @property
    def velocities(self) -> np.ndarray:
        """(n, 2) velocities now."""
        return self._core.velocities

    @property
    def goals(self) -> np.ndarray:
        """(n, 2) goals C_i."""
        return self._core.goals

    @property
    def slot_agents(self) -> list[int]:
        """Agent index of each action/observation slot (-1 = padding)."""
        return self._core.slot_agents

    @property
    def n_agents(self) -> int:
        """Robots of the formation (the same every episode)."""
        return int(self._core.n)

    def agent_features(self) -> np.ndarray:
        """Every robot's goal error (/10 m) and velocity (/2 m/s) now, agent order, flat:
        the extra part of the PettingZoo env's ``state()``."""
        return self._core.agent_features()

    @property
    def nu(self) -> np.ndarray:
        """The analytic ν of every agent now."""
        return self._core.nu

    def metrics(self) -> dict[str, Any]:
        """The episode's engine metrics so far."""
        return self._core.metrics()

    def reward_terms(self) -> dict[str, float]:
        """The weighted terms of the last step's reward (zeros right after a reset)."""
        return dict(zip(REWARD_TERMS, self._terms, strict=True))

    # -- gymnasium API -------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        seed = engine_seed(seed, True, self.np_random)  # validate before touching any state
        super().reset(seed=seed)
        obs = self._core.reset(engine_seed(seed, self._started, self.np_random))
        self._started = True
        self._horizon = self._core.horizon
        self._trail.clear()
        self._terms = (0.0,) * len(REWARD_TERMS)
        if self.render_mode is not None:
            self._trail.append(self._core.positions)
            self._renderer = None
        if self.render_mode == "human":
            self.render()
        return obs, {"episode_seed": self._core.episode_seed}

    def step(self, action):
        obs, reward, terminated, success, collided, terms, contacts = self._core.step(
            engine_action(action, self._act_shape)
        )
        self._terms = terms  # the dict is built only when asked for (reward_terms())
        info: dict[str, Any] = {
            "is_success": success,
            "collided": collided,
            "episode_collided": contacts > 0,
            "contacts_so_far": contacts,
        }
        if self.info_dicts:
            info["reward_terms"] = self.reward_terms()
            if terminated or self._core.steps >= self._horizon:
                info["metrics"] = self._core.metrics()
        if self.render_mode is not None:
            self._trail.append(self._core.positions)
            if self.render_mode == "human":
                self.render()
        return obs, reward, terminated, False, info

    # -- copy and pickle -----------------------------------------------------------------
    # EzPickle would rebuild a fresh env from the constructor arguments; instead a copy or a
    # pickle continues the episode exactly (the engine's state is replayed bit for bit).
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None
        state["_window"] = None
        state.pop("_view", None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode to the env.")
            return None
        frame = self._frame()
        if self.render_mode == "human":
            from ..render import HumanWindow

            if self._window is None:
                self._window = HumanWindow(fps=self.metadata["render_fps"], title="FVSA-v0")
            self._window.show(frame)
            return None
        return frame

    def _frame(self) -> np.ndarray:
        from ..render import Renderer

        scn = self.scenario
        trails = np.asarray(self._trail) if len(self._trail) > 1 else None
        if self._renderer is None:
            self._renderer = Renderer(width=480, height=480)
            self._view = fit_scenario_view(self._renderer, scn)
        return draw_scenario(
            self._renderer, scn, self._core.positions, self._view, trails, self._core.time
        )

    def close(self):
        if self._window is not None:
            self._window.close()
            self._window = None
