"""The configuration's sections: one flat, typed model per role, with the paper's defaults.

`trail.config.Config` holds one of each; `trail.config.load_config` merges defaults, a YAML file and `--set`
overrides into it and validates the whole once, at the edge.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

# The TRAIL constraint's terms and rules (trail.agent.losses.trail_constraint_term, constraint_violated): named once.
ConstraintLoss = Literal["reversed", "flipped_labels", "symmetric", "pairwise"]
ConstraintRule = Literal["accuracy", "score_gap", "auc"]


class Section(BaseModel):
    # No inf or nan anywhere: a learning rate of .inf validates otherwise and kills the learner at step 1.
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False)


class EnvConfig(Section):
    """Which task the actors step and how it is observed."""

    # One of TRAIL's tasks (jaco/lift, ...), or a user's gymnasium env: gym:<registered id> (gym:Reacher-v5) or
    # entry:<module>:<callable> (a function returning the env), made with env.kwargs (docs/own-task.md).
    task: str = "jaco/lift"
    # Keyword variants of one of TRAIL's tasks (distractors, appearance, seeded_from), passed to trail.tasks.make.
    variant: dict[str, Any] = Field(default_factory=dict)
    # TRAIL's tasks only: cameras, low-dimensional features, or both (a camera for D beside features for the
    # policy, with learner.camera_keys: []). A user's env gives what it gives.
    observation: Literal["pixels", "features", "features+pixels"] = "pixels"
    # The side every camera is resized to.
    image_size: int = Field(default=64, ge=16, le=512)
    # Steps per episode; the paper evaluates 200-step episodes. Unset for a gym: task: its registered limit.
    episode_length: int = Field(default=200, gt=0)
    # A user's env: keyword arguments of gymnasium.make or of the entry point.
    kwargs: dict[str, Any] = Field(default_factory=dict)
    # A user's env: observation keys that are cameras beside those already uint8 H x W x 3.
    camera_keys: tuple[str, ...] = ()
    # A user's env: add env.render() (render_mode rgb_array) as the camera pixels_render.
    render_as_camera: bool = False
    # A user's env: the demonstrator's setting, another task spec of the same forms, for random-policy
    # constraining sets (replay.constraint_source: random); made with env.kwargs.
    expert: str | None = None

    @model_validator(mode="after")
    def _task(self) -> EnvConfig:
        from trail.tasks.gym_env import UserTaskError, check_task, is_user_task  # gymnasium only: light

        if is_user_task(self.task):
            if self.variant:
                raise ValueError(f"env.variant = {self.variant}: TRAIL's task options; a user's env takes env.kwargs")
            try:
                check_task(self.task)
                if self.expert is not None:
                    check_task(self.expert, "env.expert")
            except UserTaskError as error:
                raise ValueError(str(error)) from None
            return self
        from trail.tasks.registry import TaskError, resolve  # MuJoCo loads here, not with the config module

        for key in ("kwargs", "camera_keys", "render_as_camera", "expert"):
            if getattr(self, key) not in ({}, (), False, None):
                raise ValueError(f"env.{key}: for a user's env (gym:..., entry:...), not TRAIL's task {self.task!r}")
        options = {"observation": self.observation, "image_size": self.image_size, **self.variant}
        try:
            resolve(self.task, {"episode_length": self.episode_length, **options})
        except TaskError as error:
            where = "env.task" if str(error).startswith("unknown task") else "env.variant"
            raise ValueError(f"{where}: {error}") from None
        return self


class AugmentConfig(Section):
    """Discriminator image augmentations (paper supplementary B); a strength of 0 turns one off."""

    enabled: bool = True
    # Additive brightness shift drawn from U(-b, b), images in [0, 1].
    brightness: float = Field(default=0.1, ge=0.0, le=1.0)
    # Contrast factor drawn from U(1 - c, 1 + c) around each image's mean.
    contrast: float = Field(default=0.2, ge=0.0, le=1.0)
    # Saturation factor drawn from U(1 - s, 1 + s), blending with the grey image.
    saturation: float = Field(default=0.2, ge=0.0, le=1.0)
    # Random crop: pad by this many pixels (edge replication) and crop back to the original size.
    crop_pad: int = Field(default=4, ge=0, le=32)
    # Rotation angle drawn from U(-r, r) degrees about the image centre.
    rotation_degrees: float = Field(default=5.0, ge=0.0, le=180.0)
    # Standard deviation of additive Gaussian pixel noise.
    noise_std: float = Field(default=0.02, ge=0.0, le=1.0)
    # Probability of blanking each camera; at least one camera per example always stays.
    camera_dropout: float = Field(default=0.25, ge=0.0, le=1.0)


class DiscriminatorConfig(Section):
    """The discriminator D(s) on observations (state-only case of paper Eq. 1)."""

    learning_rate: float = Field(default=1e-4, gt=0.0)
    hidden_sizes: tuple[int, ...] = (32, 32)
    encoder_channels: tuple[int, int, int] = (16, 32, 32)
    # Pixels are resized to this side before the encoder (paper: 48x48).
    input_size: int = Field(default=48, ge=8, le=512)
    # Whether D also sees proprioception; the paper's discriminator sees pixels only.
    use_proprio: bool = False
    # The non-camera keys D sees when it sees features (features mode, or use_proprio); null = all of them.
    # Leaving out velocities and forces keeps D from telling agent from expert by how they move.
    feature_keys: tuple[str, ...] | None = None
    # How the TRAIL constraint is applied. The default is the winner of the pre-registered sweep
    # (benchmarks/constraint_sweep.py, results/constraint-sweep/, docs/learner.md): the paper's reversed
    # cross-entropy and accuracy rule, with the logit penalty as its stabiliser. The paper's literal form is the
    # same with logit_penalty: 0 (its logits run off: 3,249 on the mechanism benchmark's pixels, vetoed).
    # pairwise: issue 40's threshold-free term, 2 log cosh of each (expert, agent) pair's logit difference / 2.
    constraint_loss: ConstraintLoss = "reversed"
    # When the constraint counts as violated (its term on): the paper's balanced accuracy >= 1/2 on the
    # constraining sets; the score gap, mean D(expert set) >= mean D(agent set); or auc, D ranks one set above
    # the other (|AUC - 1/2| > 0.1).
    constraint_rule: ConstraintRule = "accuracy"
    # How the loss weighs its sets: each set's mean alike, or Eq. 3's sums over N expert-agent pairs per G
    # (trail.agent.losses.set_weights; the same as mean when the constraining sets are as large as the expert rows).
    set_reduction: Literal["mean", "sum"] = "mean"
    # Weight of the penalty sum(logit^2) / (the batch's expert + agent rows) over every row D scores (0 = off):
    # keeps logits finite without the saturation a tanh bound brings. Every row weighs the same in every method.
    logit_penalty: float = Field(default=1e-3, ge=0.0)
    # Soft bound b on the logit, b * tanh(logit / b) (null = unbounded); caps the reward at softplus(b).
    logit_bound: float | None = Field(default=None, gt=0.0)
    # Weight of the gradient penalty E_expert ||grad_x logit||^2 (0 = off).
    gradient_penalty: float = Field(default=0.0, ge=0.0)
    spectral_norm: bool = False
    augment: AugmentConfig = Field(default_factory=AugmentConfig)
    # Std of Gaussian noise added to D's standardised feature inputs while D trains (0 = off): the features'
    # counterpart of the pixel augmentation's noise (issue 40's candidate C4 registers 0.16, that noise's std
    # 0.02 over the mean per-pixel std of the diagnostic's camera frames, benchmarks/feature_noise_scale.py).
    feature_noise: float = Field(default=0.0, ge=0.0)
    # D as a sum of one MLP (hidden_sizes) per feature key instead of one MLP on them all: it cannot make one
    # feature's effect depend on another's (the colour's on the arm's position). Features-only D.
    additive: bool = False


class LearnerConfig(Section):
    """D4PG learner (paper supplementary G, H, Table 3) and the method it trains."""

    method: Literal["trail", "gail", "d4pgfd", "bc", "oracle"] = "trail"
    # auto: CUDA when available, else CPU; or any torch device string ("cpu", "cuda:1").
    device: str = "auto"
    # Torch CPU threads of the learner process (null: the cores the actors and the evaluator leave free).
    threads: int | None = Field(default=None, gt=0)
    batch_size: int = Field(default=256, gt=0)
    learning_rate: float = Field(default=1e-4, gt=0.0)
    discount: float = Field(default=0.99, ge=0.0, le=1.0)
    v_min: float = -50.0
    v_max: float = 150.0
    num_atoms: int = Field(default=21, ge=2)
    # support: every method's per-step reward clipped into [v_min, v_max] * (1 - discount), so no discounted return
    # leaves the critic's support; none: rewards as the method gives them. A discriminator's reward softplus(logit)
    # has no upper bound: without the clip, TRAIL-Random on the features diagnostic had 9.5% of its critic targets'
    # mass off the support over 15k steps (peak 28%, per-step rewards up to 110; docs/results.md). The learner
    # logs critic_target_clipped (that share) and reward_clipped (the rewards the clip changed).
    reward_clip: Literal["none", "support"] = "support"
    target_update_period: int = Field(default=100, gt=0)
    encoder_channels: tuple[int, int, int] = (16, 32, 32)
    policy_hidden_sizes: tuple[int, ...] = (300, 200)
    critic_hidden_sizes: tuple[int, ...] = (400, 300)
    # The non-camera keys the policy and critic see (null = all of them); e.g. leave out a feature only D sees.
    feature_keys: tuple[str, ...] | None = None
    # The cameras the policy and critic see (null = all of them; [] = none, when only D looks at pixels).
    camera_keys: tuple[str, ...] | None = None
    # Demonstrations also train the critic and policy (D4PGfD, paper section 5, after Vecerik et al.); off:
    # they train only the discriminator and the RL update sees agent rows only (off-policy GAIL without them).
    demos_in_rl: bool = True
    # Standardise non-camera features per dimension with the first batch's mean and std (all encoders).
    standardize_features: bool = True
    # Publish parameters to actors every this many learner steps.
    publish_period: int = Field(default=100, gt=0)
    seed: int = 0
    # torch.compile the pixel encoders (inductor: fused norm, ELU and shortcut kernels). The first steps
    # compile, ~50 s on 2 cores (a few s once inductor's cache in /tmp holds them); without a C++ compiler on a
    # CPU machine the learner warns and stays eager.
    compile: bool = True
    # Autocast dtype of the network passes (losses and the categorical projection stay float32). auto:
    # bfloat16 on a CUDA device that supports it, else float32.
    precision: Literal["auto", "float32", "bfloat16"] = "auto"
    # Sample the next batch, and copy it to the device on a side stream, while the current step runs (its
    # priorities then reach the replay one sample later). auto: on for CUDA, off for the CPU.
    prefetch: Literal["auto", "on", "off"] = "auto"

    @model_validator(mode="after")
    def _support(self) -> LearnerConfig:
        if self.v_min >= self.v_max:
            raise ValueError(f"learner.v_min = {self.v_min}: expected v_min < v_max = {self.v_max}")
        if self.reward_clip == "support" and self.discount >= 1.0:
            raise ValueError("learner.reward_clip = support: expected learner.discount < 1 (at 1 no reward fits)")
        if self.method == "oracle" and not self.demos_in_rl:
            raise ValueError("learner.demos_in_rl = false: expected true for method oracle (its reward is on demos)")
        for key in ("encoder_channels", "policy_hidden_sizes", "critic_hidden_sizes"):
            if any(width <= 0 for width in getattr(self, key)):
                raise ValueError(f"learner.{key} = {list(getattr(self, key))}: expected positive widths")
        return self


class ReplayConfig(Section):
    """Shared prioritized replay with demonstrations and constraining sets."""

    capacity: int = Field(default=1_000_000, gt=0)
    # Prioritization exponent (0 = uniform) and importance-sampling exponent.
    alpha: float = Field(default=0.6, ge=0.0)
    beta: float = Field(default=0.4, ge=0.0, le=1.0)
    # Share of every learner batch drawn from the demonstration table.
    demo_fraction: float = Field(default=0.25, ge=0.0, le=1.0)
    # Demonstrations are sampled uniformly unless this is on (then with the agent table's alpha and beta).
    demo_prioritized: bool = False
    # Demonstrations: a Minari dataset id (under $MINARI_DATASETS_PATH) or directory written by trail-demos;
    # null records `demo_episodes` (+ `holdout_episodes` held out) with the scripted expert into the run dir.
    demos: str | None = None
    holdout_demos: str | None = None
    demo_episodes: int = Field(default=100, gt=0)
    holdout_episodes: int = Field(default=25, ge=0)
    # Task options the recorded demonstrations use on top of env.variant, e.g. {appearance: expert} while the
    # actors run {appearance: agent} (the paper's "different body appearance").
    demo_variant: dict[str, Any] = Field(default_factory=dict)
    # Random-policy episodes recorded into each random table (constraint_source: random).
    random_episodes: int = Field(default=10, gt=0)
    # constraint_source: branches (issue 40's C2): `branches` random-action branches of `branch_length` steps
    # into each random table, each from a demonstration state at a uniformly drawn time, the same state and
    # actions in both settings, so the sets cover the task region (where the agent's reward is decided).
    branches: int = Field(default=50, gt=0)
    branch_length: int = Field(default=10, gt=0)
    n_step: int = Field(default=1, gt=0)
    # Constraining sets: the first K frames of every episode, frames of a random policy, or random branches from
    # demonstration states (both in the random tables). Unset (or null) in
    # a config: 5% of env.episode_length (early_frames_for), the paper's proportion (K = 10 of 200; its
    # Figure 16 finds 1 to 20 of 200 work), so 50-step episodes get K = 2.
    constraint_frames: int = Field(default=10, ge=1, le=1000)
    constraint_source: Literal["early", "random", "branches"] = "early"
    # Size of each constraining set drawn per learner batch (0: none, for methods without TRAIL sets).
    constraint_batch_size: int = Field(default=64, ge=0)
    # The agent rows D trains on: as many again as the batch's, drawn uniformly from the agent table (one more
    # gather per batch), or the batch's own, drawn by the critic's priorities with no correction. Uniform
    # measured 0.53 and 0.70 against 0.23 and 0.30 on the features diagnostic's positive control (docs/results.md).
    discriminator_rows: Literal["uniform", "prioritized"] = "uniform"
    min_size: int = Field(default=1000, gt=0)
    samples_per_insert: float = Field(default=32.0, gt=0.0)
    # Slack of the sample/insert ratio, as a fraction of min_size inserts (Acme's convention).
    samples_per_insert_tolerance: float = Field(default=0.1, ge=0.0)


class ActorConfig(Section):
    """Actor processes: exploration and actor early stopping (AES, paper section 5)."""

    noise_sigma: float = Field(default=0.3, ge=0.0)
    # Environments one actor process steps together: one batched policy forward and one batched AES
    # discriminator forward per step for all of them; each env keeps its own episode, AES state, noise
    # stream and chunks. 8: measured by benchmarks/actor_step.py (docs/benchmarks.md); ~20 MiB per env.
    envs_per_actor: int = Field(default=8, gt=0)
    # Transitions per chunk an actor writes into the replay (the episode's last chunk may be shorter).
    chunk_size: int = Field(default=50, gt=0)
    param_sync_period: int = Field(default=100, gt=0)
    early_stopping: Literal["none", "adaptive", "fixed"] = "adaptive"
    patience: int = Field(default=10, gt=0)
    fixed_stop_step: int = Field(default=50, gt=0)


class EvalConfig(Section):
    """The evaluator process: noise-free, AES-free episodes on fixed seeds every `period` learner steps."""

    # Episodes per evaluation (0: no evaluator process).
    episodes: int = Field(default=10, ge=0)
    period: int = Field(default=1000, gt=0)
    # Evaluation episodes reset with seeds seed, seed + 1, ... (the same ones every time; demonstrations use
    # seeds from 0 and held-out ones from 1_000_000).
    seed: int = Field(default=2_000_000, ge=0)
    # At most this many demonstration frames (train and holdout each) are scored for the mean D(s).
    demo_frames: int = Field(default=1000, gt=0)


class LaunchConfig(Section):
    """How a run is laid out, when it ends, how often it checkpoints and reports."""

    actors: int = Field(default=2, gt=0)
    backend: Literal["local", "ray"] = "local"
    # The run ends at whichever of these comes first.
    max_learner_steps: int = Field(default=1_000_000, gt=0)
    max_wall_seconds: float = Field(default=600.0, gt=0.0)
    # End the run early once an evaluation's success reaches this (null: never), e.g. for learning checks.
    target_success: float | None = Field(default=None, gt=0.0, le=1.0)
    checkpoint_period: int = Field(default=1000, gt=0)
    keep_checkpoints: int = Field(default=3, gt=0)
    # Whether checkpoints hold the replay's contents too (needed to resume with the data).
    checkpoint_replay: bool = True
    # A learner row goes to metrics.jsonl every this many steps; actor rows every this many seconds.
    learner_log_period: int = Field(default=10, gt=0)
    actor_log_seconds: float = Field(default=5.0, gt=0.0)
    # Seconds each process gets to stop after Ctrl-C / SIGTERM / the end of the run before it is killed.
    stop_timeout: float = Field(default=10.0, gt=0.0)
    seed: int = 0
    # The Ray backend (docs/cluster.md). ray_address: null starts a private local Ray for the run (loopback
    # only, token authentication, dashboard off unless ray_dashboard); "auto" or HOST:PORT joins a cluster.
    ray_address: str | None = None
    ray_dashboard: bool = False
    actor_cpus: float = Field(default=1.0, gt=0.0)  # Ray CPUs reserved per actor worker (and the evaluator)
    # Ray: "any" puts actors wherever CPUs are free; "apart" prefers nodes other than the learner's (it keeps
    # its cores, and chunks cross the network to the replay owner), falling back to its node when no other
    # has room, or after the actor's node is lost.
    actor_placement: Literal["any", "apart"] = "any"
    learner_cpus: float = Field(default=1.0, gt=0.0)
    # GPUs for the learner: null = 1 when the cluster has one and learner.device is not cpu, else 0.
    learner_gpus: float | None = Field(default=None, ge=0.0)
    max_restarts: int = Field(default=20, ge=-1)  # Ray restarts per worker (-1: unlimited)
    # An actor or the evaluator that shows no sign of life (docs/launch.md) for stall_seconds is reported; past
    # stall_restart_seconds it is killed and started again (null: never). Both count from its first sign of
    # life: until then it is starting (importing, building its envs, minutes on a loaded machine or a cold
    # node), and only start_seconds of silence since its start has it reported and started again (null: never).
    stall_seconds: float = Field(default=60.0, gt=0.0)
    stall_restart_seconds: float | None = Field(default=300.0, gt=0.0)
    start_seconds: float | None = Field(default=900.0, gt=0.0)

    @model_validator(mode="after")
    def _stall(self) -> LaunchConfig:
        restart = self.stall_restart_seconds
        if restart is not None and restart <= self.stall_seconds:
            raise ValueError(
                f"launch.stall_restart_seconds = {restart:g}: expected more than launch.stall_seconds = "
                f"{self.stall_seconds:g} (or null)"
            )
        return self


class RerunConfig(Section):
    """The run's Rerun recording, DIR/recording.rrd, and its live stream (docs/dashboard.md)."""

    record: bool = True
    # Also stream live: "off", "spawn" (start a local viewer) or "connect=HOST:PORT" (a running viewer).
    stream: str = "off"
    # Every this many learner steps: an evaluation episode's frames with D(s) and saliency, and (TRAIL)
    # the constraining sets' frames with their scores. 0 = no images.
    image_period: int = Field(default=2000, ge=0)
    # At most this many learner (or per-actor) rows a second go into the recording; metrics.jsonl keeps all.
    # Each row is ~20 scalars on 4 timelines, ~0.6 kB in the .rrd: 2 a second is ~4 MB per hour of learner.
    max_rows_per_second: float = Field(default=2.0, gt=0.0)

    @field_validator("stream")
    @classmethod
    def _stream(cls, value: str) -> str:
        if value not in ("off", "spawn") and not (value.startswith("connect=") and len(value) > len("connect=")):
            raise ValueError(f"rerun.stream = {value!r}: expected off, spawn or connect=HOST:PORT")
        return value


