"""An experiment matrix: tasks x methods x seeds under one budget, from command-line flags or a YAML spec.

A method is a launch config (``configs/<name>.yaml``) plus overrides, so an ablation is a method of its
own (``trail_k1: {config: trail.yaml, set: [replay.constraint_frames=1]}``). Each cell is one
``trail-launch`` run in ``DIR/<task>/<method>/seed<k>/``.
"""

from __future__ import annotations

import dataclasses
import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

import trail
from trail.yamlsize import MAX_VALUES, too_large

_UNITS = {"s": 1.0, "m": 60.0, "h": 3600.0, "d": 86400.0}
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_SPEC_KEYS = ("name", "description", "tasks", "methods", "seeds", "budget", "set", "parallel", "backend")
# With a learner-step budget only, runs still need a wall limit: one that never binds.
UNLIMITED_WALL_SECONDS = 365 * 86400.0
REPO_CONFIGS = Path(trail.__file__).resolve().parent.parent / "configs"  # the configs/ beside the package
MAX_SEEDS = 1000  # a count past this is a typo, and its tuple of seeds would fill memory


class SpecError(ValueError):
    """A bad matrix spec or flag; the message is one line naming the value and what was expected."""


@dataclasses.dataclass(frozen=True)
class Budget:
    """What ends each run: wall seconds (over all its resumes), learner steps, or both (whichever first)."""

    wall_seconds: float | None = None
    learner_steps: int | None = None

    def __str__(self) -> str:
        parts = [f"{self.learner_steps} learner steps"] if self.learner_steps else []
        if self.wall_seconds:
            parts.append(f"{self.wall_seconds:g} s")
        return " or ".join(parts)

    def text(self) -> str:
        """The budget as `parse_budget` reads it back: `20000steps,600s`."""
        steps = [f"{self.learner_steps}steps"] if self.learner_steps else []
        return ",".join(steps + ([f"{self.wall_seconds:g}s"] if self.wall_seconds else []))


def parse_budget(text: str | int | float) -> Budget:
    """`2h`, `30m`, `1h30m`, `600s` or `600` (seconds), `20000steps`, or `20000steps,30m` (both)."""
    wall: float | None = None
    steps: int | None = None
    for part in str(text).replace(" ", "").lower().split(","):
        if match := re.fullmatch(r"(\d+)steps?", part):
            steps = int(match.group(1))
        elif re.fullmatch(r"\d+(\.\d+)?", part):
            wall = float(part)
        elif part and re.fullmatch(r"(\d+(\.\d+)?[smhd])+", part):
            wall = sum(float(n) * _UNITS[u] for n, u in re.findall(r"(\d+(?:\.\d+)?)([smhd])", part))
        else:
            raise SpecError(f"budget {text!r}: expected a duration like 2h, 30m, 1h30m, 600s or N steps (20000steps)")
    if not wall and not steps:
        raise SpecError(f"budget {text!r}: expected a positive duration or number of steps")
    return Budget(wall or None, steps or None)


@dataclasses.dataclass(frozen=True)
class MethodSpec:
    """One column of the matrix: a launch config, the overrides that make this variant of it, and its own
    budget and seeds where they differ from the matrix's (a control run longer, or a reference on one seed)."""

    name: str
    config: Path
    overrides: tuple[str, ...] = ()
    budget: Budget | None = None
    seeds: tuple[int, ...] | None = None


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One cell: where it runs and everything `trail-launch` is given (beyond budget and demos)."""

    task: str
    method: MethodSpec
    seed: int
    path: Path

    @property
    def label(self) -> str:
        return f"{self.task} {self.method.name} seed{self.seed}"


@dataclasses.dataclass(frozen=True)
class ExperimentSpec:
    tasks: tuple[str, ...]
    methods: tuple[MethodSpec, ...]
    seeds: tuple[int, ...]
    budget: Budget
    overrides: tuple[str, ...] = ()  # for every run, after the method's config and before its own overrides
    parallel: int = 1
    backend: str = "local"
    description: str = ""
    name: str = ""  # names its archive, results/<name>/ (a spec file's stem by default)

    def runs(self, out: Path) -> list[RunSpec]:
        """Every cell, task-major, then method, then seed: the order runs start in."""
        return [RunSpec(task, method, seed, out / task / method.name / f"seed{seed}")
                for task in self.tasks for method in self.methods for seed in self.seeds_of(method)]  # fmt: skip

    def seeds_of(self, method: MethodSpec) -> tuple[int, ...]:
        """The seeds a method runs: its own, or the matrix's."""
        return method.seeds if method.seeds is not None else self.seeds

    def run_overrides(self, run: RunSpec) -> list[str]:
        """The `--set` values of one run: the spec's, the method's, then task, seed and budget."""
        budget = self.budget_of(run.method)
        wall = budget.wall_seconds if budget.wall_seconds else UNLIMITED_WALL_SECONDS
        values = [*self.overrides, *run.method.overrides, f"env.task={run.task}", f"launch.seed={run.seed}",
                  f"learner.seed={run.seed}", f"launch.max_wall_seconds={wall:.1f}"]  # fmt: skip
        if budget.learner_steps:
            values.append(f"launch.max_learner_steps={budget.learner_steps}")
        return values

    def budget_of(self, method: MethodSpec) -> Budget:
        """The budget a method's runs get: its own, or the matrix's."""
        return method.budget or self.budget

    def to_yaml(self) -> str:
        """The spec as a YAML file that `load_spec` reads back: a method config of the repository's configs/ by
        its name there, so the file rebuilds on a clone at any path; any other config by its absolute path."""

        def method(m: MethodSpec) -> dict[str, Any]:
            entry: dict[str, Any] = {"config": portable_config(m.config), "set": list(m.overrides)}
            entry |= {"budget": m.budget.text()} if m.budget is not None else {}
            return entry | ({"seeds": list(m.seeds)} if m.seeds is not None else {})

        data = {
            "name": self.name,
            "description": self.description,
            "tasks": list(self.tasks),
            "methods": {m.name: method(m) for m in self.methods},
            "seeds": list(self.seeds),
            "budget": self.budget.text(),
            "set": list(self.overrides),
            "parallel": self.parallel,
            "backend": self.backend,
        }
        return yaml.safe_dump(data, sort_keys=False)


