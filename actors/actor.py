"""The actor: steps its envs with the latest policy plus exploration noise and writes chunks to the replay.

It sees only the three backend interfaces: envs (from the env factory), a `ReplayClient` and a
`ParameterSource`. One actor steps `actor.envs_per_actor` envs together: per step one batched policy forward
for all their observations and, with AES, one batched discriminator forward for all their next observations.
Each env keeps its own episode (and episode id), AES state, noise stream and chunks. Parameters are fetched
every `param_sync_period` env steps; with a discriminator in the bundle, actor early stopping (AES) ends
episodes by D(s). Policy and discriminator run on the CPU.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from trail.actors.early_stopping import EarlyStopping, NoEarlyStopping, early_stopping
from trail.agent.networks import Discriminator, actor_critic_from_config, discriminator_from_config
from trail.config import Config, uses_discriminator
from trail.params import ParameterSource, ParamsBundle
from trail.replay.sampler import ReplayError
from trail.replay.storage import Chunk

EPISODE_ID_STRIDE = 1 << 32  # episode ids are actor_id * stride + episode_offset + the actor's episode counter
# Episode ids one start of an actor may use (over all its envs): a launcher gives start s the offset
# s * EPISODES_PER_START. An actor that has used them all returns from `run`, to be started again.
EPISODES_PER_START = 1 << 20


def env_seeds(seed: int, count: int) -> list[int]:
    """The seeds of an actor's `count` envs: env 0 keeps the actor's `seed` (so one env acts as it always did),
    env j > 0 gets child j of `seed`'s SeedSequence. Each env's seed makes it and its noise Generator."""
    children = (np.random.SeedSequence(seed, spawn_key=(j,)).generate_state(1)[0] for j in range(1, count))
    return [seed, *(int(child) for child in children)]


class ActingNetworks:
    """The parts of the learner's networks an actor needs, loaded from parameter bundles."""

    def __init__(self, config: Config, observation_space: gym.spaces.Dict, action_space: gym.spaces.Box):
        self.networks = actor_critic_from_config(config, observation_space, action_space).requires_grad_(False)
        self.discriminator: Discriminator | None = None
        if uses_discriminator(config):
            self.discriminator = discriminator_from_config(config, observation_space).requires_grad_(False)
        self.version = self.learner_step = 0

    def load(self, bundle: ParamsBundle) -> None:
        self.networks.encoder.load_state_dict(bundle["encoder"])
        self.networks.policy.load_state_dict(bundle["policy"])
        if self.discriminator is not None and bundle.get("discriminator") is not None:
            self.discriminator.load_state_dict(bundle["discriminator"])
        self.version = int(bundle["version"])
        self.learner_step = int(bundle.get("learner_step", 0))

    def bundle(self, version: int = 0) -> ParamsBundle:
        """These networks as a parameter bundle: the template a `SharedParameters` segment is laid out from."""
        discriminator = self.discriminator
        return {
            "version": version,
            "learner_step": 0,
            "encoder": self.networks.encoder.state_dict(),
            "policy": self.networks.policy.state_dict(),
            "discriminator": None if discriminator is None else discriminator.state_dict(),
        }

    @staticmethod
    def _batch(observations: Sequence[dict[str, np.ndarray]]) -> dict[str, torch.Tensor]:
        return {key: torch.from_numpy(np.stack([o[key] for o in observations])) for key in observations[0]}

    @torch.inference_mode()
    def act_batch(self, observations: Sequence[dict[str, np.ndarray]]) -> np.ndarray:
        """The deterministic actions [k, A] for k observations, in one forward."""
        return self.networks.act(self._batch(observations)).numpy()

    @torch.inference_mode()
    def score_batch(self, observations: Sequence[dict[str, np.ndarray]]) -> np.ndarray:
        """D(s) in (0, 1) for k frames [k], in one forward."""
        if self.discriminator is None:
            raise ValueError("this method has no discriminator to score frames with")
        return torch.sigmoid(self.discriminator(self._batch(observations))).numpy()

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        return self.act_batch([observation])[0]

    def score(self, observation: dict[str, np.ndarray]) -> float:
        """D(s) in (0, 1) for the current frame."""
        return float(self.score_batch([observation])[0])


