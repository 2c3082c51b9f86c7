"""muscoord's Hydra sweeper (hydra/sweeper=checked, conf/config.yaml's default): Hydra finds
plugins in the namespace package `hydra_plugins` only."""
