"""The actor: steps its own env with the latest policy plus exploration noise and writes chunks to the replay.

It sees only the three backend interfaces: an env (from the env factory), a `ReplayClient` and a
`ParameterSource`. Parameters are fetched every `param_sync_period` env steps; with a discriminator in
the bundle, actor early stopping (AES) ends episodes by D(s). Policy and discriminator run on the CPU.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from trail.actors.early_stopping import NoEarlyStopping, early_stopping
from trail.config import Config, uses_discriminator
from trail.networks import Discriminator, actor_critic_from_config, discriminator_from_config
from trail.params import ParameterSource, ParamsBundle
from trail.replay.sampler import ReplayError
from trail.replay.storage import Chunk

EPISODE_ID_STRIDE = 1 << 32  # episode ids are actor_id * stride + the actor's episode counter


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
    def _batch(observation: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        return {key: torch.from_numpy(np.asarray(value))[None] for key, value in observation.items()}

    @torch.no_grad()
    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        return self.networks.act(self._batch(observation))[0].numpy()

    @torch.no_grad()
    def score(self, observation: dict[str, np.ndarray]) -> float:
        """D(s) in (0, 1) for the current frame."""
        if self.discriminator is None:
            raise ValueError("this method has no discriminator to score frames with")
        return float(torch.sigmoid(self.discriminator(self._batch(observation)))[0])


@dataclasses.dataclass
class ActorStats:
    """What an actor reports (the actor rows of metrics.jsonl)."""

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


class Actor:
    """One actor process's loop; `run` returns after `steps` env steps or when `should_stop()` says so."""

    def __init__(
        self,
        config: Config,
        actor_id: int,
        env: gym.Env,
        replay: Any,  # ReplayClient
        params: ParameterSource,
        seed: int,
        *,
        episode_offset: int = 0,
        report: Callable[[dict[str, Any]], None] | None = None,
        beat: Callable[[], None] = lambda: None,
    ):
        """`episode_offset` keeps episode ids unique across restarts; `report` gets a stats row after an
        episode at most every `launch.actor_log_seconds`, and when `run` returns; `beat` is called on every
        step and every wait (a `Heartbeat`'s)."""
        self.config, self.actor_id, self.env, self.replay, self.params = config, actor_id, env, replay, params
        if not 0 <= episode_offset < EPISODE_ID_STRIDE:
            raise ValueError(f"episode_offset = {episode_offset}: expected 0 <= offset < {EPISODE_ID_STRIDE}")
        self.episode_offset, self.report, self.beat = episode_offset, report, beat
        self._reported = time.monotonic()
        self.networks = ActingNetworks(config, env.observation_space, env.action_space)
        self.rng = np.random.default_rng(seed)
        self.seed = seed
        self.stats = ActorStats(actor_id)
        self.stopping = early_stopping(config.actor)
        if self.networks.discriminator is None:
            self.stopping = NoEarlyStopping()  # AES needs D(s): methods without a discriminator run full episodes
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
        while (target is None or self.stats.actor_steps < target) and not (should_stop and should_stop()):
            self._episode(target, should_stop)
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

    def _episode(self, target: int | None, should_stop: Callable[[], bool] | None) -> None:
        cfg = self.config.actor
        episode = self.actor_id * EPISODE_ID_STRIDE + self.episode_offset + self.stats.episodes
        observation, _ = self.env.reset(seed=int(self.rng.integers(2**31)))
        self.stopping.reset()
        frames, actions, rewards, versions = [observation], [], [], []
        first_step, total, length = 0, 0.0, 0
        done = terminated = False
        while not done:
            self.beat()
            action = self.networks.act(observation)
            if cfg.noise_sigma > 0:
                action = action + self.rng.normal(0.0, cfg.noise_sigma, action.shape)
            action = np.clip(action, -1.0, 1.0).astype(np.float32)
            observation, reward, terminated, truncated, _ = self.env.step(action)
            frames.append(observation)
            actions.append(action)
            rewards.append(reward)
            versions.append(self.networks.version)
            total, length = total + float(reward), length + 1
            self.stats.actor_steps += 1
            self._steps_since_sync += 1
            stopped = not isinstance(self.stopping, NoEarlyStopping) and self.stopping.step(
                self.networks.score(observation)
            )
            out_of_budget = (target is not None and self.stats.actor_steps >= target) or bool(
                should_stop and should_stop()
            )
            done = terminated or truncated or stopped or out_of_budget
            if stopped and not (terminated or truncated):
                self.stats.early_stops += 1
                self.stats.stop_steps.append(length)
            if done or len(actions) == cfg.chunk_size:
                self._write(episode, first_step, frames, actions, rewards, versions, final=done, terminated=terminated)
                first_step += len(actions)
                frames, actions, rewards, versions = [frames[-1]], [], [], []
            if self._steps_since_sync >= cfg.param_sync_period:
                self.sync()
        self.stats.episodes += 1
        self.stats.last_return = total
        self.stats.last_success = total / max(length, 1)

    def _write(self, episode, first_step, frames, actions, rewards, versions, *, final: bool, terminated: bool) -> None:
        kept = frames if final else frames[:-1]  # a continuing chunk leaves its last frame to the next one
        observations = {key: np.stack([frame[key] for frame in kept]) for key in kept[0]}
        chunk = Chunk(
            observations, np.stack(actions), np.asarray(rewards, np.float32), episode=episode,
            first_step=first_step, actor=self.actor_id, versions=np.asarray(versions, np.int64), final=final,
            terminated=terminated,
        )  # fmt: skip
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
    return Path(log_dir) / f"actor-{actor_id}.alive"