@dataclasses.dataclass
class ActorStats:
    """What an actor reports (the actor rows of metrics.jsonl); counts are over all its envs."""

    actor_id: int
    actor_steps: int = 0
    episodes: int = 0
    early_stops: int = 0
    # The step at which each episode that AES ended since the previous row stopped (the stop-step distribution).
    stop_steps: list[int] = dataclasses.field(default_factory=list)
    last_return: float = 0.0
    last_success: float = 0.0  # the last finished episode's return / episode length
    param_version: int = 0
    learner_step: int = 0  # the learner step that produced the parameters acting now
    version_lag: int = 0

    def row(self) -> dict[str, Any]:
        return {"time": time.time(), "role": "actor", **dataclasses.asdict(self)}


@dataclasses.dataclass
class EnvSlot:
    """One env of an actor, its own noise Generator and AES state, and its open episode (`episode` None: none)."""

    env: gym.Env
    rng: np.random.Generator
    stopping: EarlyStopping
    episode: int | None = None
    frames: list[dict[str, np.ndarray]] = dataclasses.field(default_factory=list)  # the chunk so far (+1 frame)
    actions: list[np.ndarray] = dataclasses.field(default_factory=list)
    rewards: list[float] = dataclasses.field(default_factory=list)
    versions: list[int] = dataclasses.field(default_factory=list)
    first_step: int = 0  # episode step of the chunk's first frame
    total: float = 0.0
    length: int = 0


