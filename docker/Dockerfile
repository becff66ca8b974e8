# One image for every TRAIL role (Ray head, actors, learner), built from the repository root.
#
# CPU (actors, evaluator, CPU-only head):
#   docker build -f docker/Dockerfile -t ghcr.io/trail-rl/trail:0.1.0 .
# CUDA (the learner's GPU node): same image, torch from a CUDA wheel index instead of the CPU one:
#   docker build -f docker/Dockerfile --build-arg TORCH_INDEX=cu128 -t ghcr.io/trail-rl/trail:0.1.0-cu128 .
# TORCH_INDEX names a directory of https://download.pytorch.org/whl/ that publishes torch 2.13.0: cpu,
# or a CUDA build (cu128 runs on the widest range of NVIDIA drivers; a newer one needs a newer driver).

FROM python:3.11.14-slim-bookworm

ARG TORCH_INDEX=cpu

# Mesa's EGL renders MuJoCo's offscreen cameras without an X server or a GPU.
ENV MUJOCO_GL=egl \
    PYOPENGL_PLATFORM=egl \
    PYTHONUNBUFFERED=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_ROOT_USER_ACTION=ignore

# Versions are pinned by the base tag's Debian release (bookworm), not per package: Debian drops
# superseded versions from its mirrors at every point release and security update, so a `pkg=version`
# pin here would stop building within months.
# openssh-client and rsync: `ray up` copies files into the head container with rsync, and the autoscaler
# inside it reaches new worker nodes over SSH. wget: older KubeRay operators probe pod health by
# running wget inside the container.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends libegl1 libgl1-mesa-dri openssh-client rsync wget \
    && rm -rf /var/lib/apt/lists/*

# uid 1000 is also the default user of the Ubuntu VMs `ray up` starts, so files it bind-mounts from the
# host (the Ray token) are readable here. HOME is set explicitly because the Ray cluster launcher reads it
# from the image config to place its bootstrap files; without it, it assumes /root.
RUN useradd --create-home --uid 1000 --shell /bin/bash trail
ENV HOME=/home/trail

# torch first and on its own layer: a plain `torch` requirement would pull a multi-GB CUDA build from
# PyPI, and source edits below must not re-download it.
RUN pip install --no-cache-dir --index-url "https://download.pytorch.org/whl/${TORCH_INDEX}" torch==2.13.0

# The source stays in WORKDIR because `--config configs/...` paths and the default `runs/` are relative
# to it; owned by trail so runs can be written there.
WORKDIR /home/trail/trail
COPY --chown=trail:trail pyproject.toml README.md ./
COPY --chown=trail:trail trail/ trail/
COPY --chown=trail:trail actors/ actors/
COPY --chown=trail:trail learner/ learner/
COPY --chown=trail:trail replay/ replay/
COPY --chown=trail:trail tasks/ tasks/
COPY --chown=trail:trail configs/ configs/
COPY --chown=trail:trail requirements/constraints.txt requirements/
# Everything but torch at the versions CI tested (the lock). ray is pinned here as in pyproject's `ray`
# extra, so every node of a cluster runs the same Ray: nodes with different Ray versions refuse to join.
# `./[ray]` is `.[ray]` to pip; hadolint reads the latter as an unpinned package name.
RUN pip install --no-cache-dir -c requirements/constraints.txt "./[ray]" "ray[default]==2.60.0" \
    && rm -rf build trail.egg-info

# Numeric, so Kubernetes' runAsNonRoot can verify it without reading /etc/passwd.
USER 1000:1000

CMD ["trail-launch", "--help"]
