"""Typed configuration: the whole run's, one section per role (trail.sections), validated once at the edge.

Values come from the sections' defaults, then a YAML file, then ``--set section.key=value`` overrides;
:func:`load_config` merges them and validates the result, raising :class:`ConfigError` with a one-line
message that names the bad key and what was expected.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, Field, ValidationError, model_validator

from trail.sections import (
    ActorConfig,
    DiscriminatorConfig,
    EnvConfig,
    EvalConfig,
    LaunchConfig,
    LearnerConfig,
    ReplayConfig,
    RerunConfig,
    Section,
    TrackingConfig,
)
from trail.yamlsize import MAX_VALUES, too_large


class Config(Section):
    """The whole run's configuration, one section per role."""

    env: EnvConfig = Field(default_factory=EnvConfig)
    replay: ReplayConfig = Field(default_factory=ReplayConfig)
    learner: LearnerConfig = Field(default_factory=LearnerConfig)
    discriminator: DiscriminatorConfig = Field(default_factory=DiscriminatorConfig)
    actor: ActorConfig = Field(default_factory=ActorConfig)
    eval: EvalConfig = Field(default_factory=EvalConfig)
    launch: LaunchConfig = Field(default_factory=LaunchConfig)
    rerun: RerunConfig = Field(default_factory=RerunConfig)
    tracking: TrackingConfig = Field(default_factory=TrackingConfig)

    @model_validator(mode="before")
    @classmethod
    def _derived_lengths(cls, data: Any) -> Any:
        """An unset env.episode_length of a gym: task is its registered limit; an unset replay.constraint_frames
        follows env.episode_length (early_frames_for)."""
        if not isinstance(data, dict):
            return data
        replay, env = data.get("replay") or {}, data.get("env") or {}
        if isinstance(env, dict) and env.get("episode_length") is None and isinstance(env.get("task"), str):
            from trail.tasks.gym_env import registered_length

            registered = registered_length(env["task"])
            if registered is not None:
                env = {**env, "episode_length": registered}
                data = {**data, "env": env}
        if not isinstance(replay, dict) or replay.get("constraint_frames") is not None:
            return data
        # env may be anything here (a mistyped section): EnvConfig's own validation refuses what is not a mapping
        length = (
            env.episode_length
            if isinstance(env, EnvConfig)
            else env.get("episode_length")
            if isinstance(env, dict)
            else None
        )
        if not isinstance(length, int) or isinstance(length, bool) or length <= 0:
            length = EnvConfig.model_fields["episode_length"].default  # a bad length is refused by EnvConfig
        return {**data, "replay": {**replay, "constraint_frames": early_frames_for(length)}}

    @model_validator(mode="after")
    def _batch_split(self) -> Config:
        from trail.tasks.gym_env import is_user_task

        if is_user_task(self.env.task):
            if self.replay.demos is None:
                raise ValueError(f"replay.demos = null with env.task {self.env.task!r}: TRAIL has no scripted expert"
                                 " for a user's env: expected a Minari dataset id or directory")  # fmt: skip
            source = self.replay.constraint_source
            if self.learner.method == "trail" and source != "early" and self.env.expert is None:
                raise ValueError(f"replay.constraint_source = {source} with a user's env: expected env.expert, the "
                                 "task spec of the demonstrator's setting the random actions also run in")  # fmt: skip
        frames, length = self.replay.constraint_frames, self.env.episode_length
        trail_early = self.learner.method == "trail" and self.replay.constraint_source == "early"
        if trail_early and frames >= length:
            raise ValueError(
                f"replay.constraint_frames = {frames}: expected fewer than env.episode_length = {length} frames"
                " (the first K frames of every episode are the constraining sets)"
            )
        if self.discriminator.additive and self.env.observation != "features":
            raise ValueError(
                f"discriminator.additive = true with env.observation = {self.env.observation!r}: an additive D sums"
                " one MLP per feature key and takes no camera; expected env.observation = features"
            )
        if trail_early and self.replay.discriminator_rows == "prioritized":
            raise ValueError(
                "replay.discriminator_rows = prioritized with TRAIL's early-frame constraining sets: D's ordinary rows"
                " would hold the constraining frames too (the paper scores those by the constraint term alone);"
                " expected uniform"
            )
        demos = demo_rows(self)
        if demos < 1:
            raise ValueError(
                f"replay.demo_fraction = {self.replay.demo_fraction}: expected a value that gives at least one"
                f" demonstration in a batch of {self.learner.batch_size}"
            )
        if self.learner.method != "bc" and demos >= self.learner.batch_size:
            raise ValueError(
                f"replay.demo_fraction = {self.replay.demo_fraction}: expected a value that leaves agent"
                f" transitions in a batch of {self.learner.batch_size} for method {self.learner.method}"
            )
        return self


