# Weights & Biases through TorchRL's WandbLogger. Offline by default (no account or
# network needed): `wandb sync outputs/.../wandb/offline-run-*` uploads later.
# Online: logger.mode=online (after `wandb login`).
name: wandb
mode: offline
project: muscoord