class Actor:
    """One actor process's loop over its envs; `run` returns after `steps` env steps (over all envs) or when
    `should_stop()` says so, every episode then closed."""

    def __init__(
        self,
        config: Config,
        actor_id: int,
        env: gym.Env | Sequence[gym.Env],
        replay: Any,  # ReplayClient
        params: ParameterSource,
        seed: int,
        *,
        episode_offset: int = 0,
        report: Callable[[dict[str, Any]], None] | None = None,
        beat: Callable[[], None] = lambda: None,
    ):
        """`env`: one env or the actor's envs (env j's noise stream is seeded by `env_seeds(seed, E)[j]`);
        `episode_offset` keeps episode ids unique across restarts (this start uses the `EPISODES_PER_START`
        ids from it); `report` gets a stats row every `launch.actor_log_seconds` (checked after every step:
        with many envs the first episode ends long after a row is due) and when `run` returns; `beat` is
        called on every step and every wait (a `Heartbeat`'s)."""
        envs = [env] if isinstance(env, gym.Env) else list(env)
        if not envs:
            raise ValueError(f"actor {actor_id}: no envs to step")
        self.config, self.actor_id, self.envs, self.replay, self.params = config, actor_id, envs, replay, params
        if not 0 <= episode_offset < EPISODE_ID_STRIDE:
            raise ValueError(f"episode_offset = {episode_offset}: expected 0 <= offset < {EPISODE_ID_STRIDE}")
        self.episode_offset, self.report, self.beat = episode_offset, report, beat
        self._reported = time.monotonic()
        self.networks = ActingNetworks(config, envs[0].observation_space, envs[0].action_space)
        self.seed = seed
        self.stats = ActorStats(actor_id)
        aes = self.networks.discriminator is not None  # AES needs D(s): methods without one run full episodes
        self.slots = [
            EnvSlot(env, np.random.default_rng(env_seed), early_stopping(config.actor) if aes else NoEarlyStopping())
            for env, env_seed in zip(envs, env_seeds(seed, len(envs)), strict=True)
        ]
        self.episodes_begun = 0  # episode ids handed out so far (this start)
        self.ids_exhausted = False  # `run` ended because this start's episode ids are used up
        self._steps_since_sync = 0
        self._should_stop: Callable[[], bool] | None = None

    def sync(self, wait: bool = False, timeout: float = 60.0) -> bool:
        """Load a newer bundle if the source has one (waiting for the first one when `wait`)."""
        deadline = time.monotonic() + timeout
        while True:
            bundle = self.params.fetch(newer_than=self.networks.version)
            if bundle is not None:
                self.networks.load(bundle)
                self.stats.param_version = self.networks.version
                self.stats.learner_step = self.networks.learner_step
            stopping = self._should_stop is not None and self._should_stop()
            if bundle is not None or not wait or self.networks.version > 0 or stopping:
                break
            if time.monotonic() > deadline:
                raise TimeoutError(f"actor {self.actor_id}: no parameters published within {timeout:.0f} s")
            self.beat()
            time.sleep(0.01)
        self.stats.version_lag = max(0, self.params.version() - self.networks.version)
        self._steps_since_sync = 0
        return bundle is not None

    def run(self, steps: int | None = None, should_stop: Callable[[], bool] | None = None) -> ActorStats:
        self._should_stop = should_stop
        if self.networks.version == 0:
            self.sync(wait=True)
        target = None if steps is None else self.stats.actor_steps + steps
        stopped = bool(should_stop and should_stop())
        while not stopped and (target is None or self.stats.actor_steps < target) and not self.ids_exhausted:
            stopped = self._step(target)
            if self.report is not None and time.monotonic() - self._reported >= self.config.launch.actor_log_seconds:
                self._reported = time.monotonic()
                self._report()
        if self.report is not None:
            self._report()
        return self.stats

    def _report(self) -> None:
        assert self.report is not None
        self.report(self.stats.row())
        self.stats.stop_steps = []

    def _begin(self, slot: EnvSlot) -> None:
        observation, _ = slot.env.reset(seed=int(slot.rng.integers(2**31)))
        slot.episode = self.actor_id * EPISODE_ID_STRIDE + self.episode_offset + self.episodes_begun
        self.episodes_begun += 1
        slot.stopping.reset()
        slot.frames, slot.actions, slot.rewards, slot.versions = [observation], [], [], []
        slot.first_step, slot.total, slot.length = 0, 0.0, 0

    def _step(self, target: int | None) -> bool:
        """One step of the first k = min(E, steps left) envs, one batched forward each for acting and AES;
        returns whether `should_stop` said so (then every episode is closed).

        An env whose episode is closed starts a new one first. With a step budget, an env that will not step
        in the next call (j >= steps left after this one) closes its episode now, so none stays open."""
        cfg, should_stop = self.config.actor, self._should_stop
        left = None if target is None else target - self.stats.actor_steps
        slots = self.slots if left is None else self.slots[:left]
        fresh = sum(slot.episode is None for slot in slots)
        if self.episodes_begun + fresh > EPISODES_PER_START:
            self.ids_exhausted = True  # open episodes stay unfinished, as after any restart
            return False
        self.beat()
        for slot in slots:
            if slot.episode is None:
                self._begin(slot)
        actions = self.networks.act_batch([slot.frames[-1] for slot in slots])
        version, outcomes = self.networks.version, []
        for slot, action in zip(slots, actions, strict=True):
            if cfg.noise_sigma > 0:
                action = action + slot.rng.normal(0.0, cfg.noise_sigma, action.shape)
            action = np.clip(action, -1.0, 1.0).astype(np.float32)
            observation, reward, terminated, truncated, _ = slot.env.step(action)
            slot.frames.append(observation)
            slot.actions.append(action)
            slot.rewards.append(reward)
            slot.versions.append(version)
            slot.total, slot.length = slot.total + float(reward), slot.length + 1
            outcomes.append((bool(terminated), bool(terminated or truncated)))
        self.stats.actor_steps += len(slots)
        self._steps_since_sync += len(slots)
        aes = any(not isinstance(slot.stopping, NoEarlyStopping) for slot in slots)
        scores = self.networks.score_batch([slot.frames[-1] for slot in slots]) if aes else None
        stop = bool(should_stop and should_stop())
        for j, (slot, (terminated, ended_by_env)) in enumerate(zip(slots, outcomes, strict=True)):
            stopped = scores is not None and slot.stopping.step(float(scores[j]))
            out_of_budget = stop or (left is not None and j >= left - len(slots))
            done = ended_by_env or stopped or out_of_budget
            if stopped and not ended_by_env:
                self.stats.early_stops += 1
                self.stats.stop_steps.append(slot.length)
            if done or len(slot.actions) == cfg.chunk_size:
                self._write(slot, final=done, terminated=terminated)
            if done:
                self.stats.episodes += 1
                self.stats.last_return = slot.total
                self.stats.last_success = slot.total / max(slot.length, 1)
                slot.episode, slot.frames = None, []
        if self._steps_since_sync >= cfg.param_sync_period:
            self.sync()
        return stop

    def _write(self, slot: EnvSlot, *, final: bool, terminated: bool) -> None:
        frames = slot.frames
        kept = frames if final else frames[:-1]  # a continuing chunk leaves its last frame to the next one
        observations = {key: np.stack([frame[key] for frame in kept]) for key in kept[0]}
        assert slot.episode is not None
        chunk = Chunk(
            observations, np.stack(slot.actions), np.asarray(slot.rewards, np.float32), episode=slot.episode,
            first_step=slot.first_step, actor=self.actor_id, versions=np.asarray(slot.versions, np.int64),
            final=final, terminated=terminated,
        )  # fmt: skip
        slot.first_step += len(slot.actions)
        slot.frames, slot.actions, slot.rewards, slot.versions = [frames[-1]], [], [], []
        while True:  # rate-limited: wait for the learner, but give up (dropping the chunk) when told to stop
            try:
                self.replay.insert(chunk, timeout=0.5)
                return
            except ReplayError:
                if self._should_stop is not None and self._should_stop():
                    return
                self.beat()


