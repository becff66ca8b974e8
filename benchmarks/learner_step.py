"""Updates/s of Learner.step against the bare forward+backward of the same networks on the same batch.

The bare baseline does only the network work of one TRAIL update: discriminator forward/backward/Adam
on expert, agent and constraining frames, the reward forward on next frames, target forward, critic
and policy forward/backward/Adam. The learner adds augmentation, metrics and bookkeeping on top.
Rounds alternate between the two so machine noise hits both alike; the ratio is of the medians.

    python benchmarks/learner_step.py [--batch-size 256] [--image-size 64] [--device auto] [--rounds 5]
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time

import torch

from trail import losses
from trail.batch import take
from trail.config import demo_rows, validate_config
from trail.learner import Learner
from trail.networks import ActorCritic, Discriminator
from trail.synthetic import SyntheticPixels, pixel_spaces


def bare_update(nets, target, disc, optimizers, batch) -> None:
    """The network work of one TRAIL step, with nothing else."""
    critic_opt, policy_opt, disc_opt = optimizers
    sets = [take(batch.observation, batch.is_demo), take(batch.observation, ~batch.is_demo)]
    sets += [batch.constraint_expert, batch.constraint_agent]
    joined = {key: torch.cat([s[key] for s in sets]) for key in sets[0]}
    logits = disc(joined).split([next(iter(s.values())).shape[0] for s in sets])
    loss, _ = losses.trail_discriminator_loss(*logits, constraint_loss="flipped_labels")
    disc_opt.zero_grad()
    loss.backward()
    disc_opt.step()
    with torch.no_grad():
        reward = losses.imitation_reward(disc(batch.next_observation))
        next_features = target.encoder(batch.next_observation)
        next_probs = target.critic(next_features, target.policy(next_features)).softmax(-1)
    features = nets.encoder(batch.observation)
    loss, _ = losses.d4pg_critic_loss(
        nets.critic(features, batch.action), next_probs, reward, batch.discount, nets.critic.atoms
    )
    critic_opt.zero_grad()
    loss.backward()
    critic_opt.step()
    features = features.detach()
    loss, _ = losses.dpg_policy_loss(nets.critic(features, nets.policy(features)), nets.critic.atoms)
    policy_opt.zero_grad()
    loss.backward()
    policy_opt.step()


def timed(fn, steps: int, device: torch.device) -> float:
    """Updates per second of ``fn`` over ``steps`` calls."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    start = time.perf_counter()
    for _ in range(steps):
        fn()
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=3, help="updates per timed round")
    args = parser.parse_args()

    config = validate_config(
        {
            "env": {"image_size": args.image_size},
            "learner": {"method": "trail", "device": args.device, "batch_size": args.batch_size},
        }
    )
    space, action = pixel_spaces(args.image_size)
    learner = Learner(config, space, action)
    device = learner.device
    data = SyntheticPixels(space, action, args.batch_size, demo_rows(config), config.replay.constraint_batch_size)
    batch = data.batch().to(device)

    dcfg, lcfg = config.discriminator, config.learner
    nets = ActorCritic(space, action.shape[0], lcfg.encoder_channels).to(device)
    target = copy.deepcopy(nets).requires_grad_(False)
    disc = Discriminator(space, dcfg.encoder_channels, dcfg.hidden_sizes, dcfg.input_size).to(device)
    optimizers = (
        torch.optim.Adam([*nets.encoder.parameters(), *nets.critic.parameters()], lcfg.learning_rate),
        torch.optim.Adam(nets.policy.parameters(), lcfg.learning_rate),
        torch.optim.Adam(disc.parameters(), dcfg.learning_rate),
    )

    def learner_fn() -> None:
        learner.step(batch)

    def bare_fn() -> None:
        bare_update(nets, target, disc, optimizers, batch)

    learner_fn(), bare_fn()  # warm-up: allocator, cuDNN autotuning, Adam state
    learner_rates, bare_rates = [], []
    for _ in range(args.rounds):
        learner_rates.append(timed(learner_fn, args.steps, device))
        bare_rates.append(timed(bare_fn, args.steps, device))
    learner_rate, bare_rate = statistics.median(learner_rates), statistics.median(bare_rates)
    print(f"device {device}, torch {torch.__version__}, threads {torch.get_num_threads()}")
    print(f"batch {args.batch_size} x {args.image_size}x{args.image_size}x3, method trail, paper networks")
    print(f"Learner.step      {learner_rate:8.3f} updates/s  ({learner_rate * args.batch_size:8.1f} transitions/s)")
    print(f"bare fwd+bwd      {bare_rate:8.3f} updates/s")
    print(f"ratio learner / bare = {learner_rate / bare_rate:.3f}  (goal >= 0.8)")


if __name__ == "__main__":
    main()
