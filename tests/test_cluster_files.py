"""docker/: the image and the two Ray cluster configs hold what a cluster needs and agree with each other,
with pyproject.toml and with the image (docs/cluster.md)."""

from __future__ import annotations

import functools
import re
import shutil
import subprocess
import tomllib
from pathlib import Path
from typing import Any

import pytest
import yaml
from packaging.requirements import Requirement
from packaging.specifiers import SpecifierSet

from tests.extras import reason

ROOT = Path(__file__).resolve().parents[1]
DOCKERFILE = ROOT / "docker" / "Dockerfile"
LAUNCHER = ROOT / "docker" / "ray-cluster.yaml"
KUBERAY = ROOT / "docker" / "kuberay-raycluster.yaml"
ACTORS = 32  # what docs/cluster.md runs: trail-launch --backend ray --address auto --actors 32


@functools.cache
def pyproject() -> dict[str, Any]:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def requirement(extra: str | None, name: str) -> Requirement:
    """The requirement on `name` in the project's dependencies (or in its optional `extra`)."""
    project = pyproject()["project"]
    entries = project["dependencies"] if extra is None else project["optional-dependencies"][extra]
    found = [r for r in map(Requirement, entries) if r.name == name]
    assert len(found) == 1, f"expected one {name} requirement in pyproject.toml, found {entries}"
    return found[0]


@functools.cache
def launcher() -> dict[str, Any]:
    return yaml.safe_load(LAUNCHER.read_text())


@functools.cache
def kuberay() -> dict[str, Any]:
    return yaml.safe_load(KUBERAY.read_text())


@functools.cache
def instructions() -> tuple[tuple[str, str], ...]:
    """The Dockerfile as (INSTRUCTION, arguments): continuation lines joined, comments dropped."""
    result, pending = [], ""
    for line in DOCKERFILE.read_text().splitlines():
        if not pending and (not line.strip() or line.lstrip().startswith("#")):
            continue
        pending += line.rstrip().removesuffix("\\") + " "
        if not line.rstrip().endswith("\\"):
            keyword, _, args = pending.strip().partition(" ")
            result.append((keyword.upper(), " ".join(args.split())))
            pending = ""
    return tuple(result)


def arguments(keyword: str) -> list[str]:
    return [args for key, args in instructions() if key == keyword]


def index_of(keyword: str, containing: str = "") -> int:
    matches = [i for i, (key, args) in enumerate(instructions()) if key == keyword and containing in args]
    assert matches, f"no {keyword} instruction containing {containing!r} in {DOCKERFILE}"
    return matches[0]


def image_ray_version() -> str:
    pins = re.findall(r"ray\[default\]==([0-9][0-9.]*)", " ".join(arguments("RUN")))
    assert len(pins) == 1, f"expected one ray[default]==X pin in the Dockerfile, found {pins}"
    return pins[0]


def image_workdir() -> str:
    return arguments("WORKDIR")[-1]


def image_uid() -> int:
    uid = arguments("USER")[-1].split(":")[0]
    assert uid.isdigit(), f"USER {uid}: expected a numeric uid (Kubernetes' runAsNonRoot cannot check a name)"
    return int(uid)


def kuberay_groups() -> dict[str, dict[str, Any]]:
    spec = kuberay()["spec"]
    return {"head": spec["headGroupSpec"], **{g["groupName"]: g for g in spec["workerGroupSpecs"]}}


def kuberay_containers() -> list[tuple[str, dict[str, Any]]]:
    return [(name, c) for name, group in kuberay_groups().items() for c in group["template"]["spec"]["containers"]]


def cpus(quantity: str | int | float) -> float:
    text = str(quantity)
    return float(text[:-1]) / 1000 if text.endswith("m") else float(text)


def images() -> tuple[str, str]:
    """The CPU and the CUDA image of the launcher config: workers and head."""
    docker = launcher()["docker"]
    return docker["image"], docker["head_image"]


# ---- Dockerfile -------------------------------------------------------------------------------------------


def test_base_image_is_a_pinned_python_release_the_project_supports():
    (base,) = arguments("FROM")
    match = re.fullmatch(r"python:(\d+\.\d+\.\d+)-slim-bookworm(@sha256:[0-9a-f]{64})?", base)
    assert match, f"FROM {base}: expected python:X.Y.Z-slim-bookworm (a pinned release, never :latest)"
    assert SpecifierSet(pyproject()["project"]["requires-python"]).contains(match.group(1))


def test_image_runs_as_a_non_root_user_set_before_cmd():
    assert image_uid() != 0
    last_user = max(i for i, (key, _) in enumerate(instructions()) if key == "USER")
    assert last_user < index_of("CMD")
    assert "useradd" in " ".join(arguments("RUN")) and f"--uid {image_uid()}" in " ".join(arguments("RUN"))
    assert "trail-launch" in arguments("CMD")[-1]