def heartbeat_file(log_dir: str | Path, actor_id: int) -> Path:
    """The file whose mtime is actor `actor_id`'s heartbeat (``logs/actor-<id>.alive``)."""
    from trail.launch.lifeline import alive_file

    return alive_file(log_dir, f"actor-{actor_id}")


def actor_process(config: Config, actor_id: int, replay_handle: Any, params_handle: Any, steps: int | None,
                  seed: int, results: Any = None, stop: Any = None, run_dir: str | None = None,
                  episode_offset: int = 0) -> None:  # fmt: skip
    """Process entry point for the local and Ray backends: attach to the shared replay and parameters, make
    `actor.envs_per_actor` envs (env j seeded by `env_seeds(seed, E)[j]`), then run.

    Runs `steps` env steps over all envs (None: until `stop`, a multiprocessing Event, is set, or this start's
    episode ids are used up); puts its final stats row on `results`. With `run_dir` it logs to
    ``logs/actor-<id>.log``, appends its rows to metrics.jsonl and leaves Ctrl-C to the launcher (which sets
    `stop`).
    """
    from trail.envs import env_from_config
    from trail.launch.lifeline import Heartbeat, become_role
    from trail.launch.rundir import RunDir
    from trail.telemetry.metrics import MetricsWriter

    torch.set_num_threads(1)  # one core per actor; the learner gets the rest
    writer, log, beat = None, None, None
    seeds = env_seeds(seed, config.actor.envs_per_actor)
    if run_dir is not None:
        from trail.telemetry.proclog import record_failure, setup_process_logging

        become_role()
        run = RunDir(run_dir)
        beat = Heartbeat(heartbeat_file(run.logs, actor_id)).beat
        log = setup_process_logging(run.logs, f"actor-{actor_id}")
        writer = MetricsWriter(run.metrics_file)
        log.info("starting: %d env(s), seeds %s, episode ids from %d", len(seeds), seeds,
                 actor_id * EPISODE_ID_STRIDE + episode_offset)  # fmt: skip
    replay, params = replay_handle.connect(), params_handle.connect()  # local or Ray: the handle knows
    envs: list[gym.Env] = []
    try:
        for env_seed in seeds:
            envs.append(env_from_config(config.env, seed=env_seed))
            if beat is not None:
                beat()  # starting (each env's renderer, the networks) takes seconds on a loaded machine
        actor = Actor(config, actor_id, envs, replay, params, seed, episode_offset=episode_offset,
                      report=writer.write if writer else None, beat=beat or (lambda: None))  # fmt: skip
        stats = actor.run(steps, stop.is_set if stop else None)
        if results is not None:
            results.put(stats.row())
        if log is not None:
            log.info("stopped after %d env steps, %d episodes", stats.actor_steps, stats.episodes)
            if actor.ids_exhausted:
                log.info("this start's %d episode ids are used up: ending, to be started with a fresh range",
                         EPISODES_PER_START)  # fmt: skip
    except Exception as error:
        if log is not None:
            log.exception("actor failed")
            record_failure(run.logs, f"actor-{actor_id}", error)
        raise
    finally:
        for env in envs:
            env.close()
        replay.close()
        params.close()
        if writer is not None:
            writer.close()
