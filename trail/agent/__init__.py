"""The agent's math: networks, losses as pure functions, discriminator augmentation, saliency."""
