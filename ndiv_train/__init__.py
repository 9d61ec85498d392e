"""ndiv trainer: state autoencoder, ndiv conditional GAN, forward dynamics, cVAE/cGAN baselines (torch, no Warp)."""