def test_image_renders_with_mesa_egl():
    env = " ".join(arguments("ENV"))
    assert "MUJOCO_GL=egl" in env.split() and "PYOPENGL_PLATFORM=egl" in env.split()
    apt = instructions()[index_of("RUN", "apt-get install")][1]
    assert {"libegl1", "libgl1-mesa-dri", "--no-install-recommends"} <= set(apt.split())
    assert "rm -rf /var/lib/apt/lists/*" in apt  # in the same layer, or the lists stay in the image


def test_image_pins_torch_from_the_cpu_index_by_default_and_ray():
    assert "TORCH_INDEX=cpu" in arguments("ARG")
    torch = instructions()[index_of("RUN", "torch==")][1]
    assert '--index-url "https://download.pytorch.org/whl/${TORCH_INDEX}"' in torch
    assert "torch==2.13.0" in torch.split()
    assert requirement(None, "torch").specifier.contains("2.13.0")
    # torch before the source, so editing the code does not download torch again.
    assert index_of("RUN", "torch==") < index_of("COPY")
    assert requirement("ray", "ray").specifier.contains(image_ray_version())
    assert all("--no-cache-dir" in run for run in arguments("RUN") if "pip install" in run)


def test_image_installs_the_package_with_the_ray_extra_from_every_source_dir():
    install = instructions()[index_of("RUN", "ray[default]==")][1]
    assert re.search(r"pip install .*\"?\./?\[ray\]\"?", install), install
    copied = {src.rstrip("/") for args in arguments("COPY") for src in args.split()[:-1] if not src.startswith("--")}
    needed = {*pyproject()["tool"]["setuptools"]["package-dir"].values(), "pyproject.toml", "README.md", "configs"}
    assert needed <= copied, f"the Dockerfile does not COPY {sorted(needed - copied)}"
    # At the locked versions, like every other install.
    assert "requirements/constraints.txt" in copied and "-c requirements/constraints.txt" in install, install
    assert index_of("WORKDIR") < index_of("COPY")


@pytest.mark.skipif(shutil.which("hadolint") is None, reason=reason("hadolint"))
def test_hadolint_passes():
    result = subprocess.run(["hadolint", str(DOCKERFILE)], capture_output=True, text=True, timeout=60)
    assert (result.returncode, result.stdout + result.stderr) == (0, "")


# ---- ray up: docker/ray-cluster.yaml ----------------------------------------------------------------------


def test_launcher_config_passes_rays_own_schema():
    util = pytest.importorskip("ray.autoscaler._private.util", reason=reason("ray"))
    util.validate_config(util.prepare_config(launcher()))


def test_launcher_head_has_the_gpu_and_workers_the_actor_cpus():
    config = launcher()
    types = config["available_node_types"]
    head = types[config["head_node_type"]]["resources"]
    assert head["GPU"] >= 1 and head["CPU"] > 0
    (worker,) = (t for name, t in types.items() if name != config["head_node_type"])
    assert "GPU" not in worker["resources"]
    assert worker["resources"]["CPU"] * worker["max_workers"] >= ACTORS
    assert 0 < worker["min_workers"] <= worker["max_workers"] <= config["max_workers"]
    assert "--gpus all" in config["docker"]["head_run_options"]


def start_command(commands: list[str]) -> list[str]:
    """The `;`-separated steps of the command that runs `ray start` (each list entry is its own shell)."""
    (command,) = (c for c in commands if "ray start" in c)
    return [step.strip() for step in command.split(";")]


@pytest.mark.parametrize("key", ["head_start_ray_commands", "worker_start_ray_commands"])
def test_launcher_starts_ray_with_token_auth(key: str):
    steps = start_command(launcher()[key])
    start = next(i for i, step in enumerate(steps) if step.startswith("ray start"))
    exports = " ".join(step for step in steps[:start] if step.startswith("export "))
    assert "RAY_AUTH_MODE=token" in exports.split()
    (token_path,) = re.findall(r"RAY_AUTH_TOKEN_PATH=(\S+)", exports)
    assert token_path in launcher()["file_mounts"]
    assert "0.0.0.0" not in steps[start]


def test_launcher_head_binds_the_dashboard_to_loopback_and_workers_join_it():
    head = start_command(launcher()["head_start_ray_commands"])[-1].split()
    assert {"--head", "--port=6379", "--dashboard-host=127.0.0.1"} <= set(head)
    worker = start_command(launcher()["worker_start_ray_commands"])[-1].split()
    assert "--address=$RAY_HEAD_IP:6379" in worker