def actor_process(config: Config, actor_id: int, replay_handle: Any, params_handle: Any, steps: int | None,
                  seed: int, results: Any = None, stop: Any = None, run_dir: str | None = None,
                  episode_offset: int = 0) -> None:  # fmt: skip
    """Process entry point for the local backend: attach to the shared replay and parameters, then run.

    Runs `steps` env steps (None: until `stop`, a multiprocessing Event, is set); puts its final stats row on
    `results`. With `run_dir` it logs to ``logs/actor-<id>.log``, appends its rows to metrics.jsonl and leaves
    Ctrl-C to the launcher (which sets `stop`).
    """
    from trail.lifeline import Heartbeat, become_role
    from trail.metrics import MetricsWriter
    from trail.rundir import RunDir
    from trail.tasks.factory import env_from_config

    torch.set_num_threads(1)  # one core per actor; the learner gets the rest
    writer, log, beat = None, None, None
    if run_dir is not None:
        from trail.proclog import record_failure, setup_process_logging

        become_role()
        run = RunDir(run_dir)
        beat = Heartbeat(heartbeat_file(run.logs, actor_id)).beat
        log = setup_process_logging(run.logs, f"actor-{actor_id}")
        writer = MetricsWriter(run.metrics_file)
        log.info("starting: seed %d, episode ids from %d", seed, actor_id * EPISODE_ID_STRIDE + episode_offset)
    replay, params = replay_handle.connect(), params_handle.connect()  # local or Ray: the handle knows
    env = env_from_config(config.env, seed=seed)
    if beat is not None:
        beat()  # starting (the env's renderer, the networks) takes seconds on a loaded machine
    try:
        actor = Actor(config, actor_id, env, replay, params, seed, episode_offset=episode_offset,
                      report=writer.write if writer else None, beat=beat or (lambda: None))  # fmt: skip
        stats = actor.run(steps, stop.is_set if stop else None)
        if results is not None:
            results.put(stats.row())
        if log is not None:
            log.info("stopped after %d env steps, %d episodes", stats.actor_steps, stats.episodes)
    except Exception as error:
        if log is not None:
            log.exception("actor failed")
            record_failure(run.logs, f"actor-{actor_id}", error)
        raise
    finally:
        env.close()
        replay.close()
        params.close()
        if writer is not None:
            writer.close()