def early_frames_for(episode_length: int) -> int:
    """K, the early frames per episode in TRAIL's constraining sets: 5% of the episode, at least 1."""
    return max(1, episode_length // 20)


class ConfigError(ValueError):
    """A bad config file or override; the message is one line naming the key and the expectation."""


def demo_rows(config: Config) -> int:
    """How many rows of each learner batch come from the demonstration table."""
    return round(config.learner.batch_size * config.replay.demo_fraction)


def reward_range(config: Config) -> tuple[float, float]:
    """The per-step rewards whose discounted sums, at any horizon, stay within [v_min, v_max]."""
    scale = 1.0 - config.learner.discount
    return config.learner.v_min * scale, config.learner.v_max * scale


def demos_look_different(config: Config) -> bool:
    """Whether demonstrations are recorded with task options the actors' env does not have (another body
    colour, say): then the reliance probe replays them in the agent's env."""
    return {**config.env.variant, **config.replay.demo_variant} != config.env.variant


def uses_discriminator(config: Config) -> bool:
    """Whether the configured method trains a discriminator (GAIL-family rewards)."""
    return config.learner.method in ("trail", "gail")


def constraint_set_size(config: Config) -> int:
    """Frames per constraining set a learner batch needs: only TRAIL scores the discriminator on them."""
    return config.replay.constraint_batch_size if config.learner.method == "trail" else 0


def load_config(path: str | Path | None = None, overrides: list[str] | tuple[str, ...] = ()) -> Config:
    """Defaults, then the YAML file at ``path``, then ``section.key=value`` overrides, validated."""
    data: dict[str, Any] = {}
    if path is not None:
        data = _read_yaml(Path(path))
    for override in overrides:
        key, value = _parse_override(override)
        _set_dotted(data, key, value)
    return validate_config(data)


def validate_config(data: dict[str, Any]) -> Config:
    """Build a :class:`Config` from nested plain data, turning the first problem into a ConfigError."""
    try:
        return Config.model_validate(data)
    except ValidationError as error:
        raise ConfigError(_describe(error)) from None


def config_to_yaml(config: Config) -> str:
    """The fully resolved config as YAML (tuples as lists, so it loads back)."""
    return yaml.safe_dump(config.model_dump(mode="json"), sort_keys=False)


def _read_yaml(path: Path, seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """A config file's sections, on top of the file its top-level ``base:`` names (relative to it), if any."""
    if not path.is_file():
        what = "is a directory" if path.is_dir() else "does not exist"
        raise ConfigError(f"config file {str(path)!r} {what}: expected a YAML file")
    try:
        data = yaml.safe_load(path.read_bytes())  # bytes: PyYAML reads the encoding and refuses what is not text
    except OSError as error:
        raise ConfigError(f"config file {str(path)!r} cannot be read: {error.strerror}") from None
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"config file {str(path)!r} is not valid YAML{where}") from None
    except RecursionError:
        raise ConfigError(f"config file {str(path)!r} nests too deeply: expected a mapping of sections") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"config file {str(path)!r}: expected a mapping of sections, got {type(data).__name__}")
    if too_large(data):
        raise ConfigError(f"config file {str(path)!r} expands to more than {MAX_VALUES:,} values (YAML aliases): "
                          "expected a mapping of sections")  # fmt: skip
    base = data.pop("base", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ConfigError(f"config file {str(path)!r}: base = {base!r}: expected the path of a YAML file")
    base_path = (path.parent / base).resolve()
    if base_path in seen:
        raise ConfigError(f"config file {str(path)!r}: base {base!r} includes itself")
    return _merge(_read_yaml(base_path, (*seen, path.resolve())), data)


def _merge(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    for key, value in top.items():
        both = isinstance(value, dict) and isinstance(merged.get(key), dict)
        merged[key] = _merge(merged[key], value) if both else value
    return merged


def _parse_override(override: str) -> tuple[str, Any]:
    key, sep, text = override.partition("=")
    if not sep or not key or any(not part for part in key.split(".")):
        raise ConfigError(f"override {override!r}: expected section.key=value")
    try:
        value = yaml.safe_load(text) if text else ""
    except yaml.YAMLError:
        value = text
    return key, value


def _set_dotted(data: dict[str, Any], key: str, value: Any) -> None:
    *parents, leaf = key.split(".")
    node = data
    for depth, part in enumerate(parents):
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"override {key!r}: {'.'.join(parents[: depth + 1])} is not a section")
        node = child
    node[leaf] = value


def _describe(error: ValidationError) -> str:
    first = error.errors()[0]
    key = ".".join(str(part) for part in first["loc"])
    if first["type"] == "extra_forbidden":
        section = _model_at(first["loc"][:-1])
        known = ", ".join(section.model_fields) if section is not None else "?"
        return f"unknown config key {key!r}: expected one of {known}"
    message = first["msg"]
    if first["type"] == "value_error":
        # Our own validators already name the key and the expectation.
        return message.removeprefix("Value error, ")
    given = first.get("input")
    shown = "" if isinstance(given, dict) else f" = {given!r}"
    expected = message.removeprefix("Input should be ")
    if expected.startswith(("greater", "less")):
        expected = f"a value {expected}"
    return f"config key {key!r}{shown}: expected {expected[0].lower()}{expected[1:]}"


def _model_at(loc: tuple[Any, ...]) -> type[BaseModel] | None:
    model: type[BaseModel] = Config
    for part in loc:
        field = model.model_fields.get(str(part))
        annotation = field.annotation if field is not None else None
        if not (isinstance(annotation, type) and issubclass(annotation, BaseModel)):
            return None
        model = annotation
    return model