def config_dirs(extra: Sequence[Path] = ()) -> list[Path]:
    """Where method names are looked up: `extra`, ./configs, then the configs/ beside the installed package."""
    return [*extra, Path("configs"), REPO_CONFIGS]


def portable_config(path: Path) -> str:
    """`path` as an experiment.yaml records it: relative to the repository's configs/ when it lies there."""
    try:
        return Path(path).resolve().relative_to(REPO_CONFIGS.resolve()).as_posix()
    except ValueError:
        return str(path)


def find_config(name: str, dirs: Sequence[Path]) -> Path:
    """A method name (`trail`) or file name (`trail.yaml`, `../gail.yaml`) to an existing config file. An
    absolute path that does not exist here but names a file of a `configs/` directory (an archive written on
    another machine before configs were recorded by name) is looked up by that name."""
    candidates = [Path(name)] if Path(name).suffix in (".yaml", ".yml") else [Path(f"{name}.yaml")]
    parts = candidates[0].parts
    if candidates[0].is_absolute() and "configs" in parts:
        candidates.append(Path(*parts[len(parts) - parts[::-1].index("configs") :]))
    for directory in dirs:
        for candidate in candidates:
            path = candidate if candidate.is_absolute() else directory / candidate
            try:
                if path.is_file():
                    return path.resolve()
            except OSError as error:  # a name past the file system's limit (is_file answers False for a NUL)
                raise SpecError(f"method config {name!r} cannot be looked up: {error.strerror}") from None
    where = ", ".join(str(d) for d in dirs)
    raise SpecError(f"method config {name!r} not found: expected {str(candidates[0])!r} in one of {where}")


def parse_seeds(value: Any) -> tuple[int, ...]:
    """`3` -> (0, 1, 2); a list -> those seeds."""
    if isinstance(value, bool):
        raise SpecError(f"seeds = {value!r}: expected a count or a list of seeds")
    if isinstance(value, int) or (isinstance(value, str) and value.isdigit()):
        count = int(value)
        if not 1 <= count <= MAX_SEEDS:
            raise SpecError(f"seeds = {value!r}: expected a count from 1 to {MAX_SEEDS}")
        return tuple(range(count))
    integers = isinstance(value, list) and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
    if integers and value and min(value) >= 0:
        if len(set(value)) != len(value):
            raise SpecError(f"seeds = {value!r}: expected distinct seeds")
        return tuple(value)
    raise SpecError(f"seeds = {value!r}: expected a count or a list of distinct non-negative integers")


def _methods(value: Any, dirs: Sequence[Path]) -> tuple[MethodSpec, ...]:
    if isinstance(value, str):
        value = [v for v in value.split(",") if v]
    if isinstance(value, list) and all(isinstance(name, str) for name in value):
        value = {name: name for name in value}
    if not isinstance(value, Mapping) or not value:
        raise SpecError(f"methods = {value!r}: expected a list of config names or a mapping name -> config")
    methods = []
    for name, entry in value.items():
        if not isinstance(name, str) or not _NAME.match(name):
            raise SpecError(f"method name {name!r}: expected letters, digits, '_', '-' or '.' (it names a folder)")
        if isinstance(entry, str):
            entry = {"config": entry}
        if not isinstance(entry, Mapping) or set(entry) - {"config", "set", "budget", "seeds"} or "config" not in entry:
            raise SpecError(f"method {name!r} = {entry!r}: expected a config name or "
                            "{config: NAME, set: [...], budget: B, seeds: N}")  # fmt: skip
        if not isinstance(entry["config"], str) or not entry["config"]:
            raise SpecError(f"method {name!r} config = {entry['config']!r}: expected a config name or file name")
        overrides = _overrides(entry.get("set", []), f"method {name!r} set")
        budget = parse_budget(entry["budget"]) if entry.get("budget") not in (None, "") else None
        seeds = parse_seeds(entry["seeds"]) if entry.get("seeds") is not None else None
        methods.append(MethodSpec(name, find_config(entry["config"], dirs), overrides, budget, seeds))
    return tuple(methods)


