"""One episode of any agent in any condition: what ``paper``, ``compare`` and ``sweep`` run.

:class:`Conditions` is the one description of what an episode runs under, whatever the
agent: the scenario, the disturbance, the model mismatch, the map error, the duration and
how the safety layer is solved. ``paper``, ``compare`` and ``sweep`` all build their runs
from it (the first two from the same command-line flags, :func:`add_condition_arguments`,
:meth:`Conditions.from_args`). An :class:`Episode` is one closed-loop run: an agent with
its CBF variant and seed, under some conditions; small, frozen and picklable.
:func:`run_episode` builds the env and the agent where it runs (a worker of
:mod:`agents.backend`) and returns the :class:`~agents.evaluate.EpisodeRecord` of
:func:`~agents.evaluate.rollout`.

The safety layers (the MPC planner's and the filter's CasADi solvers) are built once per
worker process and reused by every later episode that needs the same configuration
(:class:`SafetyCache`); a solver is never pickled. Reuse does not change a result: the
controller is reset at every episode (tests/test_sweep_runner.py checks that an episode run
after others in a worker is bit-identical to one run in a fresh worker).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

AGENTS = ("random", "scripted", "scripted+filter", "ppo", "ppo+filter", "mpc", "oracle")
"""The agents of ``auv-safe compare`` and ``sweep``; ``+filter`` wraps the env in the safety
filter; ``oracle`` is the privileged reference of :mod:`agents.oracle` (true plant, current
and map), with no safety layer of its own."""

DEFAULT_AGENTS = tuple(a for a in AGENTS if a != "oracle")
"""What ``auv-safe compare`` runs when no agents are named: all but the oracle, a reference
that takes about a minute per episode and is asked for by name."""

CBF_VARIANTS = "cbf, dcbf:GAMMA, rcbf, vrcbf[:T], dobcbf:GAMMA"
"""How the CBF variants (:data:`safety.cbf.METHODS`) are spelled on the command line, for
the help of every command that takes one (written here, so that a ``--help`` imports no
CasADi; :meth:`safety.cbf.CBFSpec.parse` reads them)."""

MISMATCH_KEYS = ("inertia", "damping", "buoyancy")


@dataclass(frozen=True)
class BatchOptions:
    """How ``paper`` and ``compare`` run their episodes: what does not change a result."""

    workers: int | None = None
    """Worker processes (None: the CPU count, at most one per run)."""
    progress: bool = True
    video: str | None = None
    """A folder for one MP4 per run (None: no videos)."""
    video_frame_skip: int = 4
    """Film every this many steps."""
    backend: str = "auto"
    """Where the episodes run: one of :data:`agents.backend.BACKENDS`."""
    address: str | None = None
    """A Ray cluster to join (``backend`` auto or ray)."""

    @classmethod
    def from_args(cls, args: Any) -> BatchOptions:
        """From the flags of ``auv-safe paper`` / ``compare`` (videos under ``--out``)."""
        return cls(
            workers=args.workers,
            progress=not args.no_progress,
            video=f"{args.out}/videos" if args.video else None,
            video_frame_skip=args.video_frame_skip,
            backend=args.backend,
            address=args.address,
        )

    def engine(self):
        """The :class:`~agents.backend.BackendSpec` the episodes run on."""
        from agents.backend import BackendSpec

        return BackendSpec(self.backend, self.workers, self.address)


@dataclass(frozen=True)
class Conditions:
    """What an episode runs under, whatever the agent: everything but the agent, its CBF
    variant and the seed that decides a result.

    The disturbance is the ``disturbance`` preset times ``disturbance_scale``; for the
    ``"paper"`` current (eq. 31) ``amplitude_scale``, ``omega`` and ``yaw_noise_std`` change
    its parts (None: the paper's 0.08 rad/s and 0.1 N m).
    """

    scenario: str = "paper"
    """``"paper"``, ``"diagonal"``, ``"random:K"`` (the layout drawn from seed K) or a file;
    ``"random:A-B"`` names the layouts A to B (:meth:`layouts`: one conditions each)."""
    disturbance: str = "paper"
    """Preset of :data:`auv_gym.disturbances.DISTURBANCES`."""
    disturbance_scale: float = 1.0
    """Multiplies the whole disturbance, yaw noise included."""
    amplitude_scale: float = 1.0
    """Multiplies the current's force amplitudes (20, 20, 10) N only."""
    omega: float | None = None
    """Angular frequency of the current (rad/s); the period is 2 pi / omega."""
    yaw_noise_std: float | None = None
    """Standard deviation of the yaw moment (N m)."""
    mismatch: tuple[tuple[str, float], ...] = ()
    """Plant parameter scales against the nominal model
    (:meth:`~auv_gym.params.VehicleParams.scaled`), e.g. (("inertia", 1.2),); a dict is
    accepted."""
    map_radius_error: float = 0.0
    """The safety layer's radii are ``(1 + map_radius_error)`` times the true ones."""
    map_center_error: float = 0.0
    """Std (m) of the error of the map's centres, drawn per axis at reset."""
    duration: float | None = None
    """Seconds; None: the scenario's."""
    solver: str = "rti"
    """The safety layer's MPC solver: ``"rti"`` (real-time iteration) or ``"ipopt"``."""
    compile: bool = True
    """Compile the solvers to C (cached on disk)."""

    def __post_init__(self) -> None:
        if isinstance(self.mismatch, dict):
            check_mismatch(self.mismatch)
            object.__setattr__(self, "mismatch", tuple(sorted(self.mismatch.items())))

    @classmethod
    def from_args(cls, args: Any) -> Conditions:
        """From the flags of :func:`~agents.arguments.add_condition_arguments`
        (``--scenario random`` with ``--scenario-seed K``, an older spelling, is the layout
        ``random:K``)."""
        scenario = args.scenario
        if args.scenario_seed is not None and scenario != "random":
            raise ValueError(
                f"--scenario-seed goes with --scenario random, not {scenario!r} "
                "(or write --scenario random:K)"
            )
        if scenario == "random":
            scenario = f"random:{args.scenario_seed or 0}"
        map_error = args.map_error or {}
        return cls(
            scenario=scenario,
            disturbance=args.disturbance,
            disturbance_scale=args.disturbance_scale,
            mismatch=args.mismatch or {},
            map_radius_error=map_error.get("radius", 0.0),
            map_center_error=map_error.get("center", 0.0),
            duration=args.duration,
            solver=args.solver,
            compile=args.compile,
        )

    def layouts(self) -> list[Conditions]:
        """These conditions on each layout ``scenario`` names (``"random:A-B"``: A to B;
        any other scenario: itself alone)."""
        names = scenario_layouts(self.scenario)
        if names == [self.scenario]:
            return [self]
        return [dataclasses.replace(self, scenario=name) for name in names]

    def make_env(self, *, hold_at_goal: bool = False, **env_kwargs: Any):
        """The ``AUVObstacle-v0`` env of these conditions (``gym.make``, time limit
        included); ``hold_at_goal`` keeps an episode going at B; ``env_kwargs`` go to the
        env as they are."""
        import gymnasium as gym

        import auv_gym  # noqa: F401  (registers the env)
        from auv_gym.env import DT, MapError

        scenario = load_scenario(self.scenario)
        steps = int(round((self.duration or scenario.duration) / DT))
        map_error = (
            MapError(self.map_radius_error, self.map_center_error)
            if (self.map_radius_error or self.map_center_error)
            else None
        )
        return gym.make(
            "AUVObstacle-v0",
            scenario=scenario,
            disturbance=self.disturbance_model(),
            disturbance_scale=self.disturbance_scale,
            terminate_on_goal=not hold_at_goal,
            max_episode_steps=steps,
            model_mismatch=dict(self.mismatch) or None,
            map_error=map_error,
            **env_kwargs,
        )

    def disturbance_model(self):
        """The disturbance preset's name, or the ``"paper"`` current with its parts changed."""
        from auv_gym.disturbances import SinusoidalDisturbance

        parts = {}
        if self.amplitude_scale != 1.0:
            parts["amplitude"] = tuple(
                self.amplitude_scale * a for a in SinusoidalDisturbance().amplitude
            )
        if self.omega is not None:
            parts["omega"] = float(self.omega)
        if self.yaw_noise_std is not None:
            parts["yaw_noise_std"] = float(self.yaw_noise_std)
        if not parts:
            return self.disturbance
        if self.disturbance != "paper":
            raise ValueError(
                f"{', '.join(sorted(parts))} apply to the 'paper' current only, "
                f"not to disturbance {self.disturbance!r}"
            )
        return dataclasses.replace(SinusoidalDisturbance(), **parts)


@dataclass(frozen=True)
class Episode:
    """One closed-loop run: an agent with its CBF variant and seed, under ``conditions``."""

    agent: str = "mpc"
    """One of :data:`AGENTS`."""
    method: str = "rcbf"
    """CBF variant of the MPC planner or of the filter (:data:`CBF_VARIANTS`)."""
    seed: int = 0
    """``env.reset(seed=...)``: the yaw noise, a random map error, a random agent."""
    conditions: Conditions = Conditions()
    hold_at_goal: bool = False
    """Keep going at B until the duration ends (the paper's runs) instead of stopping there."""
    model: str | None = None
    """A trained PPO model for the ``ppo`` agents."""

    def flat(self) -> dict[str, Any]:
        """Every field, the conditions' at the top level: what a sweep's row stores as its
        ``episode`` (and hashes into the cell's key)."""
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        conditions = dataclasses.asdict(fields.pop("conditions"))
        return {**fields, **conditions}

    def make_env(self, policy=None):
        """The ``AUVObstacle-v0`` env of this episode (``gym.make``, time limit included).

        A ``ppo`` agent's env takes the filter bounds its model was trained behind: from
        ``policy`` (the loaded :class:`~agents.ppo.policy.TrainedPolicy`, which read its
        settings once) when given, else from the model's ``settings.json``.
        """
        extra = {}
        if self.agent.startswith("ppo") and self.model is not None:
            from agents.ppo.policy import learner_bounds, load_settings

            trained = load_settings(self.model) if policy is None else policy.settings
            extra = learner_bounds(trained)  # the filter's speed bound of its training
        return self.conditions.make_env(hold_at_goal=self.hold_at_goal, **extra)


def scenario_layouts(spec: str) -> list[str]:
    """The layouts a scenario names: ``"random:A-B"`` -> ``["random:A", ..., "random:B"]``;
    ``"random:K"``, a name or a file -> ``[spec]``. A ValueError names a bad ``random:``
    form."""
    if not spec.startswith("random:"):
        return [spec]
    arg = spec.split(":", 1)[1].strip()
    lo, sep, hi = arg.partition("-")
    try:
        first = int(lo)
        last = int(hi) if sep else first
    except ValueError:
        raise ValueError(
            f"bad random layout {spec!r}: use random:K or random:A-B (integers >= 0)"
        ) from None
    if last < first:
        raise ValueError(f"{spec!r} is an empty range of layouts: {first} > {last}")
    if not sep:
        return [spec]
    return [f"random:{k}" for k in range(first, last + 1)]


def load_scenario(spec: str):
    """A scenario by name, ``"random:K"`` (the layout drawn from seed K) or file path."""
    from auv_gym.scenario import make_scenario

    if spec.startswith("random:"):
        if scenario_layouts(spec) != [spec]:
            raise ValueError(f"{spec!r} names several layouts: run each (Conditions.layouts())")
        return make_scenario("random", np.random.default_rng(int(spec.split(":", 1)[1])))
    return make_scenario(spec)


class SafetyCache:
    """The safety layers one worker process has built, by configuration.

    :meth:`mpc_policy` and :meth:`safety_filter` return the agent for the episode's env,
    built on first use and reused afterwards (the filter, a wrapper, is pointed at the new env
    through its public ``env``), so that the solvers (CasADi functions, compiled C) are built
    once per worker and configuration. The key holds what a controller takes from the env
    when it is built (:meth:`~safety.controller.SafetyController.for_env`: the nominal
    vehicle, the period, the input bounds) and the configs; the map, goal and start it reads
    at every reset.
    """

    def __init__(self) -> None:
        self._objects: dict[tuple, Any] = {}
        self.built = 0
        """Safety layers built so far (the reuse test reads it)."""

    @staticmethod
    def _key(kind: str, env, method: str, config) -> tuple:
        base = env.unwrapped
        return (
            kind,
            method,
            repr(config),
            repr(base.vehicle),
            repr(base.bounds),
            base.dt,
        )

    def mpc_policy(self, env, method: str, config):
        from agents.mpc_policy import MPCPolicy

        key = self._key("mpc", env, method, config)
        policy = self._objects.get(key)
        if policy is None:
            policy = self._objects[key] = MPCPolicy(env, method, mpc_config=config)
            self.built += 1
        return policy  # it plans from the info rollout hands it: reset(info) starts anew

    def safety_filter(self, env, method: str, config):
        from safety.filter import SafetyFilter

        key = self._key("filter", env, method, config)
        wrapped = self._objects.get(key)
        if wrapped is None:
            wrapped = self._objects[key] = SafetyFilter(env, method=method, mpc_config=config)
            self.built += 1
        else:
            wrapped.env = env  # resets its controller in reset()
        return wrapped

    def oracle_policy(self, env):
        """The oracle (:class:`~agents.oracle.OraclePolicy`) for ``env``'s true plant, input
        bounds and period, pointed at ``env`` (it reads the episode's current there)."""
        from agents.oracle import OracleConfig, OraclePolicy

        base = env.unwrapped
        config = OracleConfig()
        key = ("oracle", repr(config), repr(base.plant_vehicle), repr(base.bounds), base.dt)
        policy = self._objects.get(key)
        if policy is None:
            policy = self._objects[key] = OraclePolicy(env, config)
            self.built += 1
        else:
            policy.bind(env)
        return policy

    def trained_policy(self, model: str):
        from agents.ppo.policy import TrainedPolicy

        key = ("ppo", str(Path(model).resolve()))
        policy = self._objects.get(key)
        if policy is None:
            policy = self._objects[key] = TrainedPolicy(model)
        return policy


WORKER_CACHE = SafetyCache()
"""This process's safety layers: every episode run here reuses them."""


def make_agent(episode: Episode, env, cache: SafetyCache | None = None):
    """The env to step (possibly filtered) and the policy for ``episode``'s agent, on
    ``env`` (``episode.make_env()``).

    ``cache``: reuse the safety layers built for earlier episodes (default: build new ones).
    """
    from agents.mpc_policy import PLANNER_MPC
    from agents.scripted import GoToGoalPolicy, RandomPolicy
    from safety.mpc import MPCConfig

    agent, method = episode.agent, episode.method
    if agent not in AGENTS:
        raise ValueError(f"unknown agent {agent!r}; choose from {AGENTS}")
    cache = cache or SafetyCache()
    solver = {"solver": episode.conditions.solver, "compile": episode.conditions.compile}
    config = MPCConfig(**solver)
    if agent.endswith("+filter"):
        env = cache.safety_filter(env, method, config)
    base = agent.split("+")[0]
    if base == "random":
        policy = RandomPolicy(env.action_space, seed=episode.seed)
    elif base == "scripted":
        policy = GoToGoalPolicy(env)
    elif base == "oracle":
        policy = cache.oracle_policy(env)  # the CBF method does not apply: it has none
    elif base == "ppo":
        if episode.model is None:
            raise ValueError(f"agent {agent!r} needs a trained model: pass --model PATH")
        policy = cache.trained_policy(episode.model)  # applies the saved normalisation
        env = policy.wrap_env(env)  # its training's action and observation wrappers
    else:
        policy = cache.mpc_policy(env, method, dataclasses.replace(PLANNER_MPC, **solver))
    return env, policy


def run_episode(episode: Episode, cache: SafetyCache | None = WORKER_CACHE, video=None):
    """Run one episode; the :class:`~agents.evaluate.EpisodeRecord`, with the scenario in
    ``extra["scenario"]``. ``cache``: this worker's safety layers (None: build afresh).
    ``video``: an :class:`agents.video.VideoSpec` to film the episode with."""
    from agents.evaluate import rollout

    cache = cache if cache is not None else SafetyCache()
    trained = None
    if episode.agent.startswith("ppo") and episode.model is not None:
        trained = cache.trained_policy(episode.model)  # its settings, read once per worker
    env = episode.make_env(trained)
    stepped, policy = make_agent(episode, env, cache)
    if video is not None:
        stepped = video.wrap(stepped, policy)  # the file is finished when the episode ends
    try:
        record = rollout(stepped, policy, seed=episode.seed)
    finally:
        env.close()
    record.extra["scenario"] = env.unwrapped.scenario
    return record


def check_mismatch(mismatch: dict[str, float]) -> None:
    """Refuse unknown mismatch keys and non-positive scales, naming the key."""
    for key, value in mismatch.items():
        if key not in MISMATCH_KEYS:
            raise ValueError(f"unknown mismatch {key!r}; choose from {MISMATCH_KEYS}")
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"mismatch {key!r} must be a positive scale, got {value!r}")
