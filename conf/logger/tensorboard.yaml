# TensorBoard through TorchRL's TensorboardLogger: event files under
# <run dir>/tensorboard/<run_name>/ (`tensorboard --logdir outputs`). Needs the
# tensorboard package (in the dev extra: pip install -e ".[dev]", or pip install tensorboard).
name: tensorboard