class TrackingConfig(Section):
    """Where the run's metrics also go beside metrics.jsonl (docs/tracking.md): the launcher forwards its rows."""

    tensorboard: bool = False  # true: event files under <run dir>/tensorboard
    mlflow: str | None = None  # a tracking URI (http://HOST:PORT, sqlite:///FILE), or "local": <run dir>/mlflow
    wandb: Literal["offline", "online"] | None = None  # offline: files under <run dir>/wandb, for `wandb sync`
    project: str = Field(default="trail", min_length=1)  # the MLflow experiment and the W&B project
    # true: a chosen tracker also gets each recorded evaluation episode whole, as a GIF (the evaluator keeps its
    # every frame in the media file, at the camera's size, only while a tracker is chosen)
    videos: bool = True

    def keeps_videos(self) -> bool:
        """Whether the evaluator keeps a recorded episode's every frame for the trackers."""
        return self.videos and bool(self.tensorboard or self.mlflow or self.wandb)

    @field_validator("mlflow")
    @classmethod
    def _mlflow(cls, value: str | None) -> str | None:
        if value is not None and (problem := mlflow_target_problem(value)):
            raise ValueError(f"tracking.mlflow = {value!r}: {problem}")
        return value


def mlflow_target_problem(value: str) -> str | None:
    """What is wrong with an MLflow target (tracking.mlflow, trail-track --uri), or None."""
    if value == "local" or ":" in value:
        return None
    return "expected local or a tracking URI (http://HOST:PORT, sqlite:///FILE, databricks)"
