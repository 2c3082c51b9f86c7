"""Makes conf/ the package `muscoord.conf` (mapped in pyproject.toml), so a wheel ships its
yaml files and muscoord.config finds them through importlib.resources. Hydra skips this file."""