def flatten_sections(value: Mapping[str, Any], prefix: str = "") -> list[str]:
    """Config sections as `section.key=value` overrides: {env: {image_size: 32}} -> ["env.image_size=32"]."""
    flat = []
    for key, item in value.items():
        if isinstance(item, Mapping) and item:
            flat += flatten_sections(item, f"{prefix}{key}.")
        else:
            try:
                flat.append(f"{prefix}{key}={json.dumps(item)}")  # JSON is YAML: the override parser reads it back
            except (TypeError, ValueError):  # YAML's dates, sets and binary have no JSON, nor a config value
                raise SpecError(f"{prefix}{key} = {item!r}: expected a number, text, true/false, null or a list of "
                                "them") from None  # fmt: skip
    return flat


def _overrides(value: Any, what: str) -> tuple[str, ...]:
    """A list of `section.key=value` strings, or config sections as a mapping (flattened to such strings)."""
    if isinstance(value, Mapping):
        return tuple(flatten_sections(value))
    if not isinstance(value, list) or not all(isinstance(v, str) and "=" in v for v in value):
        raise SpecError(f"{what} = {value!r}: expected config sections or a list of section.key=value strings")
    return tuple(value)


def _tasks(value: Any) -> tuple[str, ...]:
    if isinstance(value, str):
        value = [v for v in value.split(",") if v]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise SpecError(f"tasks = {value!r}: expected a list of task names such as jaco/lift")
    from trail.tasks.registry import names

    known = names()
    for task in value:
        if task not in known:
            raise SpecError(f"unknown task {task!r}: expected one of {', '.join(known)}")
    if len(set(value)) != len(value):
        raise SpecError(f"tasks = {value!r}: expected each task once")
    return tuple(value)


def build_spec(data: Mapping[str, Any], dirs: Sequence[Path]) -> ExperimentSpec:
    """A validated spec from plain data (a YAML file's mapping with command-line values on top)."""
    unknown = sorted(set(data) - set(_SPEC_KEYS), key=str)  # YAML's keys can be numbers, null or true
    if unknown:
        raise SpecError(f"unknown experiment key {unknown[0]!r}: expected one of {', '.join(_SPEC_KEYS)}")
    for key in ("tasks", "methods", "seeds", "budget"):
        if data.get(key) in (None, "", []):
            raise SpecError(f"experiment has no {key}: expected --{key} or {key}: in the spec file")
    parallel = data.get("parallel", 1)
    if isinstance(parallel, bool) or not isinstance(parallel, int) or parallel < 1:
        raise SpecError(f"parallel = {parallel!r}: expected a positive number of concurrent runs")
    backend = data.get("backend", "local")
    if backend not in ("local", "ray"):
        raise SpecError(f"backend = {backend!r}: expected local or ray")
    return ExperimentSpec(
        tasks=_tasks(data["tasks"]),
        methods=_methods(data["methods"], dirs),
        seeds=parse_seeds(data["seeds"]),
        budget=parse_budget(data["budget"]),
        overrides=_overrides(data.get("set", []), "set"),
        parallel=parallel,
        backend=str(backend),
        description=str(data.get("description") or ""),
        name=_name(data.get("name")),
    )


def _name(value: Any) -> str:
    if value in (None, ""):
        return ""
    if not isinstance(value, str) or not _NAME.match(value):
        raise SpecError(f"name = {value!r}: expected letters, digits, '_', '-' or '.' (it names the archive's folder)")
    return value


def read_spec_file(path: Path) -> dict[str, Any]:
    """A spec file's mapping; method configs in it are found beside it, then in its parent folder."""
    try:
        if not path.is_file():
            raise SpecError(f"experiment spec {str(path)!r} does not exist: expected a YAML file")
        data = yaml.safe_load(path.read_bytes())
    except OSError as error:
        raise SpecError(f"experiment spec {str(path)!r} cannot be read: {error.strerror}") from None
    except (yaml.YAMLError, RecursionError):
        raise SpecError(f"experiment spec {str(path)!r} is not valid YAML") from None
    if not isinstance(data, dict):
        raise SpecError(f"experiment spec {str(path)!r}: expected a mapping with tasks, methods, seeds, budget")
    if too_large(data):
        raise SpecError(f"experiment spec {str(path)!r} expands to more than {MAX_VALUES:,} values (YAML aliases): "
                        "expected a mapping with tasks, methods, seeds, budget")  # fmt: skip
    return data
