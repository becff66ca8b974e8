"""Config loading, overrides and the one-line errors of trail-launch (exit code 2)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from trail.config import Config, ConfigError, config_to_yaml, load_config

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = [sys.executable, "-m", "trail.cli.launch"]


def launch(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*LAUNCH, *args], capture_output=True, text=True, timeout=300, cwd=ROOT)


def test_defaults_are_the_papers_numbers():
    config = Config()
    assert (config.learner.v_min, config.learner.v_max, config.learner.num_atoms) == (-50.0, 150.0, 21)
    assert (config.learner.batch_size, config.learner.learning_rate, config.learner.discount) == (256, 1e-4, 0.99)
    assert config.learner.target_update_period == 100
    assert (config.learner.policy_hidden_sizes, config.learner.critic_hidden_sizes) == ((300, 200), (400, 300))
    assert config.learner.encoder_channels == (16, 32, 32)
    assert (config.discriminator.hidden_sizes, config.discriminator.input_size) == ((32, 32), 48)
    assert config.discriminator.learning_rate == 1e-4
    assert (config.replay.capacity, config.replay.n_step, config.replay.constraint_frames) == (1_000_000, 1, 10)
    assert (config.actor.patience, config.actor.noise_sigma) == (10, 0.3)
    assert config.learner.device == "auto"


@pytest.mark.parametrize(
    ("overrides", "frames"),
    [([], 10), (["env.episode_length=50"], 2), (["env.episode_length=19"], 1), (["env.episode_length=400"], 20),
     (["env.episode_length=50", "replay.constraint_frames=10"], 10),  # set: kept
     (["env.episode_length=50", "replay.constraint_frames=null"], 2)],
)  # fmt: skip
def test_early_frames_are_five_percent_of_the_episode_unless_set(overrides, frames):
    assert load_config(None, overrides).replay.constraint_frames == frames


def test_trails_config_leaves_early_frames_to_the_episode_length():
    config = load_config(ROOT / "configs" / "trail.yaml", ["env.episode_length=50"])
    assert config.replay.constraint_source == "early" and config.replay.constraint_frames == 2
    assert load_config(ROOT / "configs" / "trail.yaml").replay.constraint_frames == 10  # 200 steps, as the paper


def test_file_then_overrides(tmp_path):
    path = tmp_path / "run.yaml"
    path.write_text("learner:\n  batch_size: 64\n  learning_rate: 3e-4\nenv:\n  task: jaco/stack\n")
    config = load_config(path, ["learner.batch_size=128", "discriminator.augment.rotation_degrees=0"])
    assert config.learner.batch_size == 128
    assert config.learner.learning_rate == pytest.approx(3e-4)  # YAML 1.1 reads 3e-4 as a string
    assert config.env.task == "jaco/stack"
    assert config.discriminator.augment.rotation_degrees == 0.0


def test_config_is_frozen():
    with pytest.raises(ValueError, match="frozen"):
        Config().learner.batch_size = 3  # type: ignore[misc]


def test_resolved_yaml_loads_back_to_the_same_config(tmp_path):
    config = load_config(None, ["learner.method=gail", "learner.policy_hidden_sizes=[10,20]"])
    path = tmp_path / "resolved.yaml"
    path.write_text(config_to_yaml(config))
    assert load_config(path) == config


@pytest.mark.parametrize("path", sorted((ROOT / "configs").glob("*.yaml")), ids=lambda p: p.name)  # experiments/: specs
def test_shipped_configs_validate(path):
    load_config(path)


@pytest.mark.parametrize(
    ("override", "names"),
    [
        ("learner.batch_size=-4", ["learner.batch_size", "-4", "greater than 0"]),
        ("learner.batch_sise=4", ["learner.batch_sise", "batch_size"]),
        ("lerner.batch_size=4", ["lerner", "learner"]),
        ("learner.batch_size=many", ["learner.batch_size", "'many'", "integer"]),
        ("learner.v_min=150", ["learner.v_min", "v_max"]),
        ("learner.num_atoms=1", ["learner.num_atoms", "1", "greater than or equal to 2"]),
        ("learner.discount=1.5", ["learner.discount", "1.5", "less than or equal to 1"]),
        ("learner.discount=-0.1", ["learner.discount", "greater than or equal to 0"]),
        ("learner.method=dagger", ["learner.method", "'trail'"]),
        ("replay.demo_fraction=0", ["replay.demo_fraction", "at least one demonstration"]),
        ("batch_size", ["batch_size", "section.key=value"]),
        ("replay.constraint_frames=200", ["replay.constraint_frames = 200", "env.episode_length = 200"]),
        ("replay.discriminator_rows=prioritized", ["replay.discriminator_rows = prioritized", "expected uniform"]),
        ("learner.method=oracle learner.demos_in_rl=false", ["learner.demos_in_rl", "oracle"]),
        ("learner.reward_clip=support learner.discount=1", ["learner.reward_clip", "learner.discount < 1"]),
        ("learner.reward_clip=all", ["learner.reward_clip", "'none' or 'support'"]),
    ],
)
def test_bad_values_are_one_line_errors(override, names):
    with pytest.raises(ConfigError) as caught:
        load_config(None, override.split(" "))
    message = str(caught.value)
    assert "\n" not in message
    for name in names:
        assert name in message, message


def test_cli_bad_override_exits_2_with_one_line(tmp_path):
    result = launch("--print-config", "--set", "learner.batch_size=-1")
    assert result.returncode == 2
    assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "learner.batch_size" in lines[0] and lines[0].startswith("trail-launch: error:")


@pytest.mark.parametrize(
    ("content", "expected"),
    [("learner: [1, 2\n", "not valid YAML"), ("- a\n- b\n", "expected a mapping"), ("envv: {}\n", "'envv'")],
)
def test_cli_bad_config_file_exits_2(tmp_path, content, expected):
    path = tmp_path / "bad.yaml"
    path.write_text(content)
    result = launch("--config", str(path), "--print-config")
    assert result.returncode == 2 and expected in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert path.read_text() == content  # nothing on disk is touched


def test_cli_missing_config_file_exits_2(tmp_path):
    result = launch("--config", str(tmp_path / "absent.yaml"))
    assert result.returncode == 2 and "absent.yaml" in result.stderr and "does not exist" in result.stderr


def test_cli_print_config_is_the_resolved_yaml():
    result = launch("--config", "configs/ci.yaml", "--set", "learner.method=gail", "--actors", "3", "--print-config")
    assert result.returncode == 0, result.stderr
    printed = yaml.safe_load(result.stdout)
    assert printed["learner"]["method"] == "gail"
    assert printed["learner"]["batch_size"] == 32
    assert printed["launch"]["actors"] == 3
    assert printed["learner"]["v_max"] == 150.0  # untouched defaults are filled in


def test_cli_unavailable_device_exits_2():
    result = launch(
        "--config", "configs/ci.yaml", "--set", "learner.device=cuda:7" if not _cuda() else "learner.device=tpu"
    )
    assert result.returncode == 2 and "learner.device" in result.stderr


def _cuda() -> bool:
    import torch

    return torch.cuda.is_available()


def test_method_configs_overlay_their_base(tmp_path):
    methods = {
        "trail": ("trail", "early", "adaptive", False),
        "trail_random": ("trail", "random", "adaptive", False),
        "gail": ("gail", "early", "none", False),
        "gail_aes": ("gail", "early", "adaptive", False),
        "gail_spectral": ("gail", "early", "none", True),
        "d4pgfd": ("d4pgfd", "early", "none", False),
        "bc": ("bc", "early", "none", False),
        "oracle": ("oracle", "early", "none", False),
    }
    configs = Path(__file__).resolve().parents[1] / "configs"
    for name, (method, source, stopping, spectral) in methods.items():
        config = load_config(configs / f"{name}.yaml")
        got = (config.learner.method, config.replay.constraint_source, config.actor.early_stopping,
               config.discriminator.spectral_norm)  # fmt: skip
        assert got == (method, source, stopping, spectral), name
        assert config.env.task == "jaco/lift" and config.replay.demo_episodes == 100  # from base.yaml


def test_a_base_chain_merges_sections_and_refuses_cycles(tmp_path):
    (tmp_path / "a.yaml").write_text("learner: {batch_size: 64, seed: 3}\nenv: {image_size: 32}\n")
    (tmp_path / "b.yaml").write_text("base: a.yaml\nlearner: {batch_size: 128}\n")
    config = load_config(tmp_path / "b.yaml", ["learner.seed=4"])
    assert (config.learner.batch_size, config.learner.seed, config.env.image_size) == (128, 4, 32)
    (tmp_path / "c.yaml").write_text("base: d.yaml\n")
    (tmp_path / "d.yaml").write_text("base: c.yaml\n")
    with pytest.raises(ConfigError, match="includes itself"):
        load_config(tmp_path / "c.yaml")
    (tmp_path / "e.yaml").write_text("base: nowhere.yaml\n")
    with pytest.raises(ConfigError, match=r"nowhere\.yaml"):
        load_config(tmp_path / "e.yaml")


def test_rerun_stream_is_validated_at_the_edge():
    assert load_config(None, ["rerun.stream=connect=10.0.0.1:9876"]).rerun.stream == "connect=10.0.0.1:9876"
    with pytest.raises(ConfigError, match=r"rerun\.stream = 'bogus': expected off, spawn or connect=HOST:PORT"):
        load_config(None, ["rerun.stream=bogus"])


def test_the_trackers_are_validated_at_the_edge():
    tracking = load_config(None, ["tracking.tensorboard=true", "tracking.mlflow=http://127.0.0.1:5000",
                                  "tracking.wandb=offline"]).tracking  # fmt: skip
    assert (tracking.tensorboard, tracking.mlflow, tracking.wandb, tracking.project) == (
        True, "http://127.0.0.1:5000", "offline", "trail")  # fmt: skip
    assert load_config(None).tracking.mlflow is None  # off unless chosen
    with pytest.raises(ConfigError, match=r"tracking\.mlflow = 'nowhere': expected local or a tracking URI"):
        load_config(None, ["tracking.mlflow=nowhere"])
    with pytest.raises(ConfigError, match=r"tracking\.wandb"):
        load_config(None, ["tracking.wandb=cloud"])