def test_launcher_puts_the_same_token_on_every_node_and_in_every_shell():
    config = launcher()
    (token_path,) = config["file_mounts"]
    assert config["file_mounts"][token_path] == "~/.ray/auth_token"  # where `ray get-auth-token --generate` writes
    options = config["docker"]["run_options"]
    assert {"--env RAY_AUTH_MODE=token", f"--env RAY_AUTH_TOKEN_PATH={token_path}"} <= set(options)
    (home,) = re.findall(r"\bHOME=(\S+)", " ".join(arguments("ENV")))
    assert token_path.startswith(f"{home}/")  # inside the container, readable by its user


# ---- KubeRay: docker/kuberay-raycluster.yaml --------------------------------------------------------------


def test_kuberay_cluster_runs_the_ray_of_the_image():
    cluster = kuberay()
    assert (cluster["apiVersion"], cluster["kind"]) == ("ray.io/v1", "RayCluster")
    assert cluster["spec"]["rayVersion"] == image_ray_version()
    assert requirement("ray", "ray").specifier.contains(cluster["spec"]["rayVersion"])


def test_kuberay_head_keeps_dashboard_and_ports_inside_the_cluster():
    head = kuberay()["spec"]["headGroupSpec"]
    assert head["rayStartParams"]["dashboard-host"] == "127.0.0.1"
    assert head.get("serviceType", "ClusterIP") == "ClusterIP"
    (container,) = head["template"]["spec"]["containers"]
    assert {"containerPort": 6379, "name": "gcs"} in container["ports"]


def test_kuberay_actor_and_learner_groups():
    groups = kuberay_groups()
    assert set(groups) == {"head", "actors", "learner"}
    actors, learner = groups["actors"], groups["learner"]
    assert actors["minReplicas"] <= actors["replicas"] <= actors["maxReplicas"]
    (actor,) = actors["template"]["spec"]["containers"]
    assert actors["replicas"] * cpus(actor["resources"]["limits"]["cpu"]) >= ACTORS
    assert (learner["replicas"], learner["minReplicas"], learner["maxReplicas"]) == (1, 1, 1)
    assert learner["rayStartParams"]["num-gpus"] == "1"  # KubeRay takes every rayStartParam as a string
    (gpu,) = learner["template"]["spec"]["containers"]
    assert gpu["resources"]["limits"]["nvidia.com/gpu"] == 1
    for name, container in kuberay_containers():
        if name != "learner":
            assert not any("gpu" in key for key in container["resources"]["limits"]), name


def test_kuberay_every_container_authenticates_renders_and_runs_as_non_root():
    secrets = set()
    for name, container in kuberay_containers():
        env = {e["name"]: e for e in container["env"]}
        assert env["RAY_AUTH_MODE"].get("value") == "token", name
        assert "value" not in env["RAY_AUTH_TOKEN"], f"{name}: the token belongs in a Secret, not the manifest"
        ref = env["RAY_AUTH_TOKEN"]["valueFrom"]["secretKeyRef"]
        secrets.add((ref["name"], ref["key"]))
        assert env["MUJOCO_GL"].get("value") == "egl", name
        security = container["securityContext"]
        assert security["runAsNonRoot"] is True and security["runAsUser"] == image_uid(), name
        for kind in ("requests", "limits"):
            assert {"cpu", "memory"} <= set(container["resources"][kind]), f"{name}: {kind}"
    assert secrets == {("trail-ray-token", "auth_token")}  # docs/cluster.md's `kubectl create secret`


def test_images_agree_across_files_and_with_the_package_version():
    cpu, cuda = images()
    assert cpu.rpartition(":")[2] == pyproject()["project"]["version"]
    suffix = re.fullmatch(re.escape(cpu) + r"-(cu\d+)", cuda)
    assert suffix, f"{cuda}: expected the CPU image's tag + -cuXYZ"
    text = DOCKERFILE.read_text()  # the build lines in its header make exactly these two tags
    assert f"-t {cpu} ." in text and f"--build-arg TORCH_INDEX={suffix.group(1)} -t {cuda} ." in text
    expected = {"head": cpu, "actors": cpu, "learner": cuda}
    assert {name: c["image"] for name, c in kuberay_containers()} == expected


def test_every_node_mounts_the_run_directory_at_the_images_runs_dir():
    runs = f"{image_workdir()}/runs"  # trail-launch's default runs/<date>-<time>, relative to WORKDIR
    volumes = {opt.split()[1] for opt in launcher()["docker"]["run_options"] if opt.startswith("--volume ")}
    assert any(volume.endswith(f":{runs}") for volume in volumes), volumes
    claims = set()
    for name, group in kuberay_groups().items():
        spec = group["template"]["spec"]
        mounts = {m["name"]: m["mountPath"] for c in spec["containers"] for m in c["volumeMounts"]}
        (volume,) = (v for v in spec["volumes"] if mounts.get(v["name"]) == runs)
        claims.add(volume["persistentVolumeClaim"]["claimName"])
        assert spec["securityContext"]["fsGroup"] == image_uid(), name
    assert len(claims) == 1, f"every pod must share one run volume, found {claims}"
